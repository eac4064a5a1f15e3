"""The camera risk model: what the gimbal camera resolves of each private area, as planner stencils.

Eq (1)'s spheres end a region's risk 1-2 cells (10-20 m) from its centre; a Zenmuse Z3 at 4K
observes people about 40 m away on its wide end. This model replaces the sphere by what the camera
takes. For region m (a residential cell, with its private area A_m, see :mod:`.private_areas`),
camera cell c and camera mode k (:class:`~scmp_sim.vehicle.camera_modes.CameraModeSetting`: gimbal
pitch and world-fixed yaw, focal length, recording resolution):

    pr(c, k, m) = h_m * sum_l w_l * F_l(c, k, m)        (inf where |c - c_m| <= r_low; with
                                                          [privacy] presence = "yard" also within r_low of A_m)

F_l: the fraction of A_m's area that is inside the recorded frame's frustum, not occluded by a
building (a ray from the ground point to the camera clears the city's height map) and seen at
a pixel density >= the DORI level's (IEC EN 62676-4: detect 25, observe 62.5, recognise 125,
identify 250 px/m). The density of a ground point is ``focal_px / depth``: pixels per metre across
the line of sight, on a target facing the camera (a standing person), as DORI defines it; focal_px
= focal length / pixel pitch at the recorded width, depth = distance along the optical axis
(pinhole: a displacement dx at depth z moves the image by focal_px dx / z; the issue's
``f cos(phi) / (p R)`` has the off-axis factor inverted: R = z / cos(phi), so f / (p z) =
f cos(phi)... / (p R cos^2(phi))... we use the exact pinhole form f / (p z)). The frustum is the
recorded frame's: horizontal field of view 2 atan(sensor width / 2f), vertical from the
recording's aspect ratio. The camera sits at the cell centre; ground at z = 0.

Weights w_l and thresholds come from ``assets/m100/params.toml [privacy]`` (a world's ``[risk]``
overrides them). With the gimbal yaw world-fixed, pr depends on the cell and mode only, so eq (2)'s
per-cell field stays exact for every planner.

Computation (:func:`camera_stencils`): each area is sampled on a lattice (<= 1 m spacing, at least
~100 points); for each region, the candidate camera cells are those whose frustum footprint on the
ground (per mode and layer, from 65 x 65 rays of the frame, within the farthest depth at which
the coarsest level is reached) can reach the area's bounding box; for each point in view and
dense enough, one ray march through a 0.5 m height map of the city decides occlusion (computed
once per point and cell, shared by the modes). numba, parallel over regions. Why numba on a
height map rather than trimesh/embreex or Open3D ray casts against the meshes: the city is
extruded footprints on flat ground, so a height map is exact up to its 0.5 m raster; the march
needs no new dependency (numba is one) and runs inside the kernel, only for the points that are
in view and dense enough, where Embree would need the pairs collected and cast in batches from
Python. Measured on the same 1e6 (ground point, camera) pairs of portland-gateway-100
(BENCHMARKS.md, "stencils", quiet 2-core Xeon): the march 7.1 M rays/s on one thread (13.9 M on
two), embreex direct 10.9 M rays/s on one (1.55x the march per thread), trimesh's ray API on
Embree 1.7 M rays/s; the height map and the meshes agree on 99.04 % of the pairs. The whole cold
build of portland-gateway-100 takes 18 s, 16 s of it in the marches.

Results are cached by content hash (:func:`stencil_key`) under ``<cache>/stencils/``, with the
private areas, like the meshes.

Imports: numpy, numba, shapely, this package, :mod:`scmp_sim.vehicle.camera_modes`, planner.model.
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
import shapely.errors
from shapely.geometry import box

from planner.model import RegionStencils

from ..resources import cache_dir
from ..vehicle.camera_modes import CameraModeSetting
from .city import BuildingClass, City
from .grid import GridMap
from .presence import PRESENCE_MODELS
from .private_areas import PrivateAreas, cached_private_areas
from .camera_risk import CameraRisk

#: Bump when the model, the sampling or the cache layout change: old entries go stale.
STENCIL_FORMAT_VERSION = 5
#: Height map raster (m).
HEIGHT_MAP_RES_M = 0.5
#: Largest lattice spacing (m) of the points sampled on a private area, and the fewest points.
MAX_SPACING_M = 1.0
MIN_POINTS = 100
#: The sampling lattice's turn against east-north (rad), see :func:`sample_area`.
LATTICE_TURN_RAD = 0.3
#: The camera's near plane (m): ground closer to it along the axis is not in view.
NEAR_M = 0.1


# --- geometry --------------------------------------------------------------------------------

def camera_axes(pitch_deg: float, yaw_deg: float) -> np.ndarray:
    """(3, 3) rows: optical axis, image right, image down, in ENU, for a gimbal at ``pitch_deg``
    (-90 straight down) and world yaw ``yaw_deg`` (0 east, 90 north; at nadir the image's top
    points along the yaw)."""
    th, ps = math.radians(pitch_deg), math.radians(yaw_deg)
    a = np.array([math.cos(th) * math.cos(ps), math.cos(th) * math.sin(ps), math.sin(th)])
    r = np.array([math.sin(ps), -math.cos(ps), 0.0])
    d = np.cross(a, r)
    return np.stack([a, r, d])


def mode_arrays(modes: tuple[CameraModeSetting, ...]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per mode: axes (K, 3, 3), tan half-FOVs (K, 2) and focal_px (K,)."""
    axes = np.stack([camera_axes(m.pitch_deg, m.yaw_deg) for m in modes])
    tans = np.array([[math.tan(math.radians(m.hfov_deg) / 2), math.tan(math.radians(m.vfov_deg) / 2)]
                     for m in modes])
    f = np.array([m.focal_px for m in modes], dtype=np.float64)
    return axes, tans, f


def footprint_offsets(axes: np.ndarray, tans: np.ndarray, altitude: float, max_depth: float,
                      n: int = 65) -> tuple[float, float, float, float] | None:
    """Bounding box (dx0, dy0, dx1, dy1) of the ground points (m, relative to the camera's xy) in
    view at ``altitude`` m with depth <= ``max_depth``; None if no ground is in view."""
    u = np.linspace(-1.0, 1.0, n)
    uu, vv = np.meshgrid(u, u)
    d = (axes[0][None, None] + uu[..., None] * tans[0] * axes[1][None, None]
         + vv[..., None] * tans[1] * axes[2][None, None])          # rays with depth 1
    dz = d[..., 2]
    hit = dz < -1e-9
    if not hit.any():
        return None
    t = np.where(hit, altitude / np.where(hit, -dz, 1.0), np.inf)  # depth at the ground
    ok = hit & (t <= max_depth)
    if not ok.any():
        return None
    px, py = (d[..., 0] * t)[ok], (d[..., 1] * t)[ok]
    return float(px.min()), float(py.min()), float(px.max()), float(py.max())


def height_map(city: City, extent: tuple[float, float, float, float], res: float = HEIGHT_MAP_RES_M):
    """(H (nx, ny) float32 roof heights above ground in m, x0, y0, res) over ``extent`` (m)."""
    x0, y0, x1, y1 = extent
    nx, ny = int(math.ceil((x1 - x0) / res)), int(math.ceil((y1 - y0) / res))
    hm = np.zeros((nx, ny), dtype=np.float32)
    for b in city.buildings:
        if b.cls is BuildingClass.IGNORED:
            continue
        bx0, by0, bx1, by1 = b.footprint.bounds
        i0, i1 = max(int((bx0 - x0) / res), 0), min(int(math.ceil((bx1 - x0) / res)), nx)
        j0, j1 = max(int((by0 - y0) / res), 0), min(int(math.ceil((by1 - y0) / res)), ny)
        if i1 <= i0 or j1 <= j0:
            continue
        ii, jj = np.meshgrid(np.arange(i0, i1), np.arange(j0, j1), indexing="ij")
        inside = shapely.contains_xy(b.footprint, x0 + (ii + 0.5) * res, y0 + (jj + 0.5) * res)
        top = np.float32(b.base + b.height)
        sub = hm[i0:i1, j0:j1]
        sub[inside] = np.maximum(sub[inside], top)
    return hm, float(x0), float(y0), float(res)


def sample_area(poly, max_spacing: float = MAX_SPACING_M, min_points: int = MIN_POINTS) -> np.ndarray:
    """Lattice points (n, 2) inside ``poly`` (m): spacing <= max_spacing, about >= min_points.

    The lattice is turned by ``LATTICE_TURN_RAD`` (17.2 deg) about the area's centroid, so that
    no frame edge of a camera at a round yaw (0, 90 deg: the frustum's edges run east / north)
    can run between two lattice rows: a thin strip of an area at a frame's edge then holds
    points in proportion to its area instead of none (measured: recall of the regions the frames
    saw at observe level 0.940 with an east-north lattice)."""
    if poly.is_empty or poly.area <= 0:
        return np.zeros((0, 2))
    s = min(max_spacing, math.sqrt(poly.area / min_points))
    c = poly.centroid
    cx, cy = c.x, c.y
    ct, st = math.cos(LATTICE_TURN_RAD), math.sin(LATTICE_TURN_RAD)
    coords = shapely.get_coordinates(poly)
    u = (coords[:, 0] - cx) * ct + (coords[:, 1] - cy) * st      # lattice frame: u along the turned x
    v = -(coords[:, 0] - cx) * st + (coords[:, 1] - cy) * ct
    us = np.arange(u.min() + s / 2, u.max(), s)
    vs = np.arange(v.min() + s / 2, v.max(), s)
    if len(us) == 0 or len(vs) == 0:
        r = poly.representative_point()
        return np.array([[r.x, r.y]])
    gu, gv = np.meshgrid(us, vs, indexing="ij")
    gu, gv = gu.ravel(), gv.ravel()
    gx = cx + gu * ct - gv * st
    gy = cy + gu * st + gv * ct
    inside = shapely.contains_xy(poly, gx, gy)
    if not inside.any():
        r = poly.representative_point()
        return np.array([[r.x, r.y]])
    return np.stack([gx[inside], gy[inside]], axis=1)


# --- the kernel ------------------------------------------------------------------------------

@numba.njit(cache=True, inline="always")
def _visible(px, py, cx, cy, cz, hm, hx0, hy0, hres, hmax):
    """Whether the segment from ground point (px, py, 0) to the camera clears the height map."""
    if hmax <= 0.0:
        return True
    t_end = 1.0 if cz <= hmax else hmax / cz
    dx, dy = cx - px, cy - py
    full = math.sqrt(dx * dx + dy * dy)
    n = int(full * t_end / (0.5 * hres)) + 1
    nx, ny = hm.shape
    for s in range(n):
        t = (s + 0.5) / n * t_end
        if t * full < hres:  # the point's own raster cell (a wall's raster may bleed into the yard)
            continue
        z = t * cz
        i = int((px + t * dx - hx0) / hres)
        j = int((py + t * dy - hy0) / hres)
        if 0 <= i < nx and 0 <= j < ny and hm[i, j] > z:
            return False
    return True


@numba.njit(parallel=True, cache=True)
def _kernel(pts, pptr, ibox, abox, out_ptr, obstacles, origin, cs, axes, tans, focal, thr, weights, h,
            hm, hx0, hy0, hres, hmax, lboxes, out, counts, level):
    """For each region r (parallel): each cell of its box (i0..i1, j0..j1, all layers) that is not
    an obstacle and each mode k: out[...] = h[r] * sum_l weights[l] * (points seen at >= thr[l]) / n.
    counts[r, k, l]: the largest such count over the box (for diagnostics); level[k, i, j, z]:
    the highest DORI level index at which some point of some region is seen from that cell in mode
    k (max over regions; races between regions only ever write a level that was reached)."""
    nreg = len(pptr) - 1
    K = axes.shape[0]
    L = len(thr)
    Z = obstacles.shape[2]
    for r in numba.prange(nreg):
        p0, p1 = pptr[r], pptr[r + 1]
        npt = p1 - p0
        if npt == 0:
            continue
        i0, j0, i1, j1 = ibox[r, 0], ibox[r, 1], ibox[r, 2], ibox[r, 3]
        by = j1 - j0 + 1
        cnt = np.zeros((K, L), dtype=np.int64)
        vis = np.empty(npt, dtype=np.int8)
        for k in range(Z):
            cz = (k + 0.5) * cs
            for i in range(i0, i1 + 1):
                cx = origin[0] + (i + 0.5) * cs
                for j in range(j0, j1 + 1):
                    if obstacles[i, j, k]:
                        continue
                    cy = origin[1] + (j + 0.5) * cs
                    # a mode only matters where its footprint box at this layer reaches the area
                    anym = False
                    for m in range(K):
                        if lboxes[m, k, 0] <= lboxes[m, k, 2] and \
                                cx + lboxes[m, k, 0] <= abox[r, 2] and cx + lboxes[m, k, 2] >= abox[r, 0] and \
                                cy + lboxes[m, k, 1] <= abox[r, 3] and cy + lboxes[m, k, 3] >= abox[r, 1]:
                            anym = True
                    if not anym:
                        continue
                    vis[:] = -1
                    cnt[:, :] = 0
                    for q in range(npt):
                        dx = pts[p0 + q, 0] - cx
                        dy = pts[p0 + q, 1] - cy
                        dz = -cz
                        for m in range(K):
                            z = dx * axes[m, 0, 0] + dy * axes[m, 0, 1] + dz * axes[m, 0, 2]
                            if z <= 0.1:
                                continue
                            x = dx * axes[m, 1, 0] + dy * axes[m, 1, 1] + dz * axes[m, 1, 2]
                            if abs(x) > z * tans[m, 0]:
                                continue
                            y = dx * axes[m, 2, 0] + dy * axes[m, 2, 1] + dz * axes[m, 2, 2]
                            if abs(y) > z * tans[m, 1]:
                                continue
                            rho = focal[m] / z
                            if rho < thr[0]:
                                continue
                            if vis[q] < 0:
                                vis[q] = 1 if _visible(pts[p0 + q, 0], pts[p0 + q, 1], cx, cy, cz, hm, hx0, hy0,
                                                       hres, hmax) else 0
                            if vis[q] == 0:
                                continue
                            for l in range(L):
                                if rho >= thr[l]:
                                    cnt[m, l] += 1
                    base = out_ptr[r] + (((i - i0) * by + (j - j0)) * Z + k) * K
                    for m in range(K):
                        v = 0.0
                        for l in range(L):
                            v += weights[l] * cnt[m, l]
                            if cnt[m, l] > counts[r, m, l]:
                                counts[r, m, l] = cnt[m, l]
                            if cnt[m, l] > 0 and l > level[m, i, j, k]:
                                level[m, i, j, k] = l
                        out[base + m] = h[r] * v / npt


# --- stencils --------------------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class CameraStencils:
    """The camera model's stencils of a world, its private areas and what the build cost.

    levels: (K, X, Y, Z) int8, per planner mode (the stencils' mode order) and cell, the highest
    DORI level index (``privacy.levels``) at which some region's private area is seen, -1 none:
    what the grid-level experiments count seconds at each level with."""

    stencils: RegionStencils
    areas: PrivateAreas
    levels: np.ndarray
    seconds: float
    from_cache: bool
    key: str


def layer_boxes(gmap: GridMap, axes, tans, focal, thr0) -> np.ndarray:
    """(K, Z, 4) ground-footprint offset boxes (m) per mode and layer; empty = (1, 1, 0, 0)."""
    K, Z = len(focal), gmap.shape[2]
    out = np.tile(np.array([1.0, 1.0, 0.0, 0.0]), (K, Z, 1))
    for m in range(K):
        for k in range(Z):
            b = footprint_offsets(axes[m], tans[m], (k + 0.5) * gmap.spec.cell_size, focal[m] / thr0)
            if b is not None:
                margin = 1.0
                out[m, k] = (b[0] - margin, b[1] - margin, b[2] + margin, b[3] + margin)
    return out


def reach_of(lboxes: np.ndarray) -> tuple[float, float, float, float] | None:
    """The union (dx0, dy0, dx1, dy1) of :func:`layer_boxes`' footprint boxes (m, relative to
    the camera's xy) over modes and layers; None if no mode sees ground from any layer."""
    ok = lboxes[..., 0] <= lboxes[..., 2]
    if not ok.any():
        return None
    return (float(lboxes[..., 0][ok].min()), float(lboxes[..., 1][ok].min()),
            float(lboxes[..., 2][ok].max()), float(lboxes[..., 3][ok].max()))


def candidate_cells(gmap: GridMap, reach, bbox) -> tuple[int, int, int, int]:
    """(i0, j0, i1, j1): the grid columns from which some mode's footprint (``reach``, see
    :func:`reach_of`) can reach an area with bounding box ``bbox`` (x0, y0, x1, y1, m): a camera
    x in [x0 - dx1, x1 - dx0], likewise y; clipped to the grid (i1 < i0 when none)."""
    cs = gmap.spec.cell_size
    e0, n0 = gmap.spec.origin
    X, Y, _ = gmap.shape
    dx0, dy0, dx1, dy1 = reach
    x0, y0, x1, y1 = bbox
    return (max(int(math.floor((x0 - dx1 - e0) / cs - 0.5)), 0), max(int(math.floor((y0 - dy1 - n0) / cs - 0.5)), 0),
            min(int(math.ceil((x1 - dx0 - e0) / cs - 0.5)), X - 1), min(int(math.ceil((y1 - dy0 - n0) / cs - 0.5)), Y - 1))


def compute_stencils(gmap: GridMap, centres: np.ndarray, classes: np.ndarray, h_of_class: np.ndarray,
                     areas: PrivateAreas, model: CameraRisk, city: City | None = None,
                     with_levels: bool = False):
    """Run the model for every region (see the module docstring); ``city`` gives the occluders
    (default ``gmap.city``; an empty city: nothing occludes). Returns the RegionStencils, and
    with ``with_levels`` also the level field (K, X, Y, Z) int8: the highest DORI level index at
    which any region's private area is seen from each cell in each mode (-1: none)."""
    city = gmap.city if city is None else city
    pv = model.privacy
    axes, tans, focal = mode_arrays(model.modes)
    thr = np.asarray(pv.px_per_m, dtype=np.float64)
    weights = np.asarray(pv.weights, dtype=np.float64)
    cs = gmap.spec.cell_size
    X, Y, Z = gmap.shape
    e0, n0 = gmap.spec.origin
    lboxes = layer_boxes(gmap, axes, tans, focal, float(thr[0]))
    # points
    pts_l, lens = [], []
    for poly in areas.polygons:
        p = sample_area(poly)
        pts_l.append(p)
        lens.append(len(p))
    pptr = np.concatenate([[0], np.cumsum(lens)]).astype(np.int64)
    pts = np.concatenate(pts_l) if pts_l and pptr[-1] else np.zeros((0, 2))
    n = len(areas.polygons)
    # per region: cell box (i0, j0, i1, j1) and the area's bbox (x0, y0, x1, y1)
    abox = np.zeros((n, 4), dtype=np.float64)
    reach = reach_of(lboxes)
    ibox = np.zeros((n, 4), dtype=np.int64)
    for r in range(n):
        if lens[r] == 0 or reach is None:
            ibox[r] = (0, 0, -1, -1)
            continue
        p = pts[pptr[r]:pptr[r + 1]]
        ax0, ay0 = p.min(axis=0)
        ax1, ay1 = p.max(axis=0)
        ibox[r] = candidate_cells(gmap, reach, (ax0, ay0, ax1, ay1))
        abox[r] = (ax0, ay0, ax1, ay1)
    K = len(model.modes)
    sizes = np.where(ibox[:, 2] >= ibox[:, 0], (ibox[:, 2] - ibox[:, 0] + 1) * (ibox[:, 3] - ibox[:, 1] + 1), 0) * Z * K
    out_ptr = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
    out = np.zeros(int(out_ptr[-1]), dtype=np.float64)
    counts = np.zeros((n, K, len(thr)), dtype=np.int64)
    level = np.full((K,) + tuple(gmap.shape), -1, dtype=np.int8)
    e_ext = (e0 - 200.0, n0 - 200.0, e0 + X * cs + 200.0, n0 + Y * cs + 200.0)
    hm, hx0, hy0, hres = height_map(city, e_ext)
    hmax = float(hm.max()) if hm.size else 0.0
    h = h_of_class[np.asarray(classes, dtype=np.int64)].astype(np.float64) if n else np.zeros(0)
    if n and pptr[-1]:
        _kernel(pts, pptr, ibox, abox, out_ptr,
                np.ascontiguousarray(gmap.obstacles), np.array([e0, n0]), float(cs), axes, tans, focal, thr,
                weights, h, hm, hx0, hy0, hres, hmax, lboxes, out, counts, level)
    # sparse stencils: offsets from the region's centre cell where some mode is > 0, plus r_low
    offs, vals, lens_s = [], [], []
    rl = pv.r_low_m / cs
    for r in range(n):
        c = np.asarray(centres[r], dtype=np.int64)
        i0, j0, i1, j1 = ibox[r]
        parts_o, parts_v = [], []
        if i1 >= i0 and j1 >= j0:
            block = out[out_ptr[r]:out_ptr[r + 1]].reshape(i1 - i0 + 1, j1 - j0 + 1, Z, K)
            nz = np.argwhere(block.max(axis=3) > 0)
            if len(nz):
                parts_o.append(nz + np.array([i0, j0, 0]) - c)
                parts_v.append(block[nz[:, 0], nz[:, 1], nz[:, 2]].T)
        rr = int(math.floor(rl))
        ax = np.arange(-rr, rr + 1)
        g = np.stack(np.meshgrid(ax, ax, ax, indexing="ij"), axis=-1).reshape(-1, 3)
        g = g[np.sqrt(np.sum(g * g, axis=1)) <= rl]
        near = PRESENCE_MODELS.create(pv.presence, areas.polygons[r], gmap, pv.r_low_m) - c if pv.r_low_m > 0 \
            else np.zeros((0, 3), int)
        if len(near):
            g = np.unique(np.concatenate([g.reshape(-1, 3), near]), axis=0)
        if len(g):
            if parts_o:
                o = parts_o[0]
                keep = ~np.any(np.all(o[:, None, :] == g[None, :, :], axis=2), axis=1)
                parts_o[0], parts_v[0] = o[keep], parts_v[0][:, keep]
            parts_o.append(g)
            parts_v.append(np.full((K, len(g)), np.inf))
        o = np.concatenate(parts_o) if parts_o else np.zeros((0, 3), dtype=np.int64)
        v = np.concatenate(parts_v, axis=1) if parts_v else np.zeros((K, 0))
        offs.append(o)
        vals.append(v)
        lens_s.append(len(o))
    ptr = np.concatenate([[0], np.cumsum(lens_s)]).astype(np.int64)
    off_a = np.concatenate(offs) if offs else np.zeros((0, 3), dtype=np.int64)
    val_a = np.concatenate(vals, axis=1) if vals else np.zeros((K, 0))
    st = RegionStencils(model.mode_names, ptr, off_a, val_a)
    return (st, level) if with_levels else st


def _class_defaults(gmap: GridMap, h_of_class: np.ndarray, areas: PrivateAreas, classes: np.ndarray,
                    model: CameraRisk) -> tuple:
    """Per class: the stencil of a square yard of the class's median area centred on a cell, with
    nothing to occlude it (what a detection the map lacks is given)."""
    a = areas.area_m2
    out = []
    X, Y, Z = gmap.shape
    ci, cj = X // 2, Y // 2
    cx, cy = gmap.cell_centre_local((ci, cj, 0))[:2]
    empty = City("empty", gmap.city.frame, ())
    flat = GridMap(gmap.spec, gmap.frame, np.zeros_like(gmap.cell_class), np.full_like(gmap.cell_building, -1), empty)
    for c in range(len(h_of_class)):
        sel = a[(np.asarray(classes) == c) & (a > 0)]
        med = float(np.median(sel)) if len(sel) else 200.0
        s = math.sqrt(med) / 2
        poly = box(cx - s, cy - s, cx + s, cy + s)
        pa = PrivateAreas((poly,), np.array([-1]), areas.yard_m)
        st = compute_stencils(flat, np.array([[ci, cj, 0]]), np.array([c]), h_of_class, pa, model, city=empty)
        out.append((st.offsets.copy(), st.values.copy()))
    return tuple(out)


def stencil_key(city_key: str, gmap: GridMap, centres: np.ndarray, classes: np.ndarray, h_of_class,
                model: CameraRisk) -> str:
    """sha256 over everything the stencils depend on: the city (its mesh key), the grid, the
    regions, the class impacts, the modes' physical settings and the privacy constants."""
    hs = hashlib.sha256()
    hs.update(f"scmp-sim camera stencils v{STENCIL_FORMAT_VERSION}\n{city_key}\n".encode())
    hs.update(repr((gmap.spec.origin, gmap.spec.cell_size, gmap.spec.shape)).encode())
    hs.update(np.ascontiguousarray(centres, dtype=np.int64).tobytes())
    hs.update(np.ascontiguousarray(classes, dtype=np.int64).tobytes())
    hs.update(np.asarray(h_of_class, dtype=np.float64).tobytes())
    hs.update(repr(model).encode())
    return hs.hexdigest()


def default_stencil_cache() -> Path:
    return cache_dir() / "stencils"


def camera_stencils(gmap: GridMap, centres: np.ndarray, classes: np.ndarray, h_of_class, model: CameraRisk,
                    cache: Path | None = None, use_cache: bool = True) -> CameraStencils:
    """The camera model's stencils and private areas of ``gmap``'s regions, from the cache when
    an entry of the same content exists (written otherwise)."""
    from .mesh import city_key  # trimesh (world.mesh): heavy, only for the city's cache key

    t0 = time.perf_counter()
    h_arr = np.asarray(h_of_class, dtype=np.float64)
    key = stencil_key(city_key(gmap.city), gmap, centres, classes, h_arr, model)
    root = Path(cache) if cache is not None else default_stencil_cache()
    path = root / f"{key[:24]}.npz"
    if use_cache and path.exists():
        try:
            with np.load(path, allow_pickle=False) as z:
                ncls = int(z["n_classes"])
                defaults = tuple((z[f"def_off_{c}"], z[f"def_val_{c}"]) for c in range(ncls))
                st = RegionStencils(tuple(str(m) for m in z["modes"]), z["ptr"], z["offsets"], z["values"], defaults)
                blob, aptr = z["areas_wkb"], z["areas_ptr"]     # each z[...] re-reads the array: once
                polys = tuple(shapely.from_wkb([blob[aptr[i]:aptr[i + 1]].tobytes() for i in range(len(aptr) - 1)]))
                areas = PrivateAreas(polys, z["areas_building"], float(z["yard_m"]))
                levels = z["levels"]
            if st.n_regions == len(centres):
                return CameraStencils(st, areas, levels, time.perf_counter() - t0, True, key)
        except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile, shapely.errors.GEOSException):
            pass  # a broken (truncated, foreign) entry is rebuilt below and overwritten
    areas = cached_private_areas(gmap, model.privacy.yard_m, None if cache is None else Path(cache).parent / "areas")
    st, levels = compute_stencils(gmap, centres, classes, h_arr, areas, model, with_levels=True)
    defaults = _class_defaults(gmap, h_arr, areas, classes, model)
    st = RegionStencils(st.modes, st.ptr, st.offsets, st.values, defaults)
    if use_cache:
        _write(path, st, areas, levels)
    return CameraStencils(st, areas, levels, time.perf_counter() - t0, False, key)


def _write(path: Path, st: RegionStencils, areas: PrivateAreas, levels: np.ndarray) -> None:
    wkb = areas.wkb()
    aptr = np.concatenate([[0], np.cumsum([len(w) for w in wkb])]).astype(np.int64)
    blob = np.frombuffer(b"".join(wkb), dtype=np.uint8)
    arrays = {"modes": np.array(st.modes), "ptr": st.ptr, "offsets": st.offsets.astype(np.int16),
              "values": st.values, "n_classes": np.array(len(st.class_default)),
              "areas_wkb": blob, "areas_ptr": aptr, "areas_building": areas.building,
              "yard_m": np.array(areas.yard_m), "levels": levels}
    for c, (o, v) in enumerate(st.class_default):
        arrays[f"def_off_{c}"] = o
        arrays[f"def_val_{c}"] = v
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(f".{os.getpid()}.tmp.npz")
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    tmp.write_bytes(buf.getvalue())
    os.replace(tmp, path)


