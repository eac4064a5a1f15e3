"""Risk models as data: per-region stencils (planner.model.RegionStencils) in the planner.

The sphere model written as a stencil table gives the same fields, the same plans; fields built
incrementally equal the full ones; and eq (8) on stencil worlds is solved exactly: the exact
solver's optimum equals a brute force over every walk and every camera-mode sequence that sums
the regions' stencil values cell by cell (no field in between).
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from planner.episode import run_episode
from planner.exact import Plan, Window, phi, solve
from planner.generate import prior_mask, random_world
from planner.model import (CameraConfig, CameraMode, GridWorld, PlannerInputError, RegionStencils, TimeBudget,
                           manhattan)
from planner.online import SCMP, Knowledge, Mission
from planner.risk import RiskMap, inside_mask, sphere_stencils, true_fields


def _with(world: GridWorld, stencils) -> GridWorld:
    return GridWorld(world.obstacles, world.region_centres, world.region_classes, world.start, world.goal,
                     world.risk_classes, stencils)


@pytest.mark.parametrize("seed", range(4))
def test_sphere_model_as_stencils_gives_the_same_fields_and_plans(seed):
    rng = np.random.default_rng(seed)
    w = random_world(rng, (16, 16, 5), 0.15, 0.05, (0, 0, 0), (15, 15, 0)).world
    cam = CameraConfig()
    ws = _with(w, sphere_stencils(w, cam))
    a, b = true_fields(w, cam), true_fields(ws, cam)
    assert np.array_equal(np.isinf(a), np.isinf(b))
    assert np.allclose(a[np.isfinite(a)], b[np.isfinite(b)], rtol=1e-12, atol=1e-12)
    assert np.array_equal(inside_mask(w, cam), inside_mask(ws, cam))
    prior = prior_mask(np.random.default_rng(seed), w.n_regions, 0.5)
    budget = TimeBudget(manhattan(w.start, w.goal) * 32 / 27)
    r1 = run_episode(Mission(w, budget, cam), SCMP(), prior, 3, record=True)
    r2 = run_episode(Mission(ws, budget, cam), SCMP(), prior, 3, record=True)
    assert r1.status == r2.status and np.array_equal(r1.path, r2.path) and np.array_equal(r1.modes, r2.modes)
    assert r1.risk == pytest.approx(r2.risk, rel=1e-12)


def _random_stencils(rng, world: GridWorld, modes: tuple[str, ...]) -> RegionStencils:
    lens, offs, vals = [], [], []
    for _ in range(world.n_regions):
        n = int(rng.integers(0, 12))
        o = rng.integers(-3, 4, size=(n, 3))
        o = np.unique(o, axis=0)
        v = rng.choice([0.0, 0.3, 1.0, 2.5], size=(len(modes), len(o)))
        v[1] = v[1] * rng.uniform(0, 1, size=len(o))   # the second mode protects more, not everywhere
        lens.append(len(o))
        offs.append(o)
        vals.append(v)
    ptr = np.concatenate([[0], np.cumsum(lens)])
    return RegionStencils(modes, ptr, np.concatenate(offs) if offs else np.zeros((0, 3)),
                          np.concatenate(vals, axis=1) if vals else np.zeros((len(modes), 0)))


def test_incremental_fields_equal_the_full_field_in_any_order():
    rng = np.random.default_rng(7)
    w = random_world(rng, (12, 12, 4), 0.1, 0.06, (0, 0, 0), (11, 11, 0)).world
    cam = CameraConfig((CameraMode("nominal", 0.5), CameraMode("privacy", 1.0)))
    ws = _with(w, _random_stencils(rng, w, ("nominal", "privacy")))
    full = true_fields(ws, cam)
    m = RiskMap(ws, cam)
    order = rng.permutation(w.n_regions)
    for chunk in np.array_split(order, 5):
        box_before = m.fields.copy()
        m.add(chunk)
        changed = np.argwhere(np.any(m.fields != box_before, axis=0))
        if len(changed):   # everything a detection changes lies inside its box
            box = m.box_of(chunk)
            for c in changed:
                assert all(box[i].start <= c[i] < box[i].stop for i in range(3))
    assert np.allclose(m.fields, full)


def _brute_force_8(world, st, cam, start, goal, window):
    """min over walks and per-step modes of phi(t) * sum of the regions' stencil values."""
    nrow = [st.row(mo.name) for mo in cam.modes]
    allowed = list(cam.allowed)
    X, Y, Z = world.shape

    def cell_risk(c, k):
        total = 0.0
        for r in range(world.n_regions):
            lo, hi = st.ptr[r], st.ptr[r + 1]
            cells = world.region_centres[r] + st.offsets[lo:hi]
            hit = np.all(cells == np.array(c), axis=1)
            total += float(st.values[nrow[k], lo:hi][hit].sum())
        return total

    risk = {}
    for c in itertools.product(range(X), range(Y), range(Z)):
        risk[c] = math.inf if world.obstacles[c] else min(cell_risk(c, k) for k in allowed)
    T = window.max_steps
    least = [math.inf] * (T + 1)

    def rec(c, t, acc):
        if c == goal:
            least[t] = min(least[t], acc)
        if t == T:
            return
        for d in ((1, 0, 0), (-1, 0, 0), (0, 1, 0), (0, -1, 0), (0, 0, 1), (0, 0, -1)):
            n = (c[0] + d[0], c[1] + d[1], c[2] + d[2])
            if 0 <= n[0] < X and 0 <= n[1] < Y and 0 <= n[2] < Z and math.isfinite(risk[n]) \
                    and manhattan(n, goal) <= T - t - 1:
                rec(n, t + 1, acc + risk[n])

    rec(start, 0, 0.0)
    objs = [phi(t, window.t_opt, window.t_plan, window.eta) * v for t, v in enumerate(least) if math.isfinite(v)]
    return min(objs) if objs else math.inf


@pytest.mark.parametrize("seed", range(12))
def test_exact_eq8_on_stencil_worlds_matches_brute_force(seed):
    """Per-cell stencil risk (a world-fixed camera) keeps eq (8) exact: the DP over the field of
    per-cell least risks equals the brute force over walks x mode sequences."""
    rng = np.random.default_rng(100 + seed)
    shape = (3, 3, 2)
    obstacles = rng.random(shape) < 0.15
    start, goal = (0, 0, 0), (2, 2, int(rng.integers(0, 2)))
    obstacles[start] = obstacles[goal] = False
    n = int(rng.integers(1, 4))
    centres = np.stack([rng.integers(0, s, size=n) for s in shape], axis=1)
    w0 = GridWorld(obstacles, centres, np.zeros(n, dtype=np.int64), start, goal)
    cam = CameraConfig((CameraMode("nominal", 0.5), CameraMode("reduced", 0.75)))
    st = _random_stencils(rng, w0, ("nominal", "reduced"))
    w = _with(w0, st)
    d = manhattan(start, goal)
    window = Window(t_opt=d + 1, t_plan=d + 3, eta=1.0)
    know = Knowledge(w, cam, np.ones(n, dtype=bool))
    cost, modes = know.cost_best()
    res = solve(cost, start, goal, window, modes)
    best = _brute_force_8(w, st, cam, start, goal, window)
    if not math.isfinite(best):
        assert not isinstance(res, Plan)
        return
    assert isinstance(res, Plan)
    assert res.objective == pytest.approx(best, rel=1e-9, abs=1e-12)


def test_stencil_tables_are_checked():
    with pytest.raises(PlannerInputError, match="ptr must start at 0"):
        RegionStencils(("nominal",), [1, 2], np.zeros((2, 3)), np.zeros((1, 2)))
    with pytest.raises(PlannerInputError, match="values must be >= 0"):
        RegionStencils(("nominal",), [0, 1], np.zeros((1, 3)), np.array([[-1.0]]))
    with pytest.raises(PlannerInputError, match=r"values must be \(modes, offsets\)"):
        RegionStencils(("nominal", "privacy"), [0, 1], np.zeros((1, 3)), np.array([[1.0]]))
    w = GridWorld(np.zeros((3, 3, 1), bool), [[1, 1, 0]], [0], (0, 0, 0), (2, 2, 0))
    st = RegionStencils(("nominal",), [0, 1], [[0, 0, 0]], [[1.0]])
    with pytest.raises(PlannerInputError, match="1 regions but stencils for 2"):
        GridWorld(w.obstacles, [[1, 1, 0]], [0], w.start, w.goal, w.risk_classes,
                  RegionStencils(("nominal",), [0, 1, 1], [[0, 0, 0]], [[1.0]]))
    with pytest.raises(PlannerInputError, match="camera mode 'privacy' has no risk stencil"):
        RiskMap(_with(w, st), CameraConfig())
    with pytest.raises(PlannerInputError, match="no default stencil for class index 0"):
        _with(w, st).with_extra_regions([[0, 1, 0]], [0])


def test_subset_and_extra_regions_keep_stencils_aligned():
    rng = np.random.default_rng(3)
    w0 = random_world(rng, (10, 10, 3), 0.1, 0.08, (0, 0, 0), (9, 9, 0)).world
    cam = CameraConfig()
    ws = _with(w0, sphere_stencils(w0, cam))
    mask = rng.random(w0.n_regions) < 0.5
    a = true_fields(w0.with_regions(mask), cam)
    b = true_fields(ws.with_regions(mask), cam)
    assert np.allclose(np.nan_to_num(a, posinf=-1), np.nan_to_num(b, posinf=-1))
    extra = ws.with_extra_regions([[5, 5, 1]], [1])       # a detection the map lacks: its class default
    assert extra.n_regions == w0.n_regions + 1 and extra.stencils.n_regions == extra.n_regions
    ref = w0.with_extra_regions([[5, 5, 1]], [1])
    c = true_fields(ref, cam)
    d = true_fields(extra, cam)
    assert np.allclose(np.nan_to_num(c, posinf=-1), np.nan_to_num(d, posinf=-1))
