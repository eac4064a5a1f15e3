"""The types perception shares: class names, detected boxes, region updates, the protocol.

* :data:`CLASS_NAMES`: the detector's classes, in class-index order (the home of the list:
  :mod:`perception.model`, :mod:`perception.evaluate` and :mod:`perception.api` import it);
  :data:`PRIVATE_CLASSES`: those whose buildings are private regions (the rest are obstacles);
  :data:`CLASS_ALIASES` / :func:`canonical_class`: other names for them; :func:`kind_of`:
  'private' or 'obstacle' for a class name.
* :class:`BoxDetection`: one detected box, field for field ``perception.detector.Detection``.
* :class:`RegionUpdate`: a region (building) found or changed, what perception hands the
  mission loop; :class:`Perception`: the protocol (``observe(frame) -> list[RegionUpdate]``);
  :func:`needs_images`: whether a perception reads pixels or only the frame's pose.

This module imports numpy only (no torch, no other perception module, no scmp_sim), so that
anything may use these types cheaply; :mod:`perception.api` re-exports them.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np

#: The detector's classes, index -> name (``DetectorConfig.names``' default).
CLASS_NAMES = ("sparse", "medium", "dense", "commercial")

#: Detector classes whose buildings are private regions (residential); anything else is an obstacle.
PRIVATE_CLASSES = frozenset(n for n in CLASS_NAMES if n != "commercial")

#: Detector class names treated as the same class for height priors (and for fusion votes).
CLASS_ALIASES = {"obstacle": "commercial", "house": "sparse", "apartment": "dense", "apartments": "dense"}


def canonical_class(name: str | None) -> str | None:
    if name is None:
        return None
    n = str(name).strip().lower()
    return CLASS_ALIASES.get(n, n)


def kind_of(cls: str | None, private_classes=PRIVATE_CLASSES) -> str:
    return "private" if canonical_class(cls) in private_classes else "obstacle"


@dataclass(frozen=True)
class BoxDetection:
    """A detected box: [x1, x2) x [y1, y2) continuous pixels, score in [0, 1], class index and name."""

    x1: float
    y1: float
    x2: float
    y2: float
    score: float = 1.0
    cls: int = -1
    name: str = ""

    @property
    def area(self) -> float:
        return max(self.x2 - self.x1, 0.0) * max(self.y2 - self.y1, 0.0)

    @property
    def xyxy(self) -> tuple[float, float, float, float]:
        return (self.x1, self.y1, self.x2, self.y2)


@dataclass(frozen=True, eq=False)
class RegionUpdate:
    """A region (building) found or changed.

    track_id: stable id (the oracle: the planner's region index); cls: class name ('sparse',
    'medium', 'dense', 'commercial'); centre: (3,) ENU m, the footprint centre at roof height;
    cell: (i, j, k) grid cell of the centre, at the building's lowest layer; cells: every grid
    cell the building fills (footprint columns x layers, the grid's rasterisation rule), empty
    if it lies outside the grid; first_seen_frame / first_seen_t: the frame (count of observe
    calls, from 0) and time of its first detection; confidence in [0, 1]; kind: 'private'
    (a residential class) or 'obstacle'; sigma_m: 1-sigma horizontal position uncertainty;
    hits: detections fused; new: first report of this track."""

    track_id: int
    cls: str
    centre: np.ndarray
    cell: tuple[int, int, int]
    cells: tuple[tuple[int, int, int], ...]
    first_seen_frame: int
    first_seen_t: float
    confidence: float
    kind: str
    sigma_m: float = 0.0
    hits: int = 1
    new: bool = True

    @property
    def private(self) -> bool:
        return self.kind == "private"


@runtime_checkable
class Perception(Protocol):
    """Camera frames in, regions out (see :mod:`perception.api` for what a frame must have).

    Optional, not checked by isinstance: ``needs_images: bool``. False says that ``observe``
    reads only the frame's pose (``t``, ``position``, ``rotation``, ``intrinsics``), never its
    pixels (the ground-truth oracle), so a frame without ``rgb`` will do: a vehicle without a
    camera stream can still fly it. Read it with :func:`needs_images` (default True: a
    perception that does not say otherwise gets images)."""

    def observe(self, frame: Any) -> list[RegionUpdate]: ...


def needs_images(perception: Any) -> bool:
    """Whether ``perception`` (an instance or its class) needs the frame's pixels: its
    ``needs_images`` attribute, True where it has none (see :class:`Perception`)."""
    return bool(getattr(perception, "needs_images", True))
