"""The camera sensing model: which regions the detector can find from each cell in each camera mode.

The paper's grid senses every region within R cells, whatever the camera does, even pitched up
with no ground in view. This model asks the camera instead, with the geometry of the camera risk
model (:mod:`.exposure`: the mode's frustum from ``[camera_modes]``, occlusion by a ray march
through the city's 0.5 m height map). Region m (a residential cell) belongs to building b
(``GridMap.cell_building`` at its cell; every region of a building is found together, as the
detector boxes buildings). From a camera at the centre of cell c in mode k, b is *detectable* when

* at least ``f_min`` of b's surface (roof at its top and walls from its base, sampled at <= 1 m,
  each sample weighted by the area it stands for) faces the camera, lies inside the frustum of the
  mode's recorded frame (depth > 0.1 m) and is unoccluded (the segment from the sample to the
  camera clears the height map; b's own raster is skipped within 0.5 m of the sample), and
* b is at least N px across in the detector's input: ``extent * focal_det / depth``, where
  ``extent`` (m) is the shorter side of b's footprint's minimum rotated rectangle, ``depth`` (m)
  the mean depth along the optical axis of b's samples in view (weighted as above), and
  ``focal_det`` = the mode's focal_px (recorded width) scaled by ``detector_width_px / recorded
  width`` (the frame downscaled to the detector's 416 px).

N, f_min and the detector width are params.toml ``[sensing]`` (estimates until the detector's
calibration measures them). A mode whose frame shows no ground (every ray of it at or above the
horizon: ``privacy``, pitched 30 deg up, its lower edge 6 deg above the horizon) senses nothing,
whatever rises into it: a detection counts only where its box's ray down to the building's base
meets the ground (the perception's rule against ghosts, issue 26), and a building the frame cuts
off above the horizon gives none. By geometry alone such a frame would see a block taller than
the camera (a 30 m block 20 m away, from 5 m up); over Portland's low houses nothing at all.

The result reaches the planner as data: a :class:`planner.model.RegionViews` (per mode, a CSR map
from flat cell index to region indices), attached as ``GridWorld.views``; the planner's ``camera``
sensing model (:mod:`planner.sensing`) only looks it up.

Computation (:func:`compute_views`): per building (numba, parallel over buildings), the candidate
camera cells are those whose frustum, clipped to the building's height range and to the farthest
depth at which it is still N px across, can reach its footprint's bounding box (per mode, layer
and 3 m height band, from 65 x 65 rays of the frame); for each candidate cell and mode, every
front-facing sample in the frustum is ray-marched once per cell (shared by the modes), and a
(cell, mode) stops as soon as its answer cannot change (the depths of the building's box corners
make the pixel test certain or impossible; enough surface seen, or too little left). Modes of one
geometry (``nominal`` and ``reduced``: one nadir frustum, one focal length once scaled to the
detector's input) are computed once. Measured on portland-gateway-100 (1483 regions, 774
residential buildings; the 2-core shared AMD EPYC): 5-9 s cold, 0.01-0.02 s from the cache.
Cached by content hash (:func:`views_key`) under ``<cache>/views/``, like the stencils.

Imports: numpy, numba, shapely, :mod:`.exposure` (its helpers), this package, planner.model.
"""

from __future__ import annotations

import hashlib
import io
import math
import os
import time
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numba
import numpy as np
import shapely
from shapely.geometry.polygon import orient

from planner.model import RegionViews

from ..resources import cache_dir
from ..vehicle.camera_modes import SensingParams
from .camera_risk import CameraRisk
from .exposure import NEAR_M, candidate_cells, footprint_offsets, height_map, mode_arrays, sample_area
from .grid import GridMap

#: Bump when the model, the sampling or the cache layout change: old entries go stale.
VIEWS_FORMAT_VERSION = 2
#: Largest spacing (m) of a building's surface samples, and about the most samples per building.
MAX_SPACING_M = 1.0
MAX_POINTS = 400
#: Wall samples sit this far (m) outside the wall, so the height map's own raster is behind them.
WALL_OFFSET_M = 0.05
#: Height band (m) of the candidate-cell boxes.
BAND_M = 3.0


# --- surface samples -------------------------------------------------------------------------

def sample_surface(footprint, base: float, top: float, max_spacing: float = MAX_SPACING_M,
                   max_points: int = MAX_POINTS) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Samples of a building's roof (at ``top`` m) and walls (``base``..``top`` m): points (n, 3),
    outward unit normals (n, 3) and the area (m^2) each stands for (n,). Spacing <= max_spacing,
    widened so that about max_points samples cover the surface."""
    polys = list(getattr(footprint, "geoms", [footprint]))
    polys = [orient(p, 1.0) for p in polys if not p.is_empty and p.area > 0]
    h = max(float(top) - float(base), 0.0)
    area = sum(p.area for p in polys) + h * sum(p.length for p in polys)
    s = max(max_spacing, math.sqrt(area / max_points)) if area > 0 else max_spacing
    pts, nrm, wts = [], [], []
    for p in polys:
        roof = sample_area(p, max_spacing=s, min_points=1)
        if len(roof):
            pts.append(np.column_stack([roof, np.full(len(roof), float(top))]))
            nrm.append(np.tile([0.0, 0.0, 1.0], (len(roof), 1)))
            wts.append(np.full(len(roof), p.area / len(roof)))
        if h <= 0:
            continue
        nv = max(1, int(math.ceil(h / s)))
        zs = float(base) + (np.arange(nv) + 0.5) * h / nv
        for ring in [p.exterior, *p.interiors]:   # oriented: the solid is on each edge's left
            c = np.asarray(ring.coords)[:, :2]
            for a, b in zip(c[:-1], c[1:]):
                d = b - a
                length = float(np.hypot(*d))
                if length <= 1e-9:
                    continue
                nu = max(1, int(math.ceil(length / s)))
                n2 = np.array([d[1], -d[0]]) / length            # right of the edge: outward
                u = (np.arange(nu) + 0.5) / nu
                xy = a[None] + u[:, None] * d[None] + WALL_OFFSET_M * n2[None]
                xx, zz = np.repeat(xy, nv, axis=0), np.tile(zs, nu)
                pts.append(np.column_stack([xx, zz]))
                nrm.append(np.tile([n2[0], n2[1], 0.0], (len(zz), 1)))
                wts.append(np.full(len(zz), length * h / (nu * nv)))
    if not pts:
        return np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0)
    return np.concatenate(pts), np.concatenate(nrm), np.concatenate(wts)


def footprint_extent(footprint) -> float:
    """The building's least extent (m): the shorter side of its footprint's minimum rotated
    rectangle (what "N px across" measures)."""
    r = footprint.minimum_rotated_rectangle
    if not hasattr(r, "exterior"):      # a degenerate footprint (a line or a point)
        return 0.0
    c = np.asarray(r.exterior.coords)
    sides = np.hypot(*(c[1:3] - c[0:2]).T)
    return float(sides.min())


# --- candidate-cell boxes --------------------------------------------------------------------

def slab_offsets(axes: np.ndarray, tans: np.ndarray, cz: float, zlo: float, zhi: float, max_depth: float,
                 n: int = 65) -> tuple[float, float, float, float] | None:
    """Bounding box (dx0, dy0, dx1, dy1) (m, relative to the camera's xy) of the points in the
    frustum of a camera at height ``cz`` whose height is in [zlo, zhi] m and depth in
    [NEAR_M, max_depth]; None if there are none (a generalisation of exposure.footprint_offsets
    from the ground to a slab)."""
    u = np.linspace(-1.0, 1.0, n)
    uu, vv = np.meshgrid(u, u)
    d = (axes[0][None, None] + uu[..., None] * tans[0] * axes[1][None, None]
         + vv[..., None] * tans[1] * axes[2][None, None])          # rays with depth 1
    dz = d[..., 2]
    lo, hi = zlo - cz, zhi - cz
    with np.errstate(divide="ignore", invalid="ignore"):
        ta, tb = lo / dz, hi / dz
    t0 = np.where(dz > 0, ta, np.where(dz < 0, tb, np.where((lo <= 0) & (hi >= 0), -np.inf, np.inf)))
    t1 = np.where(dz > 0, tb, np.where(dz < 0, ta, np.where((lo <= 0) & (hi >= 0), np.inf, -np.inf)))
    t0 = np.maximum(t0, NEAR_M)
    t1 = np.minimum(t1, max_depth)
    ok = t0 <= t1
    if not ok.any():
        return None
    xs = np.concatenate([(d[..., 0] * t0)[ok], (d[..., 0] * t1)[ok]])
    ys = np.concatenate([(d[..., 1] * t0)[ok], (d[..., 1] * t1)[ok]])
    return float(xs.min()), float(ys.min()), float(xs.max()), float(ys.max())


def band_boxes(gmap: GridMap, axes, tans, max_depth: np.ndarray, top: float) -> np.ndarray:
    """(K, Z, B, 4) boxes of :func:`slab_offsets` per mode, layer and height band [b, b + 1) *
    BAND_M (m), widened by 1 m; empty = (1, 1, 0, 0)."""
    K, Z = len(axes), gmap.shape[2]
    B = max(1, int(math.ceil(top / BAND_M)))
    out = np.tile(np.array([1.0, 1.0, 0.0, 0.0]), (K, Z, B, 1))
    cs = gmap.spec.cell_size
    for m in range(K):
        for k in range(Z):
            for b in range(B):
                r = slab_offsets(axes[m], tans[m], (k + 0.5) * cs, b * BAND_M, (b + 1) * BAND_M, float(max_depth[m]))
                if r is not None:
                    out[m, k, b] = (r[0] - 1.0, r[1] - 1.0, r[2] + 1.0, r[3] + 1.0)
    return out


# --- the kernel ------------------------------------------------------------------------------

@numba.njit(cache=True, inline="always")
def _clear(px, py, pz, cx, cy, cz, hm, hx0, hy0, hres, hmax):
    """Whether the segment from the surface point (px, py, pz) to the camera clears the height
    map (the point's own raster cell, within ``hres`` horizontally, is skipped)."""
    if hmax <= pz and hmax <= cz:
        return True
    if cz <= hmax:
        t_end = 1.0
    elif pz >= hmax:
        return True
    else:
        t_end = (hmax - pz) / (cz - pz)
    dx, dy, dz = cx - px, cy - py, cz - pz
    full = math.sqrt(dx * dx + dy * dy)
    n = int(full * t_end / (0.5 * hres)) + 1
    nx, ny = hm.shape
    for s in range(n):
        t = (s + 0.5) / n * t_end
        if t * full < hres:
            continue
        z = pz + t * dz
        i = int((px + t * dx - hx0) / hres)
        j = int((py + t * dy - hy0) / hres)
        if 0 <= i < nx and 0 <= j < ny and hm[i, j] > z + 1e-3:
            return False
    return True


@numba.njit(parallel=True, cache=True)
def _kernel(pts, nrm, wts, bptr, ibox, bbox, zr, band, obstacles, origin, cs, axes, tans, focal_det, extent,
            n_min, f_min, bboxes, hm, hx0, hy0, hres, hmax, out_ptr, out):
    """For each building b (parallel): each free cell of its box (all layers) and each mode m:
    out[...] = 1 where b is detectable (module docstring). bbox[b]: footprint box (x0, y0, x1,
    y1); zr[b]: its base and top (m); band[b]: its first and last height band; bboxes:
    :func:`band_boxes`. A (cell, mode) is decided as soon as its answer cannot change: enough
    surface seen where the box corners' depths make the pixel test certain, or too little left."""
    nb = len(bptr) - 1
    K = axes.shape[0]
    Z = obstacles.shape[2]
    for b in numba.prange(nb):
        p0, p1 = bptr[b], bptr[b + 1]
        npt = p1 - p0
        if npt == 0:
            continue
        wtot = 0.0
        for q in range(p0, p1):
            wtot += wts[q]
        i0, j0, i1, j1 = ibox[b, 0], ibox[b, 1], ibox[b, 2], ibox[b, 3]
        by = j1 - j0 + 1
        vis = np.empty(npt, dtype=np.int8)
        wv = np.zeros(K)
        dv = np.zeros(K)
        use = np.zeros(K, dtype=np.bool_)
        sure = np.zeros(K, dtype=np.bool_)
        for k in range(Z):
            cz = (k + 0.5) * cs
            for i in range(i0, i1 + 1):
                cx = origin[0] + (i + 0.5) * cs
                for j in range(j0, j1 + 1):
                    if obstacles[i, j, k]:
                        continue
                    cy = origin[1] + (j + 0.5) * cs
                    anym = False
                    for m in range(K):
                        use[m] = False
                        for bb in range(band[b, 0], band[b, 1] + 1):
                            if bboxes[m, k, bb, 0] <= bboxes[m, k, bb, 2] and \
                                    cx + bboxes[m, k, bb, 0] <= bbox[b, 2] and cx + bboxes[m, k, bb, 2] >= bbox[b, 0] and \
                                    cy + bboxes[m, k, bb, 1] <= bbox[b, 3] and cy + bboxes[m, k, bb, 3] >= bbox[b, 1]:
                                use[m] = True
                                anym = True
                                break
                    if not anym:
                        continue
                    base = out_ptr[b] + (((i - i0) * by + (j - j0)) * Z + k) * K
                    # per mode, from the depths of the building's box corners: the pixel test can
                    # be certain (every sample near enough) or impossible (every sample too far)
                    for m in range(K):
                        sure[m] = False
                        if not use[m]:
                            continue
                        zlo, zhi = 1e300, -1e300
                        for c in range(8):
                            qx = (bbox[b, 0] - 0.1 if c & 1 == 0 else bbox[b, 2] + 0.1) - cx
                            qy = (bbox[b, 1] - 0.1 if c & 2 == 0 else bbox[b, 3] + 0.1) - cy
                            qz = (zr[b, 0] if c & 4 == 0 else zr[b, 1]) - cz
                            zc = qx * axes[m, 0, 0] + qy * axes[m, 0, 1] + qz * axes[m, 0, 2]
                            zlo = min(zlo, zc)
                            zhi = max(zhi, zc)
                        dlim = extent[b] * focal_det[m] / n_min
                        if zlo > dlim or zhi <= 0.1:
                            use[m] = False
                        elif zhi <= dlim:
                            sure[m] = True
                    vis[:] = -1
                    wv[:] = 0.0
                    dv[:] = 0.0
                    rem = wtot
                    for q in range(npt):
                        rem -= wts[p0 + q]
                        px, py, pz = pts[p0 + q, 0], pts[p0 + q, 1], pts[p0 + q, 2]
                        dx, dy, dz = px - cx, py - cy, pz - cz
                        # the surface must face the camera
                        if -(dx * nrm[p0 + q, 0] + dy * nrm[p0 + q, 1] + dz * nrm[p0 + q, 2]) > 0.0:
                            for m in range(K):
                                if not use[m]:
                                    continue
                                z = dx * axes[m, 0, 0] + dy * axes[m, 0, 1] + dz * axes[m, 0, 2]
                                if z <= 0.1:
                                    continue
                                x = dx * axes[m, 1, 0] + dy * axes[m, 1, 1] + dz * axes[m, 1, 2]
                                if abs(x) > z * tans[m, 0]:
                                    continue
                                y = dx * axes[m, 2, 0] + dy * axes[m, 2, 1] + dz * axes[m, 2, 2]
                                if abs(y) > z * tans[m, 1]:
                                    continue
                                if vis[q] < 0:
                                    vis[q] = 1 if _clear(px, py, pz, cx, cy, cz, hm, hx0, hy0, hres, hmax) else 0
                                if vis[q] == 0:
                                    continue
                                wv[m] += wts[p0 + q]
                                dv[m] += wts[p0 + q] * z
                        # decided early: enough surface seen where the pixel test is certain, or
                        # too little left to see
                        left = False
                        for m in range(K):
                            if not use[m]:
                                continue
                            if sure[m] and wv[m] > 0.0 and wv[m] >= f_min * wtot:
                                out[base + m] = 1
                                use[m] = False
                            elif wv[m] + rem < f_min * wtot:
                                use[m] = False
                            else:
                                left = True
                        if not left:
                            break
                    for m in range(K):
                        if use[m] and wv[m] > 0.0 and wv[m] >= f_min * wtot and \
                                extent[b] * focal_det[m] * wv[m] / dv[m] >= n_min:
                            out[base + m] = 1


# --- views -----------------------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class CameraViews:
    """The camera sensing model's view table of a world and what its build cost (s, cache hit)."""

    views: RegionViews
    seconds: float
    from_cache: bool
    key: str


def detector_focal_px(model: CameraRisk, params: SensingParams) -> np.ndarray:
    """Per mode, the focal length (px) in the detector's input: focal_px at the recorded width
    scaled by detector_width_px / recorded width."""
    return np.array([m.focal_px * params.detector_width_px / m.resolution[0] for m in model.modes], dtype=np.float64)


def region_buildings(gmap: GridMap, centres: np.ndarray) -> np.ndarray:
    """The building (index into ``gmap.city.buildings``) of each region's cell, -1 for none."""
    c = np.asarray(centres, dtype=np.int64).reshape(-1, 3)
    if not len(c):
        return np.zeros(0, dtype=np.int64)
    return gmap.cell_building[c[:, 0], c[:, 1], c[:, 2]].astype(np.int64)


def compute_views(gmap: GridMap, centres: np.ndarray, model: CameraRisk, params: SensingParams) -> RegionViews:
    """The :class:`RegionViews` of ``gmap``'s regions (``centres``, the grid world's order) under
    the camera modes of ``model`` and the constants ``params`` (see the module docstring)."""
    city = gmap.city
    X, Y, Z = gmap.shape
    K = len(model.modes)
    cs = gmap.spec.cell_size
    e0, n0 = gmap.spec.origin
    rb = region_buildings(gmap, centres)
    blds = np.unique(rb[rb >= 0])
    axes_all, tans_all, _ = mode_arrays(model.modes)
    focal_all = detector_focal_px(model, params)
    # modes of one geometry (nominal and reduced: the same nadir frustum, and the same focal
    # length once scaled to the detector's input) are computed once
    geo = np.round(np.concatenate([axes_all.reshape(K, -1), tans_all, focal_all[:, None]], axis=1), 9)
    _, first, of_mode = np.unique(geo, axis=0, return_index=True, return_inverse=True)
    of_mode = of_mode.reshape(-1)
    axes, tans, focal = axes_all[first], tans_all[first], focal_all[first]
    Ku = len(first)
    pts_l, nrm_l, wts_l, lens = [], [], [], []
    ext = np.zeros(len(blds))
    bbox = np.zeros((len(blds), 4))
    band = np.zeros((len(blds), 2), dtype=np.int64)
    tops = np.zeros(len(blds))
    for n, bi in enumerate(blds):
        b = city.buildings[int(bi)]
        p, nr, w = sample_surface(b.footprint, b.base, b.base + b.height)
        pts_l.append(p)
        nrm_l.append(nr)
        wts_l.append(w)
        lens.append(len(p))
        ext[n] = footprint_extent(b.footprint)
        bbox[n] = b.footprint.bounds
        tops[n] = b.base + b.height
        band[n] = (int(b.base // BAND_M), max(int(math.ceil((b.base + b.height) / BAND_M)) - 1, int(b.base // BAND_M)))
    views_out: list[np.ndarray] = []
    if len(blds) and sum(lens):
        pptr = np.concatenate([[0], np.cumsum(lens)]).astype(np.int64)
        pts, nrm, wts = np.concatenate(pts_l), np.concatenate(nrm_l), np.concatenate(wts_l)
        # the farthest depth at which a building is still N px across, per mode (the largest building)
        max_depth = focal * float(ext.max()) / params.min_pixels
        bboxes = band_boxes(gmap, axes, tans, max_depth, float(tops.max()) + BAND_M)
        band = np.minimum(band, bboxes.shape[2] - 1)
        ibox = np.zeros((len(blds), 4), dtype=np.int64)
        for n in range(len(blds)):
            sel = bboxes[:, :, band[n, 0]:band[n, 1] + 1].reshape(-1, 4)
            sel = sel[sel[:, 0] <= sel[:, 2]]
            if not len(sel) or lens[n] == 0:
                ibox[n] = (0, 0, -1, -1)
                continue
            reach = (sel[:, 0].min(), sel[:, 1].min(), sel[:, 2].max(), sel[:, 3].max())
            ibox[n] = candidate_cells(gmap, reach, tuple(bbox[n]))
        sizes = np.where(ibox[:, 2] >= ibox[:, 0], (ibox[:, 2] - ibox[:, 0] + 1) * (ibox[:, 3] - ibox[:, 1] + 1), 0)
        sizes = np.maximum(sizes, 0) * Z * Ku
        out_ptr = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
        out = np.zeros(int(out_ptr[-1]), dtype=np.int8)
        e_ext = (e0 - 200.0, n0 - 200.0, e0 + X * cs + 200.0, n0 + Y * cs + 200.0)
        hm, hx0, hy0, hres = height_map(city, e_ext)
        hmax = float(hm.max()) if hm.size else 0.0
        zr = np.array([[city.buildings[int(bi)].base, city.buildings[int(bi)].base + city.buildings[int(bi)].height]
                       for bi in blds], dtype=np.float64)
        _kernel(pts, nrm, wts, pptr, ibox, bbox, zr, band, np.ascontiguousarray(gmap.obstacles), np.array([e0, n0]),
                float(cs), axes, tans, focal, ext, float(params.min_pixels), float(params.min_surface_fraction),
                bboxes, hm, hx0, hy0, hres, hmax, out_ptr, out)
        # per building: the (mode, flat cell) pairs it is detectable from
        regions_of = {int(bi): np.flatnonzero(rb == bi) for bi in blds}
        for n, bi in enumerate(blds):
            i0, j0, i1, j1 = ibox[n]
            if i1 < i0 or j1 < j0:
                continue
            block = out[out_ptr[n]:out_ptr[n + 1]].reshape(i1 - i0 + 1, j1 - j0 + 1, Z, Ku)
            hit = np.argwhere(block)
            if not len(hit):
                continue
            flat = np.ravel_multi_index((hit[:, 0] + i0, hit[:, 1] + j0, hit[:, 2]), (X, Y, Z))
            regs = regions_of[int(bi)]
            for m in range(K):                     # every mode of the hit's geometry
                sel = hit[:, 3] == of_mode[m]
                if sel.any():
                    views_out.append(np.column_stack([np.full(int(sel.sum()) * len(regs), m),
                                                      np.repeat(flat[sel], len(regs)),
                                                      np.tile(regs, int(sel.sum()))]))
    triples = np.concatenate(views_out) if views_out else np.zeros((0, 3), dtype=np.int64)
    blind = [m for m in range(K) if not shows_ground(axes_all[m], tans_all[m])]
    if blind and len(triples):
        triples = triples[~np.isin(triples[:, 0], blind)]
    return views_from_triples(model.mode_names, (X, Y, Z), len(rb), triples)


def shows_ground(axes: np.ndarray, tans: np.ndarray) -> bool:
    """Whether some ray of a frame (camera ``axes``, tan half-FOVs ``tans``) points below the
    horizon, so that part of the frame shows the ground (at any altitude above it)."""
    return footprint_offsets(axes, tans, 1.0, math.inf) is not None


def views_from_triples(modes, shape, n_regions: int, triples: np.ndarray) -> RegionViews:
    """A :class:`RegionViews` from (mode index, flat cell, region) rows (any order, repeats allowed)."""
    K = len(modes)
    C = int(np.prod(shape))
    t = np.asarray(triples, dtype=np.int64).reshape(-1, 3)
    n = max(int(n_regions), 1)
    key = np.unique((t[:, 0] * C + t[:, 1]) * n + t[:, 2])       # sorted by mode, cell, region; once each
    row, reg = key // n, key % n
    counts = np.bincount(row, minlength=K * C)
    cum = np.concatenate([[0], np.cumsum(counts)])
    ptr = np.stack([cum[k * C:(k + 1) * C + 1] for k in range(K)])
    return RegionViews(tuple(modes), tuple(shape), int(n_regions), ptr, reg)


def views_key(city_key: str, gmap: GridMap, centres: np.ndarray, model: CameraRisk, params: SensingParams) -> str:
    """sha256 over everything the views depend on: the city (its mesh key), the grid, the regions
    and their buildings, the modes' physical settings and the sensing constants."""
    hs = hashlib.sha256()
    hs.update(f"scmp-sim camera views v{VIEWS_FORMAT_VERSION}\n{city_key}\n".encode())
    hs.update(repr((gmap.spec.origin, gmap.spec.cell_size, gmap.spec.shape)).encode())
    hs.update(np.ascontiguousarray(centres, dtype=np.int64).tobytes())
    hs.update(np.ascontiguousarray(region_buildings(gmap, centres), dtype=np.int64).tobytes())
    hs.update(np.ascontiguousarray(gmap.obstacles).tobytes())
    hs.update(repr((model.mode_names, model.modes)).encode())
    hs.update(repr(params).encode())
    return hs.hexdigest()


def default_views_cache() -> Path:
    return cache_dir() / "views"


def camera_views(gmap: GridMap, centres: np.ndarray, model: CameraRisk, params: SensingParams,
                 cache: Path | None = None, use_cache: bool = True) -> CameraViews:
    """The camera sensing model's view table of ``gmap``'s regions, from the cache when an entry
    of the same content exists (written otherwise)."""
    from .mesh import city_key  # trimesh (world.mesh): heavy, only for the city's cache key

    t0 = time.perf_counter()
    key = views_key(city_key(gmap.city), gmap, centres, model, params)
    root = Path(cache) if cache is not None else default_views_cache()
    path = root / f"{key[:24]}.npz"
    if use_cache and path.exists():
        try:
            with np.load(path, allow_pickle=False) as z:
                v = RegionViews(tuple(str(m) for m in z["modes"]), tuple(int(s) for s in z["shape"]),
                                int(z["n_regions"]), z["ptr"], z["regions"])
            if v.n_regions == len(centres) and v.shape == tuple(gmap.shape):
                return CameraViews(v, time.perf_counter() - t0, True, key)
        except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile):
            pass  # a broken (truncated, foreign) entry is rebuilt below and overwritten
    v = compute_views(gmap, centres, model, params)
    if use_cache:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(f".{os.getpid()}.tmp.npz")
        buf = io.BytesIO()
        np.savez(buf, modes=np.array(v.modes), shape=np.array(v.shape), n_regions=np.array(v.n_regions),
                 ptr=v.ptr, regions=v.regions.astype(np.int32))
        tmp.write_bytes(buf.getvalue())
        os.replace(tmp, path)
    return CameraViews(v, time.perf_counter() - t0, False, key)


# --- the detector's measured rates ----------------------------------------------------------

def entry_geometry(views: RegionViews, gmap: GridMap, centres: np.ndarray, model: CameraRisk,
                   params: SensingParams) -> tuple[np.ndarray, np.ndarray]:
    """Per entry of ``views`` (mode, cell, region): the region's building's least extent in the
    detector's input (px: ``footprint_extent * focal_det / depth``, depth along the mode's optical
    axis from the cell's centre to the footprint's centroid at mid-height) and its off-nadir
    angle (deg, 0 straight down), as ``scmp-sim perception sensing-table`` bins its buildings."""
    city = gmap.city
    K = len(views.modes)
    C = int(np.prod(views.shape))
    n = len(views.regions)
    if n == 0:
        return np.zeros(0), np.zeros(0)
    counts = np.diff(views.ptr, axis=1).reshape(-1)
    row = np.repeat(np.arange(K * C), counts)
    mode, flat = row // C, row % C
    i, j, k = np.unravel_index(flat, views.shape)
    cs = gmap.spec.cell_size
    e0, n0 = gmap.spec.origin
    cam = np.column_stack([e0 + (i + 0.5) * cs, n0 + (j + 0.5) * cs, (k + 0.5) * cs])
    rb = region_buildings(gmap, centres)
    blds = np.unique(rb[rb >= 0])
    cen = np.zeros((len(rb), 3))
    ext = np.zeros(len(rb))
    for bi in blds:
        b = city.buildings[int(bi)]
        c = b.footprint.centroid
        sel = rb == bi
        cen[sel] = (c.x, c.y, b.base + 0.5 * b.height)
        ext[sel] = footprint_extent(b.footprint)
    axes, _, _ = mode_arrays(model.modes)
    focal = detector_focal_px(model, params)
    v = cen[views.regions] - cam
    depth = np.einsum("ij,ij->i", v, axes[mode, 0])
    px = ext[views.regions] * focal[mode] / np.maximum(depth, 0.1)
    ang = np.degrees(np.arccos(np.clip(-v[:, 2] / np.maximum(np.linalg.norm(v, axis=1), 1e-9), -1.0, 1.0)))
    return px, ang


def detection_probabilities(views: RegionViews, gmap: GridMap, centres: np.ndarray, model: CameraRisk,
                            params: SensingParams, table) -> RegionViews:
    """``views`` with the detector's measured rates (``prob`` per entry from ``table``, a
    :class:`scmp_sim.world.detector_table.SensingTable`, at :func:`entry_geometry`; the false-alarm
    rate per frame of each mode, 0 for a mode the table did not measure): what the planner's
    ``camera-detector`` model draws with."""
    px, ang = entry_geometry(views, gmap, centres, model, params)
    prob = np.clip(table.lookup(px, ang), 0.0, 1.0) if len(px) else np.zeros(0)
    fa = np.array([table.false_alarm_rate(m) for m in views.modes], dtype=np.float64)
    return views.with_rates(prob, fa)
