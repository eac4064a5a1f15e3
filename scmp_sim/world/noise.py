"""The noise model: what residents hear (and see) of the drone at their yard, as planner stencils.

The camera risk model prices what the gimbal camera resolves; it rewards flying low (a nadir frame
at 5 m covers a 7 m square), 5 m over a garden, where residents hear and see the drone. This
model prices the drone's presence at each region's yard (its private area,
:mod:`.private_areas`) from each grid cell, independent of the camera mode. Constants:
``assets/m100/params.toml [noise]`` (:mod:`scmp_sim.vehicle.acoustics`, which says which are caps,
rules, physics or assumptions). For region m with yard A_m and impact h_m, and a cell c:

    d      = slant distance (m) from c's centre to A_m's nearest point at receiver height
             (sqrt(d_h^2 + (z_c - receiver_height)^2), d_h the horizontal distance, floored at
             min_distance_m)
    L(d)   = L_WA - 20 lg(d / 1 m) - 11 dB + ground_reflection_db          (dBA; free field,
             spherical spreading from a point source, no air absorption: under 0.5 dB at <= 100 m)
    noise  = h_m * max(0, L(d) + tonal_penalty - L_lim) / 10                 (per second)
    sight  = h_m * s(z_c)   if d_h <= sight_radius_m, else 0                 (per second;
             s = 1 at or below sight_full_m, linear to 0 at sight_zero_m)
    cost   = w_noise * (noise + sight_weight * sight) * step_s               (per grid step)

L_lim: the limit at the mission's time of day (Portland City Code 18.10.010: 55 dBA by day, 50 at
night at a residential property line; 5 dB less for tonal sound, which the tonal penalty carries).
With the shipped 92.1 dB cap, by day every cell farther than 35.9 m (slant) from a yard is free of
noise cost (63.8 m at night). The form (10 dB over the limit for one second = h_m) and the
weights w_noise (``--noise-weight``, params ``weight``) and ``sight_weight`` are assumptions,
not a standard; they are not tuned.

The cost reaches the planner as data, like the camera exposure: a
:class:`planner.model.RegionStencils` table of one row (``GridWorld.cost_stencils``), which the
planner adds to every camera mode's field, so every planner (SC-MP, PP, SC, EXACT) optimises
J = risk + cost unchanged. The build keeps the two terms apart, unweighted, per second
(:attr:`NoiseBuild.parts`), and the loudest level at any yard per cell (:attr:`NoiseBuild.levels`),
so reports show the camera risk and the noise alone.

:data:`NOISE_MODELS` is the axis: ``none`` (no presence cost: the paper's) and ``spherical`` (the
model above). For the outputs: :func:`house_noise` (per private region, from flown positions:
the loudest level and the seconds above the limit) and :func:`level_at_nearest_yard` (a HUD's
number).

Cost: one shapely distance call per region, numpy over the layers; portland-gateway-100's build
(1483 regions, 612 k stencil entries) measured 0.66-0.80 s on the shared 2-core machine, so it
is not cached (the private areas it needs are: 2.4 s cold, shared with the camera model).

Imports: numpy, shapely, :mod:`planner.registry`, :mod:`planner.model`, :mod:`.city`,
:mod:`.grid`, :mod:`.private_areas`, :mod:`scmp_sim.vehicle.acoustics`.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
import shapely
from shapely.geometry import box

from planner.model import RegionStencils
from planner.registry import Registry

from ..vehicle.acoustics import (DEFAULT_TIME_OF_DAY, NoiseParams, check_time_of_day, load_noise)
from .city import WorldDataError
from .grid import GridMap
from .private_areas import PrivateAreas

__all__ = ["NOISE_MODELS", "NoiseBuild", "NoiseTraits", "default_noise_model", "house_noise",
           "level_at_nearest_yard", "level_dba", "measuring_build", "noise_stencils", "sight_factor"]

#: The one row of the planner's cost stencils (mode-independent).
COST_ROW = "all"


@dataclass(frozen=True)
class NoiseTraits:
    """prices_presence: the model puts a cost on the drone's presence (False: ``none``);
    needs_city: it needs the regions' yards (a pure grid world cannot plan with it)."""

    prices_presence: bool
    needs_city: bool


# --- the physics -----------------------------------------------------------------------------

def level_dba(distance_m, params: NoiseParams | None = None):
    """A-weighted sound pressure level (dBA) at slant distance ``distance_m`` (m, scalar or array)
    from the drone: L_WA - 20 lg(d / 1 m) - spherical_loss + ground_reflection, d floored at
    ``min_distance_m``. No tonal penalty (that is the limit's, :meth:`NoiseParams.rated_limit_dba`)."""
    p = params or load_noise()
    d = np.maximum(np.asarray(distance_m, dtype=np.float64), p.min_distance_m)
    out = p.source_lwa_db - p.spherical_loss_db + p.ground_reflection_db - 20.0 * np.log10(d)
    return float(out) if np.ndim(out) == 0 else out


def sight_factor(height_m, params: NoiseParams | None = None):
    """The sight weight s(z) in [0, 1] at height ``height_m`` (m above ground): 1 at or below
    ``sight_full_m``, 0 at or above ``sight_zero_m``, linear in between."""
    p = params or load_noise()
    z = np.asarray(height_m, dtype=np.float64)
    out = np.clip((p.sight_zero_m - z) / (p.sight_zero_m - p.sight_full_m), 0.0, 1.0)
    return float(out) if np.ndim(out) == 0 else out


def _rates(dh: np.ndarray, z: np.ndarray, params: NoiseParams, rated_limit: float):
    """(level dBA, noise per second per unit h, sight per second per unit h) for horizontal
    distances ``dh`` and heights ``z`` (broadcast)."""
    d = np.sqrt(dh * dh + (z - params.receiver_height_m) ** 2)
    lev = level_dba(d, params)
    noise = np.maximum(0.0, lev - rated_limit) / 10.0    # rated_limit = L_lim - tonal: (L + tonal - L_lim) / 10
    sight = np.where(dh <= params.sight_radius_m, sight_factor(z, params), 0.0)
    return lev, noise, sight


# --- the stencils ----------------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class NoiseBuild:
    """The noise model's stencils of a world.

    stencils: the planner's cost (one row, per grid step, weighted: ``GridWorld.cost_stencils``);
    parts: the same offsets with two rows, ``noise`` and ``sight``, per second and unweighted
    (h_m included): the terms alone, for reports; levels: (X, Y, Z) float32, per cell the loudest
    level (dBA) at any yard within reach (0 where none is); params, time_of_day, limit_dba (the
    code's limit), rated_limit_dba (less the tonal penalty: what the level is compared with),
    weight (w_noise), step_s; areas: the private areas used; seconds: the build's wall time."""

    stencils: RegionStencils
    parts: RegionStencils
    levels: np.ndarray
    params: NoiseParams
    time_of_day: str
    limit_dba: float
    rated_limit_dba: float
    weight: float
    step_s: float
    areas: PrivateAreas
    seconds: float

    def seconds_above_limit(self, path: np.ndarray, step_s: float | None = None) -> float:
        """Seconds of a flown grid path (cells (n, 3), the start excluded by the caller) with
        the level at some yard above the rated limit."""
        c = np.asarray(path, dtype=np.int64).reshape(-1, 3)
        if not len(c):
            return 0.0
        lev = self.levels[c[:, 0], c[:, 1], c[:, 2]]
        return float(np.sum(lev > self.rated_limit_dba)) * (self.step_s if step_s is None else step_s)


def _region_stencil(poly, centre, gmap: GridMap, params: NoiseParams, rated_limit: float, reach_m: float,
                    levels: np.ndarray | None):
    """(offsets (n, 3), noise (n,), sight (n,)) of one yard, per unit h and per second; updates
    ``levels`` (the max level field) in place where given."""
    empty = (np.zeros((0, 3), np.int64), np.zeros(0), np.zeros(0))
    if poly is None or poly.is_empty:
        return empty
    cs = gmap.spec.cell_size
    e0, n0 = gmap.spec.origin
    X, Y, Z = gmap.shape
    x0, y0, x1, y1 = poly.bounds
    i0, i1 = max(int(math.floor((x0 - reach_m - e0) / cs)), 0), min(int(math.floor((x1 + reach_m - e0) / cs)), X - 1)
    j0, j1 = max(int(math.floor((y0 - reach_m - n0) / cs)), 0), min(int(math.floor((y1 + reach_m - n0) / cs)), Y - 1)
    if i1 < i0 or j1 < j0:
        return empty
    ii, jj = np.meshgrid(np.arange(i0, i1 + 1), np.arange(j0, j1 + 1), indexing="ij")
    ii, jj = ii.ravel(), jj.ravel()
    dh = shapely.distance(poly, shapely.points(e0 + (ii + 0.5) * cs, n0 + (jj + 0.5) * cs))
    near = dh <= reach_m
    ii, jj, dh = ii[near], jj[near], dh[near]
    z = (np.arange(Z) + 0.5) * cs
    lev, noise, sight = _rates(dh[:, None], z[None, :], params, rated_limit)   # (columns, Z)
    if levels is not None:
        sub = levels[ii, jj, :]
        levels[ii, jj, :] = np.maximum(sub, lev.astype(np.float32))
    keep = (noise > 0) | (sight > 0)
    a, k = np.nonzero(keep)
    off = np.stack([ii[a], jj[a], k], axis=1) - np.asarray(centre, dtype=np.int64)
    return off.astype(np.int64), noise[a, k], sight[a, k]


def noise_stencils(gmap: GridMap, centres: np.ndarray, classes: np.ndarray, h_of_class: np.ndarray,
                   areas: PrivateAreas, params: NoiseParams, time_of_day: str = DEFAULT_TIME_OF_DAY,
                   weight: float | None = None, step_s: float = 2.0) -> NoiseBuild:
    """The noise model's stencils of ``gmap``'s regions (``centres`` (N, 3) cells, ``classes``
    (N,) class indices into ``h_of_class``), their yards ``areas`` (region order), at
    ``time_of_day``, with weight ``weight`` (default params ``weight``) and ``step_s`` seconds
    per grid step (cell size / cruise speed). See the module docstring for the formula."""
    t0 = time.perf_counter()
    tod = check_time_of_day(time_of_day, "time_of_day")
    w = params.weight if weight is None else float(weight)
    if not (math.isfinite(w) and w >= 0):
        raise WorldDataError(f"noise weight must be a finite number >= 0, got {w:g}")
    if not step_s > 0:
        raise WorldDataError(f"noise: the step must last > 0 s, got {step_s:g}")
    rated = params.rated_limit_dba(tod)
    reach = max(params.free_distance_m(tod), params.sight_radius_m)   # the sight term is kept (parts) at any weight
    h_of_class = np.asarray(h_of_class, dtype=np.float64)
    classes = np.asarray(classes, dtype=np.int64).reshape(-1)
    levels = np.zeros(tuple(gmap.shape), dtype=np.float32)
    offs, noises, sights, lens = [], [], [], []
    for r in range(len(centres)):
        o, nz, sg = _region_stencil(areas.polygons[r], centres[r], gmap, params, rated, reach, levels)
        hm = float(h_of_class[classes[r]])
        offs.append(o)
        noises.append(nz * hm)
        sights.append(sg * hm)
        lens.append(len(o))
    ptr = np.concatenate([[0], np.cumsum(lens)]).astype(np.int64)
    off = np.concatenate(offs) if offs else np.zeros((0, 3), np.int64)
    nz = np.concatenate(noises) if noises else np.zeros(0)
    sg = np.concatenate(sights) if sights else np.zeros(0)
    defaults = _class_defaults(gmap, h_of_class, areas, classes, params, rated, reach)
    cost = w * (nz + params.sight_weight * sg) * step_s
    st = RegionStencils((COST_ROW,), ptr, off, cost[None], tuple((o, w * v * step_s) for o, v, _ in defaults))
    parts = RegionStencils(("noise", "sight"), ptr, off, np.stack([nz, sg]),
                           tuple((o, np.stack(ns)) for o, _, ns in defaults))
    return NoiseBuild(st, parts, levels, params, tod, params.limit_dba(tod), rated, w, float(step_s), areas,
                      time.perf_counter() - t0)


def _class_defaults(gmap: GridMap, h_of_class: np.ndarray, areas: PrivateAreas, classes: np.ndarray,
                    params: NoiseParams, rated: float, reach: float):
    """Per class: (offsets, combined-per-second values (L,), (noise, sight)) of a square yard of
    the class's median area centred on the grid's middle cell, offsets from that cell: what a
    detection the map lacks is given (as the camera model does)."""
    X, Y, _ = gmap.shape
    ci, cj = X // 2, Y // 2
    cx, cy = gmap.cell_centre_local((ci, cj, 0))[:2]
    a = areas.area_m2
    out = []
    for c in range(len(h_of_class)):
        sel = a[(classes == c) & (a > 0)]
        med = float(np.median(sel)) if len(sel) else 200.0
        s = math.sqrt(med) / 2
        o, nz, sg = _region_stencil(box(cx - s, cy - s, cx + s, cy + s), (ci, cj, 0), gmap, params, rated, reach,
                                    None)
        hm = float(h_of_class[c])
        out.append((o, (nz + params.sight_weight * sg) * hm, (nz * hm, sg * hm)))
    return out


# --- the registry ----------------------------------------------------------------------------

def _none(gmap, world, areas, params, time_of_day, weight, step_s):
    """No presence cost: the planner's objective is the risk model's alone (the paper's)."""
    return None


def _spherical(gmap, world, areas, params, time_of_day, weight, step_s):
    """The spherical-spreading model's stencils (module docstring)."""
    h = np.array([rc.h for rc in world.risk_classes], dtype=np.float64)
    return noise_stencils(gmap, world.region_centres, world.region_classes, h, areas, params, time_of_day,
                          weight, step_s)


#: The noise models: factory(gmap, world, areas, params, time_of_day, weight, step_s) -> NoiseBuild | None.
NOISE_MODELS: Registry[NoiseTraits] = Registry("noise model", WorldDataError, "--noise-model", NoiseTraits)
NOISE_MODELS.register("none", _none, "no cost for the drone's presence (the paper's objective)",
                      capabilities=NoiseTraits(prices_presence=False, needs_city=False))
NOISE_MODELS.register("spherical", _spherical,
                      "sound above the limit at each yard (free-field spherical spreading) and low flight in sight",
                      aliases=("noise",), capabilities=NoiseTraits(prices_presence=True, needs_city=True))


def default_noise_model(risk_needs_city: bool) -> str:
    """The noise model a run uses when none is named: the first that prices presence where the
    risk model is one of yards (a city: the camera model's "new defaults"), the first that does
    not where it is the paper's sphere model (which keeps the paper's numbers)."""
    for name, entry in NOISE_MODELS.items():
        if entry.capabilities.prices_presence == bool(risk_needs_city):
            return name
    return NOISE_MODELS.names[0]


def measuring_build(gmap: GridMap, world, areas: PrivateAreas, time_of_day: str, step_s: float) -> NoiseBuild:
    """The first presence-pricing model's build at weight 0 with params.toml's constants: what a
    run that did not plan with noise is measured with (the same level field and terms)."""
    entry = next(e for e in NOISE_MODELS.entries() if e.capabilities.prices_presence)
    return entry(gmap, world, areas, load_noise(), time_of_day, 0.0, step_s)


# --- for the outputs -------------------------------------------------------------------------

class _Yards:
    """An STRtree over the non-empty yards of ``areas`` (kept per areas object)."""

    def __init__(self, areas: PrivateAreas):
        self.areas = areas
        self.index = np.array([i for i, p in enumerate(areas.polygons) if p is not None and not p.is_empty],
                              dtype=np.int64)
        self.polys = np.array([areas.polygons[i] for i in self.index], dtype=object)
        self.tree = shapely.STRtree(self.polys)


_TREES: dict[int, _Yards] = {}


def _yards(areas: PrivateAreas) -> _Yards:
    y = _TREES.get(id(areas))
    if y is None or y.areas is not areas:
        if len(_TREES) > 8:
            _TREES.clear()
        y = _TREES[id(areas)] = _Yards(areas)
    return y


#: How far (m, horizontally) :func:`house_noise` looks for a yard from each position; farther
#: yards' levels (below L(100 m) = 41 dBA with the shipped cap) are reported as None.
HOUSE_REACH_M = 100.0


def house_noise(positions_m: np.ndarray, dt_s: float, areas: PrivateAreas, params: NoiseParams | None = None,
                time_of_day: str = DEFAULT_TIME_OF_DAY) -> list[dict]:
    """Per private region (``areas``' order), what its residents heard of a flight.

    positions_m: (n, 3) flown positions, local ENU metres of the city frame (the areas' frame), z
    the height above ground; dt_s: seconds each position stands for (the sampling interval).
    Returns one dict per region: ``region`` (index), ``noise_max_dba`` (the loudest level at its
    yard, dBA, no tonal penalty; None when no position came within :data:`HOUSE_REACH_M`
    horizontally (or the free distance, if that is farther) or the region has no yard), ``noise_seconds_above_limit`` (seconds with the level
    plus the tonal penalty above the limit), ``limit_dba`` (the code's limit at ``time_of_day``)
    and ``rated_limit_dba`` (that less the tonal penalty: the level it is compared with)."""
    p = params or load_noise()
    tod = check_time_of_day(time_of_day, "time_of_day")
    rated = p.rated_limit_dba(tod)
    pos = np.asarray(positions_m, dtype=np.float64).reshape(-1, 3)
    n = len(areas.polygons)
    peak = np.full(n, -np.inf)
    above = np.zeros(n, dtype=np.int64)
    y = _yards(areas)
    if len(pos) and len(y.index):
        pts = shapely.points(pos[:, 0], pos[:, 1])
        reach = max(HOUSE_REACH_M, 1.01 * p.free_distance_m(tod))   # never short of the limit's reach
        qi, ti = y.tree.query(pts, predicate="dwithin", distance=reach)
        if len(qi):
            dh = shapely.distance(pts[qi], y.polys[ti])
            lev = level_dba(np.sqrt(dh * dh + (pos[qi, 2] - p.receiver_height_m) ** 2), p)
            reg = y.index[ti]
            np.maximum.at(peak, reg, lev)
            np.add.at(above, reg, (lev > rated).astype(np.int64))
    return [{"region": r, "noise_max_dba": float(peak[r]) if np.isfinite(peak[r]) else None,
             "noise_seconds_above_limit": float(above[r]) * float(dt_s), "limit_dba": p.limit_dba(tod),
             "rated_limit_dba": rated} for r in range(n)]


def level_at_nearest_yard(position_m, areas: PrivateAreas, params: NoiseParams | None = None) -> tuple[float, int]:
    """(level dBA, region index) at the yard nearest to ``position_m`` (x, y, z local ENU m, z
    above ground): the HUD's number. Nearest horizontally, which is nearest in slant distance too
    (every yard is at the same receiver height). (-inf, -1) when no region has a yard."""
    p = params or load_noise()
    y = _yards(areas)
    if not len(y.index):
        return -math.inf, -1
    x, yy, z = (float(v) for v in position_m)
    pt = shapely.Point(x, yy)
    k = int(y.tree.nearest(pt))
    dh = float(shapely.distance(pt, y.polys[k]))
    return float(level_dba(math.hypot(dh, z - p.receiver_height_m), p)), int(y.index[k])
