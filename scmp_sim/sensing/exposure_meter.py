"""What a rendered frame exposes of the private areas: per region, the fraction of its area seen
at each DORI level, measured on the frame's own pixels (the camera risk model's ground truth).

The private areas (:mod:`scmp_sim.world.private_areas`) are flat polygons on the ground z = 0.
The simulator does not draw them: its ground is one slab whose pixels are filled per pixel from
the pinhole ray's hit on z = 0 (:func:`scmp_sim.sim.camera.ground_mask`, used by
``Renderer.fill_ground``; EGL rasterises the same plane). So back-projecting a ground pixel
(segmentation :data:`~scmp_sim.vehicle.segmentation.GROUND`, finite depth) through its centre with
its depth, the intrinsics and the rotation, and looking the hit point up in a raster of the
polygons IS the rendering of the polygons as ground texture: no second render is needed, and a
pixel hidden by a building is a building pixel, not ground, so occlusion comes from the render.

Per frame (:meth:`ExposureMeter.measure`), only the rows of the mode's *recorded* frame count: the
simulator renders a square frame at the mode's horizontal FOV, and the recorded 16:9 frame is
its central band with the same focal length, the rows whose centre satisfies
``|v + 0.5 - cy| <= fy tan(vfov / 2)`` (vfov from the mode's recorded aspect). The code writes
that half-height as ``(W / 2) (fy / fx) (H_rec / W_rec)``: the same at the mode's hfov, and the
recording's band of the frame's own zoom where a frame was taken at another (a zoom still
moving), as the density below also takes the frame's own fx. For each ground pixel in that band:

* density ``rho = fx * (W_rec / W_render) / depth`` px/m: the pinhole density across the line of
  sight at the recorded resolution, the camera model's definition (:mod:`scmp_sim.world.exposure`);
* ground area ``a = depth^2 cos(phi) / (fx fy cos(inc))`` m^2 (phi: between the pixel's ray and
  the optical axis, inc: between the ray and the ground normal). Why: a pixel subtends the solid
  angle ``cos^3(phi) / (fx fy)`` (its image-plane area 1/(fx fy) at focal distance 1, seen at
  distance 1/cos(phi) and tilted by phi); at range ``R = depth / cos(phi)`` that is ``R^2`` times
  as much area facing the ray, and ``1 / cos(inc)`` times more on the ground. With the ray
  ``q = (x_n, y_n, 1)`` in the optical frame and ``R_c`` the rotation, ``cos(phi) = 1 / |q|`` and
  ``cos(inc) = |(R_c q)_z| / |q|``, so ``a = depth^2 / (fx fy |(R_c q)_z|)`` (what the code
  computes; nadir: ``(H / fx)^2`` everywhere). tests/test_exposure_meter.py checks it against
  the area spanned by neighbouring pixels' back-projections.

``fraction[r, l]`` = sum of ``a`` over region r's pixels with ``rho >= px_per_m[l]`` / r's area:
the camera model's F_l measured on the frame (up to the raster's 0.25 m and the pixel grid).

Cost: 4.5-5 ms CPU per 416 x 416 nominal (nadir) frame over portland-gateway-100 (median of 60
random views; ~4.5 ms for a frame from 45 m with 97 k ground pixels in its band), numpy only, one
thread of a 2-core Intel Xeon VM; tests/test_exposure_meter.py measures it and asserts < 10 ms. The
raster is built once per meter (portland-gateway-100: 1483 regions, 4204 x 4119 cells of 0.25 m,
int32, 69 MB, ~1-2 s).

Imports: numpy, shapely, :mod:`scmp_sim.world.private_areas` / :mod:`scmp_sim.world.camera_risk`
(types), :mod:`scmp_sim.vehicle` (CameraFrame, CameraModeError, the segmentation labels); nothing
of the simulator (:mod:`scmp_sim.sim`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import shapely

from scmp_sim.vehicle import CameraFrame
from scmp_sim.vehicle.camera_modes import CameraModeError
from scmp_sim.vehicle.segmentation import GROUND
from scmp_sim.world.private_areas import PrivateAreas
from scmp_sim.world.camera_risk import CameraRisk

#: Without a segmentation image (a real camera), a pixel is ground where its back-projected point
#: lies within this height (m) of z = 0.
GROUND_TOL_M = 0.05


@dataclass(frozen=True, eq=False)
class FrameExposure:
    """What one frame exposed, per region seen in its recorded band (n regions, L DORI levels).

    t: frame time (s); mode: the planner camera mode it was taken in; levels: DORI level names
    (``privacy.levels``, coarsest first); regions: int64 (n,) region ids (grid world order);
    pixels: int64 (n,) ground pixels of each region (at the render resolution); max_px_per_m:
    float64 (n,) the largest pixel density on each region (px/m at the mode's recorded
    resolution); fraction: float64 (n, L) the fraction of each region's private area seen at
    >= each level's density."""

    t: float
    mode: str
    levels: tuple[str, ...]
    regions: np.ndarray
    pixels: np.ndarray
    max_px_per_m: np.ndarray
    fraction: np.ndarray

    @property
    def level_index(self) -> np.ndarray:
        """(n,) int64: the highest level index each region reached (some area at its density), -1 none."""
        if self.fraction.size == 0:
            return np.full(len(self.regions), -1, dtype=np.int64)
        seen = self.fraction > 0
        L = seen.shape[1]
        last = L - 1 - np.argmax(seen[:, ::-1], axis=1)
        return np.where(seen.any(axis=1), last, -1).astype(np.int64)

    @property
    def top_level(self) -> str | None:
        """The highest level any region reached in this frame, None if none."""
        li = self.level_index
        if len(li) == 0 or li.max() < 0:
            return None
        return self.levels[int(li.max())]

    def to_json(self) -> dict:
        """Compact and JSON-serialisable (lists; densities to 0.1 px/m, fractions to 1e-4)."""
        return {"t": round(float(self.t), 6), "mode": self.mode, "levels": list(self.levels),
                "regions": [int(r) for r in self.regions], "pixels": [int(x) for x in self.pixels],
                "max_px_per_m": [round(float(x), 1) for x in self.max_px_per_m],
                "fraction": [[round(float(x), 4) for x in row] for row in self.fraction]}


class ExposureMeter:
    """Measures :class:`FrameExposure` of frames over one world's private areas.

    areas: the world's :class:`PrivateAreas` (one polygon per region); camera_risk: its
    :class:`CameraRisk` (modes by planner name, DORI constants); raster_m: the region raster's
    cell (m). The raster (int32 region id per cell, -1 none) covers the areas' extent and is
    built now, in memory (cell centres inside a polygon, per polygon bounding box)."""

    def __init__(self, areas: PrivateAreas, camera_risk: CameraRisk, raster_m: float = 0.25) -> None:
        if not (math.isfinite(raster_m) and raster_m > 0):
            raise ValueError(f"raster_m must be > 0 m, got {raster_m!r}")
        self.areas = areas
        self.camera_risk = camera_risk
        self.raster_m = float(raster_m)
        pv = camera_risk.privacy
        self.levels = tuple(pv.levels)
        self.thresholds = np.asarray(pv.px_per_m, dtype=np.float64)
        self.area_m2 = areas.area_m2
        self.raster, self.x0, self.y0 = _rasterise(areas.polygons, self.raster_m)

    def region_at(self, x, y) -> np.ndarray:
        """Region id (int32, -1 none) of the raster cell holding each ENU point (x, y) m."""
        x = np.asarray(x, dtype=np.float64)
        y = np.asarray(y, dtype=np.float64)
        nx, ny = self.raster.shape
        i = np.floor((x - self.x0) / self.raster_m)
        j = np.floor((y - self.y0) / self.raster_m)
        ok = (i >= 0) & (i < nx) & (j >= 0) & (j < ny)
        out = np.full(x.shape, -1, dtype=np.int32)
        out[ok] = self.raster[i[ok].astype(np.int64), j[ok].astype(np.int64)]
        return out

    def empty(self, t: float, mode: str) -> FrameExposure:
        """A frame that exposed nothing (no region in its band): what a pose-only frame gives."""
        L = len(self.levels)
        return FrameExposure(float(t), mode, self.levels, np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64),
                             np.zeros(0), np.zeros((0, L)))

    def measure(self, frame: CameraFrame, mode: str) -> FrameExposure:
        """What ``frame``, taken in planner mode ``mode``, exposes (see the module docstring). A
        pose-only frame (no rgb or no depth) exposes nothing measurable: an empty result."""
        if mode not in self.camera_risk.mode_names:
            raise CameraModeError(f"exposure meter: unknown camera mode {mode!r}; known: "
                                  f"{', '.join(self.camera_risk.mode_names)}")
        setting = self.camera_risk.mode(mode)
        if frame.rgb is None or frame.depth is None or self.raster.size == 0:
            return self.empty(frame.t, mode)
        k = frame.intrinsics
        depth = frame.depth
        H = depth.shape[0]
        w_rec, h_rec = setting.resolution
        half = (k.width / 2) * (k.fy / k.fx) * (h_rec / w_rec)       # = fy tan(vfov / 2) at the mode's hfov
        vc = np.arange(H) + 0.5 - k.cy
        rows = np.flatnonzero(np.abs(vc) <= half + 1e-9)
        if len(rows) == 0:
            return self.empty(frame.t, mode)
        v0, v1 = int(rows[0]), int(rows[-1]) + 1
        d = depth[v0:v1]
        if frame.segmentation is not None:
            mask = (frame.segmentation[v0:v1] == GROUND) & np.isfinite(d)
        else:
            mask = np.isfinite(d) & (d > 0)
        vv, uu = np.nonzero(mask)
        if len(vv) == 0:
            return self.empty(frame.t, mode)
        z = d[vv, uu].astype(np.float64)
        xn = (uu + 0.5 - k.cx) / k.fx
        yn = (vv + (v0 + 0.5) - k.cy) / k.fy
        R = np.asarray(frame.rotation, dtype=np.float64)
        pos = np.asarray(frame.position, dtype=np.float64)
        qz = R[2, 0] * xn + R[2, 1] * yn + R[2, 2]           # (R q)_z, q = (xn, yn, 1)
        px = pos[0] + z * (R[0, 0] * xn + R[0, 1] * yn + R[0, 2])
        py = pos[1] + z * (R[1, 0] * xn + R[1, 1] * yn + R[1, 2])
        if frame.segmentation is None:                        # no labels: ground = hits on z = 0
            g = np.abs(pos[2] + z * qz) <= GROUND_TOL_M
            z, qz, px, py = z[g], qz[g], px[g], py[g]
        rid = self.region_at(px, py)
        sel = rid >= 0
        if not sel.any():
            return self.empty(frame.t, mode)
        rid, z, qz = rid[sel], z[sel], qz[sel]
        rho = (k.fx * w_rec / k.width) / z
        area = z * z / (k.fx * k.fy * np.abs(qz))
        nreg = len(self.area_m2)
        pixels = np.bincount(rid, minlength=nreg)
        regions = np.flatnonzero(pixels)
        mx = np.zeros(nreg)
        np.maximum.at(mx, rid, rho)
        L = len(self.thresholds)
        frac = np.empty((len(regions), L))
        a = np.where(self.area_m2[regions] > 0, self.area_m2[regions], np.inf)
        for l in range(L):
            s = np.bincount(rid, weights=np.where(rho >= self.thresholds[l], area, 0.0), minlength=nreg)
            frac[:, l] = s[regions] / a
        return FrameExposure(float(frame.t), mode, self.levels, regions.astype(np.int64),
                             pixels[regions].astype(np.int64), mx[regions], frac)


def _rasterise(polygons, res: float) -> tuple[np.ndarray, float, float]:
    """(raster (nx, ny) int32 region id per cell, -1 none; x0, y0 m: its lower-left corner) over
    the polygons' extent; a cell belongs to the polygon holding its centre (the areas do not
    overlap: the first one wins on a shared edge)."""
    live = [(r, p) for r, p in enumerate(polygons) if not p.is_empty and p.area > 0]
    if not live:
        return np.full((0, 0), -1, dtype=np.int32), 0.0, 0.0
    b = np.array([p.bounds for _, p in live])
    x0, y0 = math.floor(b[:, 0].min() / res) * res, math.floor(b[:, 1].min() / res) * res
    nx = int(math.ceil((b[:, 2].max() - x0) / res)) + 1
    ny = int(math.ceil((b[:, 3].max() - y0) / res)) + 1
    out = np.full((nx, ny), -1, dtype=np.int32)
    for r, poly in live:
        bx0, by0, bx1, by1 = poly.bounds
        i0, i1 = max(int((bx0 - x0) / res), 0), min(int(math.ceil((bx1 - x0) / res)) + 1, nx)
        j0, j1 = max(int((by0 - y0) / res), 0), min(int(math.ceil((by1 - y0) / res)) + 1, ny)
        xs = x0 + (np.arange(i0, i1) + 0.5) * res
        ys = y0 + (np.arange(j0, j1) + 0.5) * res
        gx, gy = np.meshgrid(xs, ys, indexing="ij")
        shapely.prepare(poly)
        inside = shapely.contains_xy(poly, gx, gy)
        sub = out[i0:i1, j0:j1]
        sub[inside & (sub < 0)] = r
    return out, float(x0), float(y0)
