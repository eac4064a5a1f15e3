"""The base of perception's one-line errors (bad data set, weights file, model config, training
set-up). Callers (the ``scmp-sim`` command line) catch :class:`PerceptionError` and print its
message as one line; perception imports nothing of ``scmp_sim``, so the base lives here."""

from __future__ import annotations


class PerceptionError(Exception):
    """Bad perception input; the message is one line naming the file or option."""
