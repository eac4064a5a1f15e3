"""Labels of a rendered image: one tight box per visible building, from the segmentation mask.

For each building index in the segmentation mask (the CameraFrame convention: building index
into the source city's ``buildings`` where a building was hit, negative elsewhere), the tight
pixel box of its visible pixels (walls included in oblique views; a box cut by the image border
is kept, :meth:`Box.truncated`). The rule (:class:`~scmp_sim.datagen.settings.LabelRule`) drops
buildings with fewer than ``min_pixels`` (400, a 20 x 20 px patch) visible pixels, or visible
pixels under ``min_fill`` (30 %) of the box area (slivers, diagonal strips, buildings split by
an occluder); a building that an occluder hides leaves no pixels and no box. Dropped classed
buildings with at least ``ignore_min_pixels`` (16) pixels are ignore regions (don't-care
boxes). Ignored buildings (sheds, garages: no class id) never get a box. The boxes depend on the
pose only, never on the appearance draws.

Imports numpy, :mod:`scmp_sim.datagen.settings` and :mod:`scmp_sim.world.city` only.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from scmp_sim.datagen.settings import CLASS_ID, LabelRule
from scmp_sim.world.city import City


@dataclass(frozen=True)
class Box:
    """One building's box: class id, building index, source id, tight pixel box [x0, x1] x
    [y0, y1] (inclusive pixel indices), visible pixel count."""

    cls: int
    building: int
    source_id: str
    x0: int
    y0: int
    x1: int
    y1: int
    pixels: int

    @property
    def width(self) -> int:
        return self.x1 - self.x0 + 1

    @property
    def height(self) -> int:
        return self.y1 - self.y0 + 1

    @property
    def fill(self) -> float:
        return self.pixels / float(self.width * self.height)

    def yolo(self, image_w: int, image_h: int) -> tuple[float, float, float, float]:
        """(cx, cy, w, h) normalised: the box spans pixel edges x0 .. x1 + 1."""
        return ((self.x0 + self.x1 + 1) / 2 / image_w, (self.y0 + self.y1 + 1) / 2 / image_h,
                self.width / image_w, self.height / image_h)

    def truncated(self, image_w: int, image_h: int) -> bool:
        return self.x0 == 0 or self.y0 == 0 or self.x1 == image_w - 1 or self.y1 == image_h - 1


def boxes_from_segmentation(seg: np.ndarray, city: City, rule: LabelRule = LabelRule()) -> list[Box]:
    """One :class:`Box` per building index (>= 0) in ``seg`` (the CameraFrame convention) that
    passes ``rule``; class from ``city.buildings[i].cls`` (ignored buildings never get one).
    Sorted by building index."""
    return label_segmentation(seg, city, rule)[0]


def label_segmentation(seg: np.ndarray, city: City, rule: LabelRule = LabelRule()) -> tuple[list[Box], list[Box]]:
    """(boxes, ignore regions): the boxes of :func:`boxes_from_segmentation`, and a box per
    classed building that fails ``rule`` with at least ``rule.ignore_min_pixels`` visible pixels
    (too small or too occluded to label; see :class:`LabelRule`). Both sorted by building index."""
    seg = np.asarray(seg)
    w = seg.shape[1]
    flat = np.flatnonzero(seg.ravel() >= 0)
    if flat.size == 0:
        return [], []
    lab = seg.ravel()[flat]
    order = np.argsort(lab, kind="stable")
    lab, flat = lab[order], flat[order]
    rows, cols = flat // w, flat % w
    starts = np.r_[0, np.flatnonzero(np.diff(lab)) + 1]
    counts = np.diff(np.r_[starts, lab.size])
    x0, x1 = np.minimum.reduceat(cols, starts), np.maximum.reduceat(cols, starts)
    y0, y1 = np.minimum.reduceat(rows, starts), np.maximum.reduceat(rows, starts)
    out, ignored = [], []
    for k, i in enumerate(lab[starts].tolist()):
        b = city.buildings[i]
        cid = CLASS_ID.get(b.cls)
        if cid is None:
            continue
        n = int(counts[k])
        area = int((x1[k] - x0[k] + 1) * (y1[k] - y0[k] + 1))
        box = Box(cid, int(i), b.source_id, int(x0[k]), int(y0[k]), int(x1[k]), int(y1[k]), n)
        if n < rule.min_pixels or n < rule.min_fill * area:
            if n >= rule.ignore_min_pixels:
                ignored.append(box)
            continue
        out.append(box)
    return out, ignored
