"""Privacy-risk model: eq (1) per region, eq (2) summed, as whole-grid fields.

pr((p, ws), M_m) = inf                        if d <= r_low
                 = h_m * exp(-(ws / 2) d^2)    if r_low < d <= r_high
                 = 0                           if d > r_high
with d the Euclidean distance (cells) between the cell centre p and the region centre c_m.

The field for a set of regions is the per-cell sum over regions (the inner sum of eq 2). It is
built by scattering a precomputed per-class stencil (the offsets within r_high and their values)
for all regions of that class at once, so it costs O(N * stencil) and never loops over cells.
:class:`RiskMap` keeps one field per camera mode and adds regions incrementally as they are
detected, which is what the online planner needs each step.

Risk models are stencil generators. The sphere model above (eq 1) is one: a stencil per class
and ws, built here. Any other model reaches the planner as data, a
:class:`planner.model.RegionStencils` table on the world (one stencil per region and camera mode,
e.g. the camera model's exposure of each region's private area, computed in
``scmp_sim.world.exposure``); :class:`RiskMap` scatters those the same way. Everything above
the fields (eq 5-8, Algorithm 1, PP, SC, the exact solver) is the same for either model.
:func:`sphere_stencils` writes the sphere model as such a table (tests check both paths agree).
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

from .model import CameraConfig, GridWorld, RegionStencils, RiskClass


def pr(d: float, risk_class: RiskClass, ws: float) -> float:
    """Eq (1) for one region at distance d (cells) under camera configuration ws. Reference form."""
    if d <= risk_class.r_low:
        return math.inf
    if d <= risk_class.r_high:
        return risk_class.h * math.exp(-(ws / 2.0) * d * d)
    return 0.0


@lru_cache(maxsize=256)
def _stencil(h: float, r_low: float, r_high: float, ws: float) -> tuple[np.ndarray, np.ndarray]:
    """Offsets (M, 3) with d <= r_high and the eq (1) value at each (inf inside r_low)."""
    r = int(math.floor(r_high))
    ax = np.arange(-r, r + 1)
    off = np.stack(np.meshgrid(ax, ax, ax, indexing="ij"), axis=-1).reshape(-1, 3)
    d2 = np.sum(off * off, axis=1).astype(np.float64)
    d = np.sqrt(d2)
    keep = d <= r_high
    off, d, d2 = off[keep], d[keep], d2[keep]
    vals = np.where(d <= r_low, np.inf, h * np.exp(-(ws / 2.0) * d2))
    off.setflags(write=False)
    vals.setflags(write=False)
    return off, vals


def stencil(risk_class: RiskClass, ws: float) -> tuple[np.ndarray, np.ndarray]:
    return _stencil(float(risk_class.h), float(risk_class.r_low), float(risk_class.r_high), float(ws))


def _scatter(shape: tuple[int, int, int], centres: np.ndarray, off: np.ndarray, vals: np.ndarray,
             out: np.ndarray) -> None:
    if len(centres) == 0 or len(off) == 0:
        return
    pts = centres[:, None, :] + off[None, :, :]
    ok = np.all((pts >= 0) & (pts < np.array(shape)), axis=2)
    pts = pts[ok]
    v = np.broadcast_to(vals, ok.shape)[ok]
    flat = np.ravel_multi_index((pts[:, 0], pts[:, 1], pts[:, 2]), shape)
    np.add.at(out.reshape(-1), flat, v)  # inf + finite stays inf: r_low zones stay denied


def risk_field(shape: tuple[int, int, int], centres: np.ndarray, classes: np.ndarray,
               risk_classes: tuple[RiskClass, ...], ws: float) -> np.ndarray:
    """Per-cell sum over regions of eq (1) under one camera configuration ws. float64 (X, Y, Z)."""
    out = np.zeros(shape, dtype=np.float64)
    add_regions(out, centres, classes, risk_classes, ws)
    return out


def add_regions(out: np.ndarray, centres: np.ndarray, classes: np.ndarray,
                risk_classes: tuple[RiskClass, ...], ws: float) -> None:
    """Add the eq (1) contribution of the given regions to ``out`` in place."""
    centres = np.asarray(centres, dtype=np.int64).reshape(-1, 3)
    classes = np.asarray(classes, dtype=np.int64).reshape(-1)
    for ci, rc in enumerate(risk_classes):
        sel = centres[classes == ci]
        if len(sel):
            off, vals = stencil(rc, ws)
            _scatter(out.shape, sel, off, vals, out)


def add_stencils(out: np.ndarray, stencils: RegionStencils, row: int, centres: np.ndarray,
                 region_ids: np.ndarray) -> None:
    """Add the stencils (values row ``row``) of regions ``region_ids``; ``centres``: every
    region's centre cell (indexed by region id)."""
    ids = np.asarray(region_ids, dtype=np.int64).reshape(-1)
    owner, off, vals = stencils.select(ids)
    if len(owner):
        _scatter_points(out, np.asarray(centres, dtype=np.int64)[ids[owner]] + off, vals[row])


def _scatter_points(out: np.ndarray, pts: np.ndarray, v: np.ndarray) -> None:
    ok = np.all((pts >= 0) & (pts < np.array(out.shape)), axis=1)
    pts, v = pts[ok], v[ok]
    flat = np.ravel_multi_index((pts[:, 0], pts[:, 1], pts[:, 2]), out.shape)
    np.add.at(out.reshape(-1), flat, v)


def sphere_stencils(world: GridWorld, camera: CameraConfig) -> RegionStencils:
    """The sphere model (eq 1) as a per-region stencil table: every region gets its class's
    stencil under each mode's ws. Same fields as the class path (up to summation order)."""
    modes = tuple(m.name for m in camera.modes)
    per_class = []
    for rc in world.risk_classes:
        off, _ = stencil(rc, camera.modes[0].ws)
        per_class.append((off, np.stack([stencil(rc, m.ws)[1] for m in camera.modes])))
    lens = np.array([len(per_class[int(k)][0]) for k in world.region_classes], dtype=np.int64)
    ptr = np.concatenate([[0], np.cumsum(lens)])
    if len(lens):
        off = np.concatenate([per_class[int(k)][0] for k in world.region_classes])
        val = np.concatenate([per_class[int(k)][1] for k in world.region_classes], axis=1)
    else:
        off, val = np.zeros((0, 3), np.int64), np.zeros((len(modes), 0))
    return RegionStencils(modes, ptr, off, val, tuple(per_class))


def influence_mask(shape: tuple[int, int, int], centres: np.ndarray, classes: np.ndarray,
                   risk_classes: tuple[RiskClass, ...]) -> np.ndarray:
    """Cells within r_high of some region (d <= r_high): where the UAV is 'inside' a region
    (the sphere model's; :func:`inside_mask` covers stencil worlds too)."""
    out = np.zeros(shape, dtype=np.float64)
    centres = np.asarray(centres, dtype=np.int64).reshape(-1, 3)
    for ci, rc in enumerate(risk_classes):
        sel = centres[np.asarray(classes) == ci]
        if len(sel):
            off, _ = stencil(rc, 1.0)
            _scatter(shape, sel, off, np.ones(len(off)), out)
    return out > 0


def inside_mask(world: GridWorld, camera: CameraConfig) -> np.ndarray:
    """Where the UAV is 'inside' a region: the sphere model's r_high spheres; under a stencil
    model, the cells where some region's nominal-mode stencil is > 0 (the camera would expose
    some of its private area there)."""
    if world.stencils is None:
        return influence_mask(world.shape, world.region_centres, world.region_classes, world.risk_classes)
    st = world.stencils
    row = st.row(camera.modes[camera.nominal].name)
    out = np.zeros(world.shape, dtype=np.float64)
    owner, off, vals = st.select(np.arange(world.n_regions))
    keep = vals[row] > 0
    _scatter_points(out, world.region_centres[owner[keep]] + off[keep], np.ones(int(keep.sum())))
    return out > 0


def cost_field(world: GridWorld, region_ids: np.ndarray | None = None) -> np.ndarray:
    """The world's mode-independent presence cost alone (``world.cost_stencils``, e.g. noise),
    summed over ``region_ids`` (default all): (X, Y, Z) float64, zeros when the world has none.
    ``true_fields(..., costs=True)`` minus this is the risk model's own field, ``true_fields``."""
    out = np.zeros(world.shape, dtype=np.float64)
    if world.cost_stencils is not None:
        ids = np.arange(world.n_regions) if region_ids is None else region_ids
        add_stencils(out, world.cost_stencils, 0, world.region_centres, ids)
    return out


class CellContributions:
    """Which true regions put how much risk on each cell, per camera mode: the per-region split
    of eq (2)'s inner sum (stencil worlds; a sphere world goes through :func:`sphere_stencils`);
    the risk model's own terms only (a world's cost stencils are not part of the split).

    Built once per world (sorted by cell), so :meth:`at` is two binary searches."""

    def __init__(self, world: GridWorld, camera: CameraConfig):
        st = world.stencils if world.stencils is not None else sphere_stencils(world, camera)
        rows = [st.row(m.name) for m in camera.modes]
        owner, off, vals = st.select(np.arange(world.n_regions))
        pts = world.region_centres[owner] + off if len(owner) else np.zeros((0, 3), dtype=np.int64)
        ok = np.all((pts >= 0) & (pts < np.array(world.shape)), axis=1)
        flat = np.ravel_multi_index(tuple(pts[ok].T), world.shape) if ok.any() else np.zeros(0, dtype=np.int64)
        order = np.argsort(flat, kind="stable")
        self.shape = world.shape
        self._flat = flat[order]
        self._owner = owner[ok][order]
        self._vals = vals[rows][:, ok][:, order]

    def at(self, cell, mode: int) -> tuple[np.ndarray, np.ndarray]:
        """(region ids, risk values) of the regions with a non-zero term at ``cell`` in ``mode``."""
        f = int(np.ravel_multi_index(tuple(int(v) for v in cell), self.shape))
        lo, hi = np.searchsorted(self._flat, f, "left"), np.searchsorted(self._flat, f, "right")
        v = self._vals[mode, lo:hi]
        keep = v != 0
        return self._owner[lo:hi][keep], v[keep]


class RiskMap:
    """The planner's knowledge of private regions: one eq (2) field per camera mode.

    ``known`` marks which of the world's regions have been detected (or were in the prior map).
    Fields are updated incrementally by :meth:`add`, costing only the new regions' stencils.
    """

    def __init__(self, world: GridWorld, camera: CameraConfig, known: np.ndarray | None = None,
                 costs: bool = True):
        self.world = world
        self.camera = camera
        self.known = np.zeros(world.n_regions, dtype=bool)
        self.fields = np.zeros((len(camera.modes),) + world.shape, dtype=np.float64)
        self.version = 0
        st = world.stencils
        self._rows = None if st is None else [st.row(m.name) for m in camera.modes]
        if st is not None:  # per-region extent of the stencils, for box_of
            self._ext = st.extent
        # mode-independent presence costs (noise), added to every mode's field: the planner's
        # objective J; costs=False leaves the risk model's own field (the privacy risk)
        self._cost = world.cost_stencils if costs else None
        if known is not None:
            self.add(np.flatnonzero(known))

    def add(self, region_ids: np.ndarray) -> np.ndarray:
        """Mark regions as known; returns the ids that were new. Updates all fields."""
        ids = np.asarray(region_ids, dtype=np.int64).reshape(-1)
        new = ids[~self.known[ids]]
        new = np.unique(new)
        if len(new):
            self.known[new] = True
            for k, mode in enumerate(self.camera.modes):
                if self._rows is None:
                    add_regions(self.fields[k], self.world.region_centres[new], self.world.region_classes[new],
                                self.world.risk_classes, mode.ws)
                else:
                    add_stencils(self.fields[k], self.world.stencils, self._rows[k], self.world.region_centres, new)
                if self._cost is not None:
                    add_stencils(self.fields[k], self._cost, 0, self.world.region_centres, new)
            self.version += 1
        return new

    @property
    def nominal(self) -> np.ndarray:
        """The field at ws_0, used by eq (5) and (7)."""
        return self.fields[self.camera.nominal]

    def box_of(self, region_ids: np.ndarray) -> tuple[slice, slice, slice]:
        """The smallest box of cells holding every stencil of the given regions (their cost
        stencils included)."""
        box = self._risk_box(region_ids)
        if self._cost is None:
            return box
        ids = np.asarray(region_ids, dtype=np.int64)
        c = self.world.region_centres[ids]
        lo_c, hi_c = self._cost.extent
        lo = np.maximum((c + lo_c[ids]).min(axis=0), 0)
        hi = np.minimum((c + hi_c[ids]).max(axis=0) + 1, self.world.shape)
        return tuple(slice(min(b.start, int(a)), max(b.stop, int(e)))  # type: ignore[return-value]
                     for b, a, e in zip(box, lo, hi))

    def _risk_box(self, region_ids: np.ndarray) -> tuple[slice, slice, slice]:
        ids = np.asarray(region_ids, dtype=np.int64)
        c = self.world.region_centres[ids]
        if self._rows is not None:
            lo = np.maximum((c + self._ext[0][ids]).min(axis=0), 0)
            hi = np.minimum((c + self._ext[1][ids]).max(axis=0) + 1, self.world.shape)
            return tuple(slice(int(a), int(b)) for a, b in zip(lo, hi))  # type: ignore[return-value]
        r = max(int(np.floor(self.world.risk_classes[k].r_high)) for k in np.unique(self.world.region_classes[ids]))
        lo = np.maximum(c.min(axis=0) - r, 0)
        hi = np.minimum(c.max(axis=0) + r + 1, self.world.shape)
        return tuple(slice(int(a), int(b)) for a, b in zip(lo, hi))  # type: ignore[return-value]

    def best_allowed(self, box: tuple[slice, slice, slice] | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Per-cell min over allowed modes (ws_k >= ws_0) and the argmin mode index.

        Eq (8) has no cost for switching modes, so its per-step mode choice is independent: the
        optimal mode in a cell is the one with the least risk there. Ties keep the nominal mode
        (then the lowest index), so the camera is only reconfigured when it lowers the risk.
        ``box``: compute only inside this box of cells.
        """
        allowed = list(self.camera.allowed)
        order = [self.camera.nominal] + [k for k in allowed if k != self.camera.nominal]
        sub = self.fields[order] if box is None else self.fields[(order,) + tuple(box)]
        idx = np.argmin(sub, axis=0)  # first minimum wins: nominal first
        best = np.take_along_axis(sub, idx[None], axis=0)[0]
        modes = np.asarray(order, dtype=np.int8)[idx]
        return best, modes


def true_fields(world: GridWorld, camera: CameraConfig, costs: bool = False) -> np.ndarray:
    """Fields of all the world's regions, one per camera mode: the ground truth for metrics.
    The privacy risk alone (the risk model's field: what PR, eq (4), sums) unless ``costs``: then
    with the world's presence costs added (``world.cost_stencils``: the objective J the planners
    minimise, risk + weighted noise). The noise is reported on its own (seconds above the limit,
    :func:`cost_field`), not folded into PR, so that PR stays comparable across noise settings."""
    return RiskMap(world, camera, np.ones(world.n_regions, dtype=bool), costs=costs).fields
