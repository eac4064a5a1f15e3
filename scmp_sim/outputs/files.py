"""Where a run writes: the output directory rule and the output files' names.

``--out DIR`` is refused if it already holds a run (unless ``--force``); without it a fresh
``out/run/<name>[-k]`` is made that never overwrites an earlier run. The directories a run makes
are recorded (:class:`MadeDirs`), so that a run that fails before writing anything into them
(the vehicle does not connect, the airframe file is bad, Ctrl-C) takes them back and leaves no
empty output folder; a run that fails after writing keeps what it wrote.
"""

from __future__ import annotations

import os
from pathlib import Path

from scmp_sim.errors import UserError

LOG_NAME = "flight_log.jsonl"
HTML_NAME = "view.html"
VIDEO_NAME = "flight.mp4"


class MadeDirs:
    """The directories a run created (not those that were there before), deepest last."""

    def __init__(self) -> None:
        self.made: list[Path] = []

    def make(self, d: Path) -> None:
        """``d.mkdir(parents=True, exist_ok=True)``, recording each directory that did not exist;
        an OSError propagates (the caller words it)."""
        missing = [x for x in (d, *d.parents) if not x.exists()]
        d.mkdir(parents=True, exist_ok=True)
        self.made.extend(reversed(missing))

    def discard_empty(self) -> list[Path]:
        """Remove the recorded directories that are empty, deepest first (a directory that holds
        anything stays, and so do those above it); returns the ones removed."""
        gone = []
        for d in reversed(self.made):
            try:
                d.rmdir()          # only an empty directory goes
            except OSError:
                continue
            gone.append(d)
        self.made = [d for d in self.made if d not in gone]
        return gone


def pick_out_dir(out: str | None, name: str, force: bool, made: MadeDirs | None = None) -> Path:
    """The output directory: ``out`` (refused if it holds a run, unless ``force``), or a fresh
    out/run/NAME[-k]. Created (the directories made are recorded in ``made``); a one-line
    UserError if it cannot be created or written."""
    if out:
        d = Path(out)
        if d.exists() and not d.is_dir():
            raise UserError(f"--out {d} exists and is not a directory")
        if d.is_dir() and (d / LOG_NAME).exists() and not force:
            raise UserError(f"--out {d} already holds a run ({LOG_NAME}); pass --force to overwrite it "
                            "or choose another directory")
    else:
        base = Path("out") / "run" / name
        d, k = base, 1
        while d.exists() and any(d.iterdir()):
            k += 1
            d = base.with_name(f"{base.name}-{k}")
    try:
        (made or MadeDirs()).make(d)
    except OSError as e:
        raise UserError(f"cannot create the output directory {d}: {e.strerror or e}") from None
    if not os.access(d, os.W_OK):
        raise UserError(f"cannot write to the output directory {d}")
    return d
