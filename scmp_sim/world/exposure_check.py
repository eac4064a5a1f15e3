"""The camera model's per-level visible fractions F_l for one (cell, mode): what :mod:`.exposure`
folds into its stencils (``h * sum_l w_l F_l``) before the weights, for checking the model
against rendered frames (tests/test_exposure_meter.py, :mod:`scmp_sim.sensing.exposure_meter`).

It is the same model, not a second one: the area lattice (:func:`.exposure.sample_area`), the
0.5 m height map over the grid's extent grown by 200 m (:func:`.exposure.height_map`, as
:func:`.exposure.compute_stencils` builds it), the camera axes and tan half-FOVs
(:func:`.exposure.mode_arrays`), the near plane and the occlusion march
(:func:`.exposure._visible`) are exposure.py's own; only the loop is new: one cell and mode, the
given regions, no parallelism, no weighting (a small numba function below, compiled once and
cached like exposure.py's kernel).

Imports: numpy, numba, :mod:`.exposure`, :mod:`.grid`, :mod:`.private_areas`, :mod:`.camera_risk`.
"""

from __future__ import annotations

import numba
import numpy as np

from .exposure import NEAR_M, _visible, height_map, mode_arrays, sample_area
from .grid import GridMap
from .private_areas import PrivateAreas
from .camera_risk import CameraRisk


@numba.njit(cache=True)
def _fractions(pts, pptr, sel, cx, cy, cz, axes, tans, focal, thr, near, hm, hx0, hy0, hres, hmax, out):
    """out[s, l] = fraction of region sel[s]'s points in the frustum, unoccluded and seen at
    density >= thr[l], from the camera at (cx, cy, cz) with ``axes`` (rows: optical axis, right,
    down) — the loop body of exposure._kernel for one cell and one mode."""
    L = len(thr)
    for s in range(len(sel)):
        r = sel[s]
        p0, p1 = pptr[r], pptr[r + 1]
        npt = p1 - p0
        if npt == 0:
            continue
        for q in range(p0, p1):
            dx = pts[q, 0] - cx
            dy = pts[q, 1] - cy
            dz = -cz
            z = dx * axes[0, 0] + dy * axes[0, 1] + dz * axes[0, 2]
            if z <= near:
                continue
            x = dx * axes[1, 0] + dy * axes[1, 1] + dz * axes[1, 2]
            if abs(x) > z * tans[0]:
                continue
            y = dx * axes[2, 0] + dy * axes[2, 1] + dz * axes[2, 2]
            if abs(y) > z * tans[1]:
                continue
            rho = focal / z
            if rho < thr[0]:
                continue
            if not _visible(pts[q, 0], pts[q, 1], cx, cy, cz, hm, hx0, hy0, hres, hmax):
                continue
            for l in range(L):
                if rho >= thr[l]:
                    out[s, l] += 1.0
        for l in range(L):
            out[s, l] /= npt


class ModelProbe:
    """The model's inputs of one world, built once (lattice points of every area, the height
    map, the mode arrays), for :meth:`fractions` calls at many cells."""

    def __init__(self, gmap: GridMap, areas: PrivateAreas, camera_risk: CameraRisk) -> None:
        self.gmap, self.areas, self.camera_risk = gmap, areas, camera_risk
        pts = [sample_area(p) for p in areas.polygons]
        lens = [len(p) for p in pts]
        self.pptr = np.concatenate([[0], np.cumsum(lens)]).astype(np.int64)
        self.pts = np.concatenate(pts) if self.pptr[-1] else np.zeros((0, 2))
        self.axes, self.tans, self.focal = mode_arrays(camera_risk.modes)
        self.thr = np.asarray(camera_risk.privacy.px_per_m, dtype=np.float64)
        cs = gmap.spec.cell_size
        X, Y, _ = gmap.shape
        e0, n0 = gmap.spec.origin
        ext = (e0 - 200.0, n0 - 200.0, e0 + X * cs + 200.0, n0 + Y * cs + 200.0)
        self.hm, self.hx0, self.hy0, self.hres = height_map(gmap.city, ext)
        self.hmax = float(self.hm.max()) if self.hm.size else 0.0

    def fractions(self, region_ids, cell, mode_name: str) -> np.ndarray:
        """(n, L) float64: F_l of each of ``region_ids`` from the camera at ``cell``'s centre
        (i, j, k; height (k + 0.5) cell sizes, as the kernel places it) in planner mode
        ``mode_name``."""
        sel = np.asarray(region_ids, dtype=np.int64).reshape(-1)
        m = self.camera_risk.mode_names.index(mode_name)
        cs = self.gmap.spec.cell_size
        e0, n0 = self.gmap.spec.origin
        i, j, k = (int(c) for c in cell)
        out = np.zeros((len(sel), len(self.thr)))
        if len(sel) and self.pptr[-1]:
            _fractions(self.pts, self.pptr, sel, e0 + (i + 0.5) * cs, n0 + (j + 0.5) * cs, (k + 0.5) * cs,
                       np.ascontiguousarray(self.axes[m]), np.ascontiguousarray(self.tans[m]), float(self.focal[m]),
                       self.thr, NEAR_M, self.hm, self.hx0, self.hy0, self.hres, self.hmax, out)
        return out


_PROBES: dict[tuple[int, int, int], ModelProbe] = {}


def model_fractions(gmap: GridMap, areas: PrivateAreas, camera_risk: CameraRisk, region_ids, cell,
                    mode_name: str) -> np.ndarray:
    """(n, L): the model's visible fraction of each region's private area at >= each DORI level
    from ``cell`` in ``mode_name`` (see :class:`ModelProbe`; the probe of the last few
    (gmap, areas, camera_risk) triples is kept in memory)."""
    key = (id(gmap), id(areas), id(camera_risk))
    probe = _PROBES.get(key)
    if probe is None or probe.gmap is not gmap or probe.areas is not areas or probe.camera_risk is not camera_risk:
        if len(_PROBES) >= 4:
            _PROBES.pop(next(iter(_PROBES)))
        probe = _PROBES[key] = ModelProbe(gmap, areas, camera_risk)
    return probe.fractions(region_ids, cell, mode_name)
