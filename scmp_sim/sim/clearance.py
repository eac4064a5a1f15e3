"""A clearance height map of the city for the compiled flight loop's free-flight test.

``ClearanceMap.height[iy, ix]`` is the highest roof (m) of any building within ``margin_m``
(horizontally) of the cell (ix, iy) of a regular grid of ``resolution_m`` over the city, or
-inf where there is none. The compiled loop (``fastloop.fly``) flies without asking PyBullet
for contacts while the vehicle's lowest point is above that height at its position: no part of
the airframe (horizontal radius < ``margin_m`` minus one map cell) can then touch a building. Below
it the simulator goes back to a PyBullet collision check after every few steps.

Footprints are rasterised with their holes filled (conservative) and then grown by the margin
with a max filter, so the map over-estimates heights, never under-estimates them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from ..world.city import BuildingClass, City


@dataclass(frozen=True, eq=False)
class ClearanceMap:
    height: np.ndarray        # (ny, nx) float64 m, -inf where no building is near
    x0: float                 # ENU m of the west edge of column 0
    y0: float                 # ENU m of the south edge of row 0
    resolution_m: float
    margin_m: float

    @staticmethod
    def empty() -> "ClearanceMap":
        return ClearanceMap(np.full((1, 1), -np.inf), 0.0, 0.0, 1.0, 0.0)

    def at(self, x: float, y: float) -> float:
        ix = int(math.floor((x - self.x0) / self.resolution_m))
        iy = int(math.floor((y - self.y0) / self.resolution_m))
        if 0 <= iy < self.height.shape[0] and 0 <= ix < self.height.shape[1]:
            return float(self.height[iy, ix])
        return -math.inf


def _rings(geom):
    polys = getattr(geom, "geoms", [geom])
    for poly in polys:
        yield np.asarray(poly.exterior.coords, dtype=float)[:, :2]


def clearance_map(city: City, margin_m: float = 1.5, resolution_m: float = 1.0) -> ClearanceMap:
    """The map of ``city``'s modelled buildings (everything PyBullet collides with)."""
    blds = [b for b in city.buildings if b.cls is not BuildingClass.IGNORED]
    if not blds:
        return ClearanceMap.empty()
    bounds = np.array([b.footprint.bounds for b in blds])
    pad = margin_m + 2 * resolution_m
    x0 = float(bounds[:, 0].min() - pad)
    y0 = float(bounds[:, 1].min() - pad)
    nx = int(math.ceil((bounds[:, 2].max() + pad - x0) / resolution_m))
    ny = int(math.ceil((bounds[:, 3].max() + pad - y0) / resolution_m))
    height = np.full((ny, nx), -np.inf, dtype=np.float32)
    # draw lowest roofs first so that a taller building overwrites a lower neighbour's cells
    for b in sorted(blds, key=lambda b: b.base + b.height):
        top = np.float32(b.base + b.height)
        for ring in _rings(b.footprint):
            pts = np.round((ring - [x0, y0]) / resolution_m * 16).astype(np.int32)  # 4 fractional bits
            lo = np.maximum(pts.min(axis=0) // 16, 0)
            hi = np.minimum(pts.max(axis=0) // 16 + 2, [nx, ny])
            local = pts - lo * 16
            sub = np.zeros((hi[1] - lo[1], hi[0] - lo[0]), dtype=np.uint8)
            cv2.fillPoly(sub, [local], 1, lineType=cv2.LINE_8, shift=4)
            cv2.polylines(sub, [local], True, 1, lineType=cv2.LINE_8, shift=4)   # edges too: conservative
            view = height[lo[1]:hi[1], lo[0]:hi[0]]
            view[sub > 0] = np.maximum(view[sub > 0], top)
    r = int(math.ceil(margin_m / resolution_m)) + 1     # +1 cell: a cell's points are up to 1 cell apart
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))
    grown = cv2.dilate(height, kernel)
    return ClearanceMap(grown.astype(np.float64), x0, y0, float(resolution_m), float(margin_m))
