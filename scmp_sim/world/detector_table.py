"""The shipped detector's measured sensing table: detection probability and false-alarm rate.

``scmp-sim perception sensing-table`` (:mod:`scmp_sim.datagen.sensing_table`) renders frames
across the envelope the plans fly, runs the detector at its operating threshold and writes what it
measured next to the weights (``perception/weights/buildings.sensing.json``):

* ``p_detect[i][j]``: the share of the private buildings in view whose least extent in the
  detector's input (px; ``extent * focal_det / depth``, as :mod:`.camera_sensing` measures it)
  lies in ``extent_bins_px[i] .. [i + 1]`` and whose off-nadir angle (deg; 0 straight down, 90
  at the horizon, from the camera to the building's centre at mid-height) lies in
  ``angle_bins_deg[j] .. [j + 1]`` that a private-class box matched (IoU >= ``iou``), with the
  counts behind it (``n_truth``, ``n_detected``: a reader sees each figure's uncertainty);
  ``null`` where no building fell in the bin;
* ``false_alarms_per_frame[mode]``: unmatched private-class boxes per frame of that camera mode
  (every frame counted, those with no ground in view included), with ``frames`` and
  ``false_alarms``.

It is tied to one weights file by that file's sha256 (of its bytes: a new threshold written by
``perception calibrate`` changes it too): a table for other weights is refused in one line that
names the command to regenerate it. The world layer turns it into per-entry probabilities of a
:class:`planner.model.RegionViews` (:func:`scmp_sim.world.camera_sensing.detection_probabilities`);
the planner never reads it.

Imports: numpy, the standard library, :mod:`scmp_sim.errors`, :mod:`scmp_sim.resources`.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import UserError
from ..resources import DEFAULT_WEIGHTS

#: Format tag of the JSON file; bump when its layout changes.
TABLE_FORMAT = "scmp-sim sensing table v1"
#: The command that writes the shipped table (named by every refusal).
REGENERATE = "scmp-sim perception sensing-table"


class SensingTableError(UserError):
    """A missing, malformed or stale sensing table (one line)."""


def table_path(weights: str | Path = DEFAULT_WEIGHTS) -> Path:
    """Where the table of ``weights`` lives: beside it, ``<stem>.sensing.json``."""
    w = Path(weights)
    return w.with_name(f"{w.stem}.sensing.json")


def file_sha256(path: str | Path) -> str:
    """sha256 (hex) of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


@dataclass(frozen=True, eq=False)
class SensingTable:
    """The measured table (module docstring). Bins are edges (ascending; the last may be inf);
    ``n_truth`` / ``n_detected`` are (E, A) int counts over extent x angle bins; the false-alarm
    counts are per camera mode name."""

    weights_sha256: str
    extent_bins_px: tuple[float, ...]
    angle_bins_deg: tuple[float, ...]
    n_truth: np.ndarray
    n_detected: np.ndarray
    frames: dict[str, int]
    false_alarms: dict[str, int]
    conf: float
    iou: float
    command: str
    seconds: float = 0.0
    #: every unmatched private box per mode (false alarms and the boxes the rule does not count)
    unmatched: dict[str, int] = field(default_factory=dict)
    notes: tuple[str, ...] = field(default_factory=tuple)

    def __post_init__(self) -> None:
        e, a = tuple(float(x) for x in self.extent_bins_px), tuple(float(x) for x in self.angle_bins_deg)
        if len(e) < 2 or len(a) < 2 or any(np.diff(e) <= 0) or any(np.diff(a) <= 0):
            raise SensingTableError("sensing table: bins must be at least two ascending edges")
        nt = np.asarray(self.n_truth, dtype=np.int64)
        nd = np.asarray(self.n_detected, dtype=np.int64)
        if nt.shape != (len(e) - 1, len(a) - 1) or nd.shape != nt.shape or np.any(nd < 0) or np.any(nd > nt):
            raise SensingTableError(f"sensing table: counts must be {(len(e) - 1, len(a) - 1)} with "
                                    "0 <= detected <= truth")
        if set(self.frames) != set(self.false_alarms):
            raise SensingTableError("sensing table: frames and false alarms must name the same modes")
        object.__setattr__(self, "extent_bins_px", e)
        object.__setattr__(self, "angle_bins_deg", a)
        object.__setattr__(self, "n_truth", nt)
        object.__setattr__(self, "n_detected", nd)
        object.__setattr__(self, "frames", {str(k): int(v) for k, v in self.frames.items()})
        object.__setattr__(self, "false_alarms", {str(k): int(v) for k, v in self.false_alarms.items()})
        object.__setattr__(self, "unmatched", {str(k): int(v) for k, v in self.unmatched.items()})
        object.__setattr__(self, "notes", tuple(str(n) for n in self.notes))

    @property
    def p_detect(self) -> np.ndarray:
        """(E, A) detection probability per bin; NaN where no building fell in it."""
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(self.n_truth > 0, self.n_detected / np.maximum(self.n_truth, 1), np.nan)

    def false_alarm_rate(self, mode: str) -> float:
        """Unmatched private boxes per frame in camera mode ``mode`` (0 for a mode not measured)."""
        n = self.frames.get(str(mode), 0)
        return self.false_alarms.get(str(mode), 0) / n if n else 0.0

    def lookup(self, extent_px, angle_deg) -> np.ndarray:
        """Detection probability of buildings of least extent ``extent_px`` (px in the detector's
        input) seen ``angle_deg`` off nadir (arrays, broadcast). Outside the bins: the nearest
        bin. A bin with no measurement takes its extent row's pooled share, and a row with none
        the nearest measured row's (so no probability is invented beyond the measured ones)."""
        p = self.p_detect
        rows = np.where(self.n_truth.sum(axis=1) > 0, self.n_detected.sum(axis=1) / np.maximum(self.n_truth.sum(axis=1), 1),
                        np.nan)
        filled = np.where(np.isnan(p), rows[:, None], p)
        have = np.flatnonzero(~np.isnan(rows))
        for i in np.flatnonzero(np.isnan(rows)):
            filled[i] = filled[have[np.argmin(np.abs(have - i))]] if len(have) else 0.0
        x = np.asarray(extent_px, dtype=np.float64)
        y = np.asarray(angle_deg, dtype=np.float64)
        i = np.clip(np.searchsorted(self.extent_bins_px, x, side="right") - 1, 0, len(self.extent_bins_px) - 2)
        j = np.clip(np.searchsorted(self.angle_bins_deg, y, side="right") - 1, 0, len(self.angle_bins_deg) - 2)
        return filled[i, j]

    def to_json(self) -> dict:
        def num(v):
            return None if not math.isfinite(v) else round(float(v), 4)
        return {"format": TABLE_FORMAT, "weights_sha256": self.weights_sha256,
                "extent_bins_px": [num(v) if math.isfinite(v) else "inf" for v in self.extent_bins_px],
                "angle_bins_deg": [num(v) for v in self.angle_bins_deg],
                "p_detect": [[num(v) for v in row] for row in self.p_detect],
                "n_truth": self.n_truth.tolist(), "n_detected": self.n_detected.tolist(),
                "frames": dict(self.frames), "false_alarms": dict(self.false_alarms),
                "false_alarms_per_frame": {m: round(self.false_alarm_rate(m), 4) for m in self.frames},
                "conf": self.conf, "iou": self.iou, "command": self.command, "seconds": round(self.seconds, 1),
                "unmatched": dict(self.unmatched),
                "notes": list(self.notes)}


def write_table(table: SensingTable, path: str | Path) -> Path:
    """Write ``table`` as JSON (indented, one bin row a line is not needed: it is small)."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(json.dumps(table.to_json(), indent=1) + "\n")
    return p


def read_table(path: str | Path) -> SensingTable:
    """The table in ``path``; a missing or malformed file is one line naming the command."""
    p = Path(path)
    try:
        d = json.loads(p.read_text())
    except FileNotFoundError:
        raise SensingTableError(f"{p}: no sensing table; write it with `{REGENERATE}`") from None
    except (OSError, ValueError) as e:
        raise SensingTableError(f"{p}: not a sensing table ({e}); regenerate it with `{REGENERATE}`") from None
    if not isinstance(d, dict) or d.get("format") != TABLE_FORMAT:
        raise SensingTableError(f"{p}: not a {TABLE_FORMAT!r} file; regenerate it with `{REGENERATE}`")
    try:
        return SensingTable(str(d["weights_sha256"]), tuple(float(v) for v in d["extent_bins_px"]),
                            tuple(float(v) for v in d["angle_bins_deg"]), np.array(d["n_truth"]),
                            np.array(d["n_detected"]), dict(d["frames"]), dict(d["false_alarms"]),
                            float(d["conf"]), float(d["iou"]), str(d["command"]), float(d.get("seconds", 0.0)),
                            dict(d.get("unmatched", {})), tuple(d.get("notes", ())))
    except (KeyError, TypeError, ValueError) as e:
        raise SensingTableError(f"{p}: malformed sensing table ({e}); regenerate it with `{REGENERATE}`") from None


def load_table(weights: str | Path = DEFAULT_WEIGHTS, path: str | Path | None = None) -> SensingTable:
    """The table of ``weights`` (default beside it), refused in one line when it was measured
    for other weights (its sha256 differs from the file's)."""
    p = Path(path) if path is not None else table_path(weights)
    t = read_table(p)
    digest = file_sha256(weights)
    if t.weights_sha256 != digest:
        raise SensingTableError(f"{p} was measured for other weights (sha256 {t.weights_sha256[:12]}..., "
                                f"{Path(weights).name} is {digest[:12]}...): regenerate it with `{REGENERATE}`")
    return t
