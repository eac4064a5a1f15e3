"""Grid model of the paper's Section III: cells, obstacles, private regions, camera modes.

Units: every distance here is in grid cells (one cell is 10 m x 10 m x 10 m in the paper's
Portland worlds); time is in steps, the UAV moving one cell per step (v = 1), so a path of
n moves takes tau = n steps.

Everything is a frozen dataclass validated on construction, so a malformed world fails with a
:class:`PlannerInputError` naming the bad field instead of a traceback deep in a solver.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property
from typing import Mapping, Sequence

import numpy as np

Cell = tuple[int, int, int]

#: The six moves of Section III.A.2 (up, down, right, left, forward, backward).
MOVES: np.ndarray = np.array(
    [[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], dtype=np.int64
)


class PlannerInputError(ValueError):
    """Bad input to the planner (malformed world, impossible parameters). One-line message."""


def _require_finite(obj, attrs: tuple[str, ...], what: str) -> None:
    """A dataclass's numeric fields checked before their ranges: PlannerInputError ``'<what>:
    <attr> must be a finite number, got <value>'`` for the first of ``attrs`` that is not a
    finite int or float."""
    for attr in attrs:
        v = getattr(obj, attr)
        if not isinstance(v, (int, float)) or not math.isfinite(v):
            raise PlannerInputError(f"{what}: {attr} must be a finite number, got {v!r}")


@dataclass(frozen=True)
class RiskClass:
    """A class of private region (Section III.B).

    h: harmful impact h_m (NIST semi-quantified: 8 high, 5 moderate, 2 low).
    r_low: radius (cells) inside which presence is denied (risk = inf).
    r_high: radius (cells) beyond which the risk is ignored (risk = 0).
    """

    name: str
    h: float
    r_low: float
    r_high: float

    def __post_init__(self) -> None:
        _require_finite(self, ("h", "r_low", "r_high"), f"risk class {self.name!r}")
        if self.h < 0:
            raise PlannerInputError(f"risk class {self.name!r}: impact h must be >= 0, got {self.h}")
        if self.r_low < 0 or self.r_high < 0:
            raise PlannerInputError(
                f"risk class {self.name!r}: radii must be >= 0, got r_low={self.r_low}, r_high={self.r_high}"
            )
        if self.r_high < self.r_low:
            raise PlannerInputError(
                f"risk class {self.name!r}: r_high ({self.r_high}) must be >= r_low ({self.r_low})"
            )


#: The paper's class table (Section III.B and V.A); r_low = 0.5 for all.
DEFAULT_RISK_CLASSES: tuple[RiskClass, ...] = (
    RiskClass("sparse", h=8.0, r_low=0.5, r_high=2.0),
    RiskClass("medium", h=5.0, r_low=0.5, r_high=1.5),
    RiskClass("dense", h=2.0, r_low=0.5, r_high=1.0),
)


@dataclass(frozen=True)
class CameraMode:
    """One discrete camera configuration; ws is the normalised ||ws|| in (0, 1] of eq (1).

    A larger ws makes the risk fall off faster with distance: a more protective configuration
    (e.g. gimbal pitched away, lower resolution). Later layers map a mode to gimbal pitch and
    resolution; the planner only needs ws.
    """

    name: str
    ws: float

    def __post_init__(self) -> None:
        if not isinstance(self.ws, (int, float)) or not math.isfinite(self.ws) or not (0.0 < self.ws <= 1.0):
            raise PlannerInputError(f"camera mode {self.name!r}: ws must be in (0, 1], got {self.ws!r}")


@dataclass(frozen=True)
class CameraConfig:
    """The discrete set of camera modes; ``nominal`` indexes ws_0, the initial configuration.

    Eq (8) only admits modes with ws_k >= ws_0 (:attr:`allowed`).
    """

    modes: tuple[CameraMode, ...] = (CameraMode("nominal", 0.5), CameraMode("privacy", 1.0))
    nominal: int = 0

    def __post_init__(self) -> None:
        if len(self.modes) == 0:
            raise PlannerInputError("camera config: at least one camera mode is needed")
        if not (0 <= self.nominal < len(self.modes)):
            raise PlannerInputError(f"camera config: nominal index {self.nominal} out of range")
        names = [m.name for m in self.modes]
        if len(set(names)) != len(names):
            raise PlannerInputError(f"camera config: duplicate mode names {names}")

    @property
    def ws(self) -> np.ndarray:
        return np.array([m.ws for m in self.modes], dtype=np.float64)

    @property
    def ws0(self) -> float:
        return self.modes[self.nominal].ws

    @property
    def allowed(self) -> tuple[int, ...]:
        """Indices of modes satisfying ws_k >= ws_0, the constraint of eq (8)."""
        return tuple(k for k, m in enumerate(self.modes) if m.ws >= self.ws0)

    @property
    def privacy(self) -> int:
        """The most protective allowed mode (largest ws), used by the SC baseline."""
        return max(self.allowed, key=lambda k: (self.modes[k].ws, -k))


@dataclass(frozen=True)
class TimeBudget:
    """The time budget of eq (3): T_plan = (1 + delta) * T_b, penalty eta >= 1 beyond T_opt = T_b."""

    t_b: float
    delta: float = 0.125
    eta: float = 1.0
    #: how the penalty is charged: "product" (phi(tau) * PR, eq 3), or step by step,
    #: "per-step" / "per-step-free" (the authors' code; ``planner.choices``, ``planner.exact``)
    objective: str = "product"

    def __post_init__(self) -> None:
        _require_finite(self, ("t_b", "delta", "eta"), "time budget")
        if self.t_b < 0:
            raise PlannerInputError(f"time budget: T_b must be >= 0, got {self.t_b}")
        if self.delta < 0:
            raise PlannerInputError(f"time budget: slack delta must be >= 0, got {self.delta}")
        if self.eta < 1:
            raise PlannerInputError(f"time budget: penalty eta must be >= 1 (paper, eq 3), got {self.eta}")
        if self.objective not in ("product", "per-step", "per-step-free"):
            raise PlannerInputError(f"time budget: objective must be product, per-step or per-step-free, "
                                    f"got {self.objective!r}")

    @property
    def t_plan(self) -> float:
        return (1.0 + self.delta) * self.t_b


def _as_cell(value: Sequence[int], what: str) -> Cell:
    try:
        arr = np.asarray(value)
        if arr.shape != (3,) or not np.all(np.isfinite(arr.astype(float))) or np.any(arr != np.round(arr)):
            raise ValueError
        return (int(arr[0]), int(arr[1]), int(arr[2]))
    except (ValueError, TypeError):
        raise PlannerInputError(f"{what} must be three integers (x, y, z), got {value!r}") from None


@dataclass(frozen=True, eq=False)
class RegionStencils:
    """Risk stencils of a world's regions, one per region and camera mode: a risk model as data.

    The sphere model of eq (1) gives every region of a class the same stencil (the planner
    builds it from :class:`RiskClass`, see ``planner.risk``); other risk models (the camera
    model of ``scmp_sim.world.exposure``: what the gimbal camera resolves of the region's
    private area from each cell) give each region its own, computed outside the planner and
    handed in as this table. Region m puts ``values[k, ptr[m]:ptr[m + 1]]`` on the cells
    ``centre_m + offsets[ptr[m]:ptr[m + 1]]`` in camera mode ``modes[k]`` (by name, matched to
    the mission's :class:`CameraConfig`). Values are the eq (1) risk of that cell: >= 0, inf where
    presence is denied (r_low).

    ``class_default[c]`` = (offsets (L, 3), values (K, L)): the stencil of a region of class c
    that has no stencil of its own (a detection the map lacks, see :meth:`GridWorld.with_extra_regions`).
    """

    modes: tuple[str, ...]
    ptr: np.ndarray
    offsets: np.ndarray
    values: np.ndarray
    class_default: tuple[tuple[np.ndarray, np.ndarray], ...] = ()

    def __post_init__(self) -> None:
        modes = tuple(str(m) for m in self.modes)
        if not modes or len(set(modes)) != len(modes):
            raise PlannerInputError(f"region stencils: mode names must be distinct and not empty, got {modes}")
        ptr = np.asarray(self.ptr, dtype=np.int64).reshape(-1)
        off = np.asarray(self.offsets, dtype=np.int64).reshape(-1, 3)
        val = np.asarray(self.values, dtype=np.float64)
        if val.ndim == 1 and len(modes) == 1:
            val = val[None]
        if len(ptr) < 1 or ptr[0] != 0 or np.any(np.diff(ptr) < 0) or ptr[-1] != len(off):
            raise PlannerInputError("region stencils: ptr must start at 0, not decrease and end at len(offsets)")
        if val.shape != (len(modes), len(off)):
            raise PlannerInputError(f"region stencils: values must be (modes, offsets) = {(len(modes), len(off))}, "
                                    f"got {val.shape}")
        if np.any(np.isnan(val)) or np.any(val < 0):
            raise PlannerInputError("region stencils: values must be >= 0 (inf allowed), not NaN")
        defaults = []
        for c, (o, v) in enumerate(self.class_default):
            o = np.asarray(o, dtype=np.int64).reshape(-1, 3)
            v = np.asarray(v, dtype=np.float64).reshape(len(modes), len(o))
            if np.any(np.isnan(v)) or np.any(v < 0):
                raise PlannerInputError(f"region stencils: class {c} default values must be >= 0, not NaN")
            defaults.append((o, v))
        for a in (ptr, off, val):
            a.setflags(write=False)
        object.__setattr__(self, "modes", modes)
        object.__setattr__(self, "ptr", ptr)
        object.__setattr__(self, "offsets", off)
        object.__setattr__(self, "values", val)
        object.__setattr__(self, "class_default", tuple(defaults))

    @property
    def n_regions(self) -> int:
        return len(self.ptr) - 1

    @cached_property
    def extent(self) -> tuple[np.ndarray, np.ndarray]:
        """Per region, the (N, 3) least and greatest offsets of its stencil (the centre cell
        included): the box a detection of it can change. Computed once per table."""
        n = self.n_regions
        lo = np.zeros((n, 3), dtype=np.int64)
        hi = np.zeros((n, 3), dtype=np.int64)
        full = np.diff(self.ptr) > 0
        if full.any():
            starts = self.ptr[:-1][full]
            lo[full] = np.minimum(np.minimum.reduceat(self.offsets, starts, axis=0), 0)
            hi[full] = np.maximum(np.maximum.reduceat(self.offsets, starts, axis=0), 0)
        return lo, hi

    def row(self, mode: str) -> int:
        """The values row of camera mode ``mode``; a one-line error if the stencils lack it."""
        try:
            return self.modes.index(mode)
        except ValueError:
            raise PlannerInputError(f"camera mode {mode!r} has no risk stencil (the world's stencils have: "
                                    f"{', '.join(self.modes)})") from None

    def select(self, ids) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(region of each entry, offsets, values (K, n)) of the entries of regions ``ids``."""
        ids = np.asarray(ids, dtype=np.int64).reshape(-1)
        lo, hi = self.ptr[ids], self.ptr[ids + 1]
        n = hi - lo
        if n.sum() == 0:
            return np.zeros(0, np.int64), np.zeros((0, 3), np.int64), np.zeros((len(self.modes), 0))
        owner = np.repeat(np.arange(len(ids)), n)
        idx = np.arange(int(n.sum())) - np.repeat(np.cumsum(n) - n, n) + np.repeat(lo, n)
        return owner, self.offsets[idx], self.values[:, idx]

    def subset(self, mask_or_ids) -> "RegionStencils":
        """The stencils of the given regions (a bool mask over regions or indices), in that order."""
        a = np.asarray(mask_or_ids)
        ids = np.flatnonzero(a) if a.dtype == bool else a.astype(np.int64).reshape(-1)
        owner, off, val = self.select(ids)
        ptr = np.concatenate([[0], np.cumsum(self.ptr[ids + 1] - self.ptr[ids])])
        return RegionStencils(self.modes, ptr, off, val, self.class_default)

    def extended(self, classes) -> "RegionStencils":
        """These stencils plus one region per entry of ``classes`` with its class default."""
        classes = [int(c) for c in np.asarray(classes, dtype=np.int64).reshape(-1)]
        if not classes:
            return self
        offs, vals, lens = [self.offsets], [self.values], []
        for c in classes:
            if c >= len(self.class_default):
                raise PlannerInputError(f"region stencils: no default stencil for class index {c}")
            o, v = self.class_default[c]
            offs.append(o)
            vals.append(v)
            lens.append(len(o))
        ptr = np.concatenate([self.ptr, self.ptr[-1] + np.cumsum(lens)])
        return RegionStencils(self.modes, ptr, np.concatenate(offs), np.concatenate(vals, axis=1), self.class_default)


@dataclass(frozen=True, eq=False)
class RegionViews:
    """Which regions a sensing model built from the camera finds from each cell, per camera mode:
    a sensing model as data (like :class:`RegionStencils` for risk).

    The geometry (what the camera's frame holds of a region's building, occlusion, pixel size in
    the detector's input) is computed outside the planner (``scmp_sim.world.camera_sensing``) and
    handed in as this table. For camera mode ``modes[k]`` (by name, in the mission's
    :class:`CameraConfig` order) and a cell with flat index ``f = np.ravel_multi_index(cell,
    shape)``, the regions found are ``regions[ptr[k, f]:ptr[k, f + 1]]`` (ascending region
    indices). ``ptr`` is (K, X*Y*Z + 1) into one shared ``regions`` array, so
    ``ptr[k, 0]`` is where mode k's block starts. ``n_regions``: the world's region count the
    table indexes (regions appended later, detections the map lacks, are never in it).

    A model that draws detections (``camera-detector``) also needs the detector's measured rates,
    computed outside the planner from its sensing table: ``prob`` (float, one per entry of
    ``regions``: the probability (0..1) that one frame from that cell in that mode detects that
    region) and ``false_alarms`` (float, one per mode: false alarms per frame, each a believed
    region that does not exist). None: not given (the geometric ``camera`` model needs neither).
    """

    modes: tuple[str, ...]
    shape: tuple[int, int, int]
    n_regions: int
    ptr: np.ndarray
    regions: np.ndarray
    prob: np.ndarray | None = None
    false_alarms: np.ndarray | None = None

    def __post_init__(self) -> None:
        modes = tuple(str(m) for m in self.modes)
        if not modes or len(set(modes)) != len(modes):
            raise PlannerInputError(f"region views: mode names must be distinct and not empty, got {modes}")
        shape = tuple(int(s) for s in self.shape)
        if len(shape) != 3 or min(shape) < 1:
            raise PlannerInputError(f"region views: shape must be three positive integers, got {self.shape!r}")
        ncell = shape[0] * shape[1] * shape[2]
        ptr = np.asarray(self.ptr, dtype=np.int64)
        reg = np.asarray(self.regions, dtype=np.int64).reshape(-1)
        if ptr.shape != (len(modes), ncell + 1):
            raise PlannerInputError(f"region views: ptr must be (modes, cells + 1) = {(len(modes), ncell + 1)}, "
                                    f"got {ptr.shape}")
        if np.any(np.diff(ptr, axis=1) < 0) or (len(modes) and (ptr[0, 0] != 0 or ptr[-1, -1] != len(reg))) \
                or np.any(ptr[1:, 0] != ptr[:-1, -1]):
            raise PlannerInputError("region views: ptr must not decrease, and its blocks must tile regions")
        n = int(self.n_regions)
        if n < 0 or (len(reg) and (reg.min() < 0 or reg.max() >= n)):
            raise PlannerInputError(f"region views: region indices must lie in [0, {n})")
        for a in (ptr, reg):
            a.setflags(write=False)
        if self.prob is not None:
            pr = np.asarray(self.prob, dtype=np.float64).reshape(-1)
            if pr.shape != reg.shape or not np.all((pr >= 0) & (pr <= 1)):
                raise PlannerInputError(f"region views: prob must be {len(reg)} probabilities in [0, 1]")
            pr.setflags(write=False)
            object.__setattr__(self, "prob", pr)
        if self.false_alarms is not None:
            fa = np.asarray(self.false_alarms, dtype=np.float64).reshape(-1)
            if fa.shape != (len(modes),) or not np.all(np.isfinite(fa) & (fa >= 0)):
                raise PlannerInputError(f"region views: false_alarms must be {len(modes)} rates >= 0 per frame")
            fa.setflags(write=False)
            object.__setattr__(self, "false_alarms", fa)
        object.__setattr__(self, "modes", modes)
        object.__setattr__(self, "shape", shape)
        object.__setattr__(self, "n_regions", n)
        object.__setattr__(self, "ptr", ptr)
        object.__setattr__(self, "regions", reg)

    def found(self, mode: int, flat: int) -> np.ndarray:
        """The regions found from flat cell ``flat`` in mode index ``mode`` (a view, ascending)."""
        return self.regions[self.ptr[mode, flat]:self.ptr[mode, flat + 1]]

    def found_prob(self, mode: int, flat: int) -> np.ndarray:
        """The detection probabilities of :meth:`found`'s regions (``prob`` must be given)."""
        return self.prob[self.ptr[mode, flat]:self.ptr[mode, flat + 1]]

    def with_rates(self, prob, false_alarms) -> "RegionViews":
        """The same table with the detector's rates (class docstring)."""
        return RegionViews(self.modes, self.shape, self.n_regions, self.ptr, self.regions, prob, false_alarms)

    def subset(self, mask_or_ids) -> "RegionViews":
        """The table of the given regions (a bool mask over regions or indices), renumbered in
        that order (what :meth:`GridWorld.with_regions` keeps)."""
        a = np.asarray(mask_or_ids)
        ids = np.flatnonzero(a) if a.dtype == bool else a.astype(np.int64).reshape(-1)
        new = np.full(self.n_regions, -1, dtype=np.int64)
        new[ids] = np.arange(len(ids))
        mapped = new[self.regions]
        keep = mapped >= 0
        owner = np.repeat(np.arange(self.ptr.size - len(self.modes)), np.diff(self.ptr, axis=1).reshape(-1))
        K, C = self.ptr.shape[0], self.ptr.shape[1] - 1
        counts = np.bincount(owner[keep], minlength=K * C).reshape(K, C)
        ptr = np.concatenate([[0], np.cumsum(counts.reshape(-1))])
        ptr = np.concatenate([ptr[k * C:(k + 1) * C + 1][None] for k in range(K)]) if K else ptr[None]
        # within one (mode, cell) the renumbered regions keep ascending order only if ids do
        m, o = mapped[keep], owner[keep]
        order = np.lexsort((m, o))
        prob = None if self.prob is None else self.prob[keep][order]
        return RegionViews(self.modes, self.shape, len(ids), ptr, m[order], prob, self.false_alarms)

    def extended(self, n_more: int) -> "RegionViews":
        """The same table for a world with ``n_more`` regions appended (never found by it)."""
        return self if n_more <= 0 else RegionViews(self.modes, self.shape, self.n_regions + int(n_more),
                                                    self.ptr, self.regions, self.prob, self.false_alarms)


@dataclass(frozen=True, eq=False)
class GridWorld:
    """A 3D grid world: obstacles O, private-region centres C with their classes, p_s and p_e.

    obstacles: bool array of shape (X, Y, Z), True where a cell is in O.
    region_centres: int array (N, 3), the cell of each private region's centre c_m.
    region_classes: int array (N,), index into ``risk_classes`` for each region.
    stencils: the regions' risk stencils when a risk model other than eq (1)'s spheres is used
    (:class:`RegionStencils`, one per region); None: the sphere model from ``risk_classes``.
    cost_stencils: per-region costs of the drone's mere presence near a region that do not depend
    on the camera mode (the noise model of ``scmp_sim.world.noise``: sound above the limit at the
    region's yard, low overflight), one values row; every mode's field gets them added, so
    every planner optimises J = risk + cost unchanged. None: no such cost (the paper's).
    views: what a data-driven sensing model finds from each cell in each camera mode
    (:class:`RegionViews`, e.g. the camera model's, ``planner.sensing``); None: none given (the
    view-radius model needs none).
    """

    obstacles: np.ndarray
    region_centres: np.ndarray
    region_classes: np.ndarray
    start: Cell
    goal: Cell
    risk_classes: tuple[RiskClass, ...] = DEFAULT_RISK_CLASSES
    stencils: RegionStencils | None = None
    cost_stencils: RegionStencils | None = None
    views: RegionViews | None = None

    def __post_init__(self) -> None:
        obs = np.asarray(self.obstacles)
        if obs.ndim != 3 or min(obs.shape) < 1:
            raise PlannerInputError(f"world: obstacles must be a 3D grid, got shape {obs.shape}")
        object.__setattr__(self, "obstacles", obs.astype(bool))
        centres = np.asarray(self.region_centres, dtype=np.float64).reshape(-1, 3)
        if not np.all(np.isfinite(centres)) or np.any(centres != np.round(centres)):
            raise PlannerInputError("world: region centres must be integer cells")
        centres = centres.astype(np.int64)
        classes = np.asarray(self.region_classes, dtype=np.int64).reshape(-1)
        if len(classes) != len(centres):
            raise PlannerInputError(
                f"world: {len(centres)} region centres but {len(classes)} region classes"
            )
        if len(self.risk_classes) == 0 and len(classes):
            raise PlannerInputError("world: regions given but no risk classes")
        if len(classes) and (classes.min() < 0 or classes.max() >= len(self.risk_classes)):
            raise PlannerInputError("world: a region class index is outside the risk class table")
        shape = np.array(obs.shape)
        if len(centres) and (np.any(centres < 0) or np.any(centres >= shape)):
            bad = centres[np.any((centres < 0) | (centres >= shape), axis=1)][0]
            raise PlannerInputError(f"world: region centre {tuple(bad)} lies outside the grid {obs.shape}")
        object.__setattr__(self, "region_centres", centres)
        object.__setattr__(self, "region_classes", classes)
        start = _as_cell(self.start, "start")
        goal = _as_cell(self.goal, "goal")
        for name, c in (("start", start), ("goal", goal)):
            if not self.in_bounds(c):
                raise PlannerInputError(f"world: {name} {c} lies outside the grid {obs.shape}")
        object.__setattr__(self, "start", start)
        object.__setattr__(self, "goal", goal)
        object.__setattr__(self, "risk_classes", tuple(self.risk_classes))
        if self.stencils is not None:
            if not isinstance(self.stencils, RegionStencils):
                raise PlannerInputError("world: stencils must be a RegionStencils table")
            if self.stencils.n_regions != len(centres):
                raise PlannerInputError(f"world: {len(centres)} regions but stencils for {self.stencils.n_regions}")
        if self.cost_stencils is not None:
            if not isinstance(self.cost_stencils, RegionStencils) or len(self.cost_stencils.modes) != 1:
                raise PlannerInputError("world: cost_stencils must be a RegionStencils table with one values row")
            if self.cost_stencils.n_regions != len(centres):
                raise PlannerInputError(f"world: {len(centres)} regions but cost stencils for "
                                        f"{self.cost_stencils.n_regions}")
        if self.views is not None:
            if not isinstance(self.views, RegionViews):
                raise PlannerInputError("world: views must be a RegionViews table")
            if self.views.n_regions != len(centres) or self.views.shape != tuple(obs.shape):
                raise PlannerInputError(f"world: {len(centres)} regions on a {obs.shape} grid but views for "
                                        f"{self.views.n_regions} on {self.views.shape}")

    @property
    def shape(self) -> tuple[int, int, int]:
        return tuple(self.obstacles.shape)  # type: ignore[return-value]

    @property
    def n_regions(self) -> int:
        return len(self.region_centres)

    def in_bounds(self, c: Sequence[int]) -> bool:
        return all(0 <= int(c[i]) < self.obstacles.shape[i] for i in range(3))

    def blocked_endpoints(self) -> list["BlockedEndpoint"]:
        """The start and goal cells that are obstacles, each with the nearest free cell."""
        return [BlockedEndpoint(name, c, "is inside an obstacle", nearest_free_cell(self.obstacles, c))
                for name, c in (("start", self.start), ("goal", self.goal)) if self.obstacles[c]]

    def check_endpoints(self) -> None:
        """Raise PlannerInputError if start or goal is inside an obstacle (naming the nearest
        free cell)."""
        for b in self.blocked_endpoints():
            raise PlannerInputError(f"world: {b.message()}")

    def with_regions(self, mask: np.ndarray) -> "GridWorld":
        """The same world keeping only the regions where ``mask`` is True (e.g. the prior map)."""
        mask = np.asarray(mask, dtype=bool)
        return GridWorld(
            self.obstacles, self.region_centres[mask], self.region_classes[mask],
            self.start, self.goal, self.risk_classes,
            None if self.stencils is None else self.stencils.subset(mask),
            None if self.cost_stencils is None else self.cost_stencils.subset(mask),
            None if self.views is None else self.views.subset(mask),
        )

    def with_extra_regions(self, centres, classes) -> "GridWorld":
        """The same world with more regions appended (e.g. detections the map lacks); under a
        stencil risk model they get their class's default stencil."""
        c = np.asarray(centres, dtype=np.int64).reshape(-1, 3)
        k = np.asarray(classes, dtype=np.int64).reshape(-1)
        return GridWorld(
            self.obstacles, np.concatenate([self.region_centres, c]), np.concatenate([self.region_classes, k]),
            self.start, self.goal, self.risk_classes,
            None if self.stencils is None else self.stencils.extended(k),
            None if self.cost_stencils is None else self.cost_stencils.extended(k),
            None if self.views is None else self.views.extended(len(k)),
        )


def nearest_free_cell(obstacles: np.ndarray, cell: Sequence[int]) -> Cell | None:
    """The free cell (not in ``obstacles``, a boolean (X, Y, Z) grid) nearest to ``cell``: on
    ``cell``'s own layer if that layer has one (a mission keeps its flight height), else on any
    layer; nearest in straight-line distance (cells), ties to the lowest (x, y, z). ``cell``
    itself when it is free; None when no cell of the grid is free."""
    obs = np.asarray(obstacles, dtype=bool)
    c = np.asarray(cell, dtype=np.int64)
    k = int(np.clip(c[2], 0, obs.shape[2] - 1))
    layer = np.argwhere(~obs[:, :, k])
    if len(layer):
        free = np.column_stack([layer, np.full(len(layer), k, dtype=np.int64)])
    else:
        free = np.argwhere(~obs)
        if not len(free):
            return None
    d2 = np.sum((free - c) ** 2, axis=1)
    best = free[int(np.argmin(d2))]   # argwhere is in (x, y, z) order: the first minimum is the lowest
    return (int(best[0]), int(best[1]), int(best[2]))


@dataclass(frozen=True)
class BlockedEndpoint:
    """A start or goal cell that is not free to fly. what: ``"start"`` or ``"goal"``; cell:
    the (x, y, z) cell; cause: why, as a clause after the cell (``"is inside an obstacle"``, or a
    world layer's account naming the building); nearest_free: the free cell nearest to it (same
    layer first, :func:`nearest_free_cell`), None if the grid has none."""

    what: str
    cell: Cell
    cause: str
    nearest_free: Cell | None

    def suggestion(self, key: str | None = None) -> str:
        """What to do instead: the nearest free cell (and, given ``key``, the setting to change,
        e.g. ``grid.start``)."""
        f = self.nearest_free
        if f is None:
            return "no cell of the grid is free"
        where = "on the same layer" if f[2] == self.cell[2] else f"on layer {f[2]} (layer {self.cell[2]} has none)"
        fix = f": set {key} = [{f[0]}, {f[1]}, {f[2]}]" if key else ""
        return f"nearest free cell {f} {where}{fix}"

    def message(self, key: str | None = None) -> str:
        """One line: the cell, the cause and :meth:`suggestion`."""
        return f"{self.what} {self.cell} {self.cause}; {self.suggestion(key)}"


def manhattan(a: Sequence[int], b: Sequence[int]) -> int:
    """l_{i,j} = ||p_i - p_j||_1, the travel time between two cells at v = 1 (Section III.A.2)."""
    return int(abs(int(a[0]) - int(b[0])) + abs(int(a[1]) - int(b[1])) + abs(int(a[2]) - int(b[2])))


def risk_classes_from_mapping(table: Mapping[str, Mapping[str, float]]) -> tuple[RiskClass, ...]:
    """Build a class table from {name: {h, r_low, r_high}} (e.g. parsed from a world file)."""
    out = []
    for name, row in table.items():
        try:
            h, r_low, r_high = float(row["h"]), float(row["r_low"]), float(row["r_high"])
        except KeyError as e:
            raise PlannerInputError(f"risk class {name!r}: missing field {e.args[0]!r}") from None
        except (TypeError, ValueError):
            raise PlannerInputError(f"risk class {name!r}: h, r_low, r_high must be numbers") from None
        out.append(RiskClass(name, h, r_low, r_high))
    return tuple(out)
