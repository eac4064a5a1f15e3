"""The flight log: every event of a run as one JSON line, flushed line by line.

:class:`FlightLog` is an :class:`scmp_sim.mission.events.EventBus` subscriber. Each event becomes one
line ``json.dumps(scmp_sim.mission.events.record(event))`` followed by a newline; the file is flushed
(and handed to the OS with ``os.fsync`` every ``fsync_every`` lines, default never) after each
line, so a run killed with SIGKILL leaves a log whose lines all parse, up to the last event
published before the kill. Python's own buffering is turned off for the same reason: a line is
written with one ``write`` call of the whole line.

A frame's measured privacy exposure (:class:`scmp_sim.mission.events.FrameExposed`) is one
short line, ``kind`` ``exposure``: ``t``, ``step``, ``mode``, ``levels`` (the DORI level names),
and per region seen ``regions`` (planner region ids), ``max_px_per_m`` (px/m, 2 decimals) and
``level`` (the highest level index reached, -1 below the first): what the privacy report's
exposure tables are rebuilt from; the visible fractions are not logged.

:func:`read_log` reads a log back (a truncated last line, which only a crash of the OS or a
full disk could leave, is skipped and counted).
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from scmp_sim.mission.events import Event, record


class FlightLog:
    """Write events to ``path`` as JSON lines (the file is created or truncated)."""

    def __init__(self, path: str | Path, fsync_every: int = 0) -> None:
        self.path = Path(path)
        # binary, unbuffered: one os-level write per line, nothing held back in user space
        self._f = open(self.path, "wb", buffering=0)
        self.fsync_every = int(fsync_every)
        self.lines = 0

    def on_event(self, event: Event) -> None:
        self.write(record(event))

    def write(self, rec: dict[str, Any]) -> None:
        if self._f is None:
            return
        try:
            line = json.dumps(rec, separators=(",", ":"), allow_nan=False) + "\n"
        except ValueError:  # a stray inf/nan outside events._jsonable: Python's json reads NaN back
            line = json.dumps(rec, separators=(",", ":")) + "\n"
        self._f.write(line.encode("utf-8"))
        self.lines += 1
        if self.fsync_every and self.lines % self.fsync_every == 0:
            os.fsync(self._f.fileno())

    def close(self) -> None:
        if self._f is not None:
            try:
                os.fsync(self._f.fileno())
            except OSError:
                pass
            self._f.close()
            self._f = None


@dataclass(frozen=True)
class LogContents:
    records: list[dict]
    bad_lines: int          # lines that did not parse (only a truncated last line is expected)

    def of_kind(self, kind: str) -> list[dict]:
        return [r for r in self.records if r.get("kind") == kind]


def read_log(path: str | Path) -> LogContents:
    """All records of a flight log, in order."""
    recs, bad = [], 0
    with open(path, "rb") as f:
        for raw in f:
            try:
                recs.append(json.loads(raw))
            except ValueError:
                bad += 1
    return LogContents(recs, bad)
