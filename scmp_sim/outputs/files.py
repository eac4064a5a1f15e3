"""Where a run writes: the output directory rule and the output files' names.

``--out DIR`` is refused if it already holds a run (unless ``--force``); without it a fresh
``out/run/<name>[-k]`` is made that never overwrites an earlier run.
"""

from __future__ import annotations

import os
from pathlib import Path

from scmp_sim.errors import UserError

LOG_NAME = "flight_log.jsonl"
HTML_NAME = "view.html"
VIDEO_NAME = "flight.mp4"


def pick_out_dir(out: str | None, name: str, force: bool) -> Path:
    """The output directory: ``out`` (refused if it holds a run, unless ``force``), or a fresh
    out/run/NAME[-k]. Created; a one-line UserError if it cannot be created or written."""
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
        d.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise UserError(f"cannot create the output directory {d}: {e.strerror or e}") from None
    if not os.access(d, os.W_OK):
        raise UserError(f"cannot write to the output directory {d}")
    return d
