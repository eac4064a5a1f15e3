"""What perception hands the mission loop: :class:`RegionUpdate` items from camera frames.

* :class:`Perception` (protocol): ``observe(frame) -> list[RegionUpdate]``, the regions that are
  new or changed since the previous call. ``frame`` is duck-typed: anything with ``rgb``
  (H, W, 3 uint8), ``intrinsics`` (fx, fy, cx, cy, width, height), ``rotation`` (3x3, camera
  optical frame x right / y down / z forward -> ENU), ``position`` (camera centre, ENU m) and
  ``t`` (s); ``scmp_sim.vehicle.CameraFrame`` qualifies (nothing here imports scmp_sim).
* :class:`DetectorPerception`: a detector (anything with ``.detect(image)`` returning boxes,
  see :func:`as_detections`) + monocular localisation (:mod:`perception.localise`) + fusion
  across frames (:class:`perception.fusion.RegionTracker`).
* :class:`BoxDetection`: one detected box (x1, y1, x2, y2 in continuous pixels, score, class
  index, class name), field for field ``perception.detector.Detection``; defined (with
  :class:`RegionUpdate`, :class:`Perception`, :data:`PRIVATE_CLASSES`) in
  :mod:`perception.types`, which imports no torch, and re-exported here.
  :func:`as_detections` takes ``Detection`` items (or any object with x1..y2, score, cls /
  name attributes, dicts, arrays, tensors) as they come.

The ground-truth counterpart (same interface, no detector) is
``scmp_sim.sensing.oracle.OraclePerception``.
"""

from __future__ import annotations

import inspect
from collections.abc import Sequence
from typing import Any

import numpy as np

from .fusion import RegionTracker, TrackerConfig
from .localise import (
    CameraModel,
    GridFrame,
    HeightPriors,
    Localisation,
    LocaliseConfig,
    localise_box,
)
from .types import (
    CLASS_NAMES,
    PRIVATE_CLASSES,
    BoxDetection,
    Perception,
    RegionUpdate,
    canonical_class,
    kind_of,
)

# the shared types live in perception.types; they are re-exported here, where users import them
__all__ = [
    "CLASS_NAMES", "PRIVATE_CLASSES", "BoxDetection", "DetectorPerception", "Perception", "RegionUpdate",
    "as_detections", "canonical_class", "kind_of",
]


def _to_numpy(x) -> np.ndarray:
    if hasattr(x, "detach"):                       # a torch tensor, without importing torch
        x = x.detach().cpu().numpy()
    return np.asarray(x)


def as_detections(boxes: Any, class_names: Sequence[str] | None = None) -> list[BoxDetection]:
    """Normalise what a detector returns into :class:`BoxDetection` items. Accepted: a sequence
    of objects with ``x1, y1, x2, y2`` (+ ``score``, ``cls`` / ``label``, ``name``) or with
    ``xyxy`` / ``box``; dicts with those keys; or an (N, >= 4) array / tensor of rows
    ``x1, y1, x2, y2[, score[, cls]]``. Names come from the item, else ``class_names[cls]``."""
    if boxes is None:
        return []
    if hasattr(boxes, "detach") or isinstance(boxes, np.ndarray):
        a = _to_numpy(boxes).astype(np.float64)
        if a.size == 0:
            return []
        a = a.reshape(-1, a.shape[-1])
        out = []
        for row in a:
            c = int(row[5]) if len(row) > 5 else -1
            nm = class_names[c] if class_names is not None and 0 <= c < len(class_names) else (str(c) if c >= 0 else "")
            out.append(BoxDetection(float(row[0]), float(row[1]), float(row[2]), float(row[3]),
                                    float(row[4]) if len(row) > 4 else 1.0, c, nm))
        return out
    out = []
    for b in boxes:
        def get(k, d=None, b=b):
            return b.get(k, d) if isinstance(b, dict) else getattr(b, k, d)
        if get("x1") is not None:
            xyxy = (get("x1"), get("y1"), get("x2"), get("y2"))
        elif get("xyxy") is not None:
            xyxy = tuple(_to_numpy(get("xyxy")).reshape(-1)[:4])
        elif get("box") is not None:
            xyxy = tuple(_to_numpy(get("box")).reshape(-1)[:4])
        else:                                        # a bare row (x1, y1, x2, y2[, score[, cls]])
            row = _to_numpy(b).astype(np.float64).reshape(-1)
            c = int(row[5]) if len(row) > 5 else -1
            out.append(BoxDetection(*(float(v) for v in row[:4]), float(row[4]) if len(row) > 4 else 1.0, c,
                                    class_names[c] if class_names is not None and 0 <= c < len(class_names) else ""))
            continue
        c = get("cls", get("label", get("class_id", -1)))
        nm = get("name", get("class_name", ""))
        if isinstance(c, str):                       # a class given by name
            nm, c = nm or c, -1
        c = int(_to_numpy(c)) if c is not None and not isinstance(c, str) else -1
        if not nm and class_names is not None and 0 <= c < len(class_names):
            nm = class_names[c]
        s = get("score", get("confidence", 1.0))
        out.append(BoxDetection(*(float(v) for v in xyxy), float(_to_numpy(s)), c, str(nm)))
    return out


class DetectorPerception:
    """Detector + monocular localisation + fusion: :class:`Perception` from an image detector.

    detector: anything with ``.detect(image)`` (the frame's rgb; ``channels="rgb"`` is passed
    too where detect() takes it, as ``perception.detector.Detector.detect`` does) returning
    boxes in a form :func:`as_detections` accepts; grid: a :class:`~perception.localise.GridFrame` (or anything
    :meth:`GridFrame.from_spec` takes: a GridSpec / GridMap); class_names: index -> name for
    detectors that return class indices only. Boxes scoring under ``min_score`` (default the
    detector's ``conf``, its operating threshold, else 0.25), smaller than
    ``min_box_px`` (pixels of area), or localised beyond ``max_range_m`` (where monocular
    ranging degrades, see perception/README.md) are dropped before fusion.

    After each :meth:`observe`: ``last_detections`` and ``last_localisations`` hold what the
    frame gave (for display and debugging); :meth:`regions` lists all confirmed regions.
    """

    def __init__(self, detector: Any, grid: Any, *, class_names: Sequence[str] | None = None,
                 priors: HeightPriors | None = None, localise_config: LocaliseConfig | None = None,
                 tracker_config: TrackerConfig | None = None, min_score: float | None = None,
                 min_box_px: float = 64.0, max_range_m: float = 150.0,
                 private_classes=PRIVATE_CLASSES) -> None:
        self.detector = detector
        self.grid = grid if isinstance(grid, GridFrame) else GridFrame.from_spec(grid)
        names = class_names if class_names is not None else getattr(detector, "class_names", None)
        if names is None:
            names = getattr(detector, "names", None)           # perception.detector.Detector
        self.class_names = tuple(names) if names is not None else None
        # frames carry RGB; a detector whose detect() takes ``channels`` (perception.detector.Detector,
        # BGR by default) is told so
        try:
            params = inspect.signature(detector.detect).parameters
        except (TypeError, ValueError):
            params = {}
        self._detect_kwargs = {"channels": "rgb"} if "channels" in params else {}
        self.priors = priors or HeightPriors()
        self.localise_config = localise_config or LocaliseConfig()
        # None: the detector's own operating threshold (perception.detector.Detector.conf), else 0.25
        self.min_score = float(min_score if min_score is not None else getattr(detector, "conf", 0.25))
        self.min_box_px = float(min_box_px)
        self.max_range_m = float(max_range_m)
        self.tracker: RegionTracker = RegionTracker(self.grid, tracker_config, private_classes=private_classes,
                                                    ground_z=self.localise_config.ground_z)
        self.frame_index = 0
        self.last_detections: list[BoxDetection] = []
        self.last_localisations: list[Localisation] = []

    def localise(self, detections: Sequence[BoxDetection], camera: CameraModel) -> list[Localisation]:
        out = []
        for d in detections:
            if d.score < self.min_score or d.area < self.min_box_px:
                continue
            loc = localise_box(d.xyxy, camera, d.name or None, score=d.score, priors=self.priors,
                               config=self.localise_config)
            if loc is not None and loc.range_m <= self.max_range_m:
                out.append(loc)
        return out

    def observe(self, frame: Any) -> list[RegionUpdate]:
        camera = CameraModel.from_frame(frame)
        dets = as_detections(self.detector.detect(frame.rgb, **self._detect_kwargs), self.class_names)
        locs = self.localise(dets, camera)
        ups = self.tracker.update(locs, self.frame_index, float(getattr(frame, "t", self.frame_index)), camera)
        self.last_detections, self.last_localisations = dets, locs
        self.frame_index += 1
        return ups

    def regions(self) -> list[RegionUpdate]:
        return self.tracker.regions()

    def reset(self) -> None:
        self.tracker.reset()
        self.frame_index = 0
