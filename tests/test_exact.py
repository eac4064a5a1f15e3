"""planner.exact.solve against brute-force enumeration of walks and a plain reference DP."""

from __future__ import annotations

import math
from collections import deque

import numpy as np
import pytest

from planner.exact import Infeasible, InfeasibleReason, Plan, Window, phi, shortest_free_distance, solve
from planner.model import MOVES, manhattan

STEPS = [tuple(int(v) for v in m) for m in MOVES]


def _neighbours(c, shape):
    for m in STEPS:
        n = (c[0] + m[0], c[1] + m[1], c[2] + m[2])
        if all(0 <= n[k] < shape[k] for k in range(3)):
            yield n


def brute_force(cost, start, goal, window):
    """Enumerate every walk start -> goal of <= T moves through finite cells (start excluded).

    Returns (best objective, fewest steps among optimal walks, per-length least risk), or
    (inf, None, ...) when no walk exists. Only pruning: a walk that can no longer reach the goal
    in the moves left (Manhattan) is dropped, which removes no valid walk.
    """
    T = window.max_steps
    shape = cost.shape
    least = [math.inf] * (max(T, 0) + 1)

    def rec(c, t, acc):
        if c == goal and acc < least[t]:
            least[t] = acc
        if t == T:
            return
        for n in _neighbours(c, shape):
            if math.isfinite(cost[n]) and manhattan(n, goal) <= T - t - 1:
                rec(n, t + 1, acc + float(cost[n]))

    if T >= 0:
        rec(start, 0, 0.0)
    objs = [phi(t, window.t_opt, window.t_plan, window.eta) * least[t] if math.isfinite(least[t]) else math.inf
            for t in range(len(least))]
    best = min(objs) if objs else math.inf
    if not math.isfinite(best):
        return math.inf, None, least
    tol = 1e-9 * max(1.0, best)
    fewest = min(t for t, o in enumerate(objs) if o <= best + tol)
    return best, fewest, least


def bfs_distance(cost, start, goal):
    """Fewest moves start -> goal through finite cells (budget ignored), None if unreachable."""
    seen = {start: 0}
    q = deque([start])
    while q:
        c = q.popleft()
        if c == goal:
            return seen[c]
        for n in _neighbours(c, cost.shape):
            if n not in seen and math.isfinite(cost[n]):
                seen[n] = seen[c] + 1
                q.append(n)
    return None


def check_plan(plan, cost, start, goal, window, modes=None):
    """Everything a returned Plan must satisfy, independently of optimality."""
    assert isinstance(plan, Plan) and plan.feasible
    path = np.asarray(plan.path)
    assert path.ndim == 2 and path.shape[1] == 3
    assert tuple(path[0]) == tuple(start)
    assert tuple(path[-1]) == tuple(goal)
    assert plan.steps == len(path) - 1 <= window.max_steps
    if len(path) > 1:
        assert np.all(np.abs(np.diff(path, axis=0)).sum(axis=1) == 1), "path not 6-connected"
    assert np.all(path >= 0) and np.all(path < np.array(cost.shape))
    entered = cost[path[1:, 0], path[1:, 1], path[1:, 2]]
    assert np.all(np.isfinite(entered)), "path enters an infinite-cost cell"
    assert plan.risk == pytest.approx(float(entered.sum()), rel=1e-9, abs=1e-12)
    if plan.steps > 0:  # (steps == 0: see test_start_equals_goal_phi_is_eq3_at_tau_0)
        assert plan.phi == pytest.approx(phi(plan.steps, window.t_opt, window.t_plan, window.eta), rel=1e-12)
    assert plan.objective == pytest.approx(plan.phi * plan.risk, rel=1e-9, abs=1e-12)
    assert len(plan.modes) == plan.steps
    if modes is not None:
        np.testing.assert_array_equal(plan.modes, modes[path[1:, 0], path[1:, 1], path[1:, 2]])
    # an optimal walk with the fewest steps never revisits a cell (module docstring)
    assert len({tuple(p) for p in path}) == len(path)


def _random_instance(rng):
    shape = tuple(int(v) for v in rng.integers(1, 4, size=3))
    if rng.random() < 0.5:
        shape = tuple(int(v) for v in rng.integers(2, 4, size=3))  # more room for detours
    values = np.array([0.0, 0.0, 0.5, 1.0, 2.0, 3.25, math.inf])
    p = rng.dirichlet(np.ones(len(values)))  # per-instance mix: sometimes mostly walls or zeros
    cost = values[rng.choice(len(values), size=shape, p=p)]
    if rng.random() < 0.3:  # some continuous costs
        cost = np.where(np.isinf(cost), np.inf, rng.random(shape) * rng.choice([0.0, 1.0, 10.0]))
    start = tuple(int(rng.integers(0, s)) for s in shape)
    goal = tuple(int(rng.integers(0, s)) for s in shape)
    d = manhattan(start, goal)
    t_plan = float(rng.choice([rng.integers(0, 9), rng.uniform(0, 8), min(8, d + rng.integers(0, 5))]))
    t_opt = float(rng.choice([t_plan, math.floor(t_plan), rng.uniform(-2, t_plan), rng.integers(0, 9), d]))
    t_opt = min(t_opt, t_plan)
    eta = float(rng.choice([1.0, 1.0, 1.5, 3.0]))
    return cost, start, goal, Window(t_opt, t_plan, eta)


def _matches_brute_force(cost, start, goal, w, modes=None) -> Plan | None:
    """solve() on one instance checked against brute_force(): both infeasible (None), or a Plan
    with the optimal objective, the fewest steps among optima and a valid path (returned)."""
    best, fewest, _ = brute_force(cost, start, goal, w)
    res = solve(cost, start, goal, w, modes)
    ctx = f"cost={cost.tolist()} start={start} goal={goal} window={w}"
    if fewest is None:
        assert isinstance(res, Infeasible) and not res.feasible, ctx
        return None
    assert isinstance(res, Plan), f"{ctx}: {res}"
    assert res.objective == pytest.approx(best, rel=1e-9, abs=1e-9), ctx
    assert res.steps == fewest, ctx
    check_plan(res, cost, start, goal, w, modes)
    return res


@pytest.mark.parametrize("block", range(8))
def test_solve_matches_brute_force(block):
    """>= 300 tiny random grids in total (8 blocks of 50)."""
    rng = np.random.default_rng(1000 + block)
    n_feasible = 0
    for _ in range(50):
        cost, start, goal, w = _random_instance(rng)
        modes = rng.integers(0, 3, size=cost.shape).astype(np.int8)
        n_feasible += _matches_brute_force(cost, start, goal, w, modes) is not None
    assert n_feasible >= 10  # the instance mix exercises the optimum, not only infeasibility


def _detour_instance(rng):
    """Cells on every shortest start-goal path are made costly, so optima often detour."""
    shape = (int(rng.integers(2, 4)), int(rng.integers(2, 4)), int(rng.integers(1, 3)))
    values = np.array([0.0, 0.0, 0.0, 0.5, 1.0, math.inf])
    cost = values[rng.integers(0, len(values), size=shape)]
    start = tuple(int(rng.integers(0, s)) for s in shape)
    goal = tuple(int(rng.integers(0, s)) for s in shape)
    d = manhattan(start, goal)
    for c in np.ndindex(*shape):
        if c not in (start, goal) and manhattan(start, c) + manhattan(c, goal) == d:
            cost[c] = float(rng.choice([3.0, 6.0, math.inf]))
    t_plan = float(min(8, d + int(rng.integers(0, 7))))
    t_opt = float(rng.choice([d, d + 1, t_plan, d - 1]))
    t_opt = min(t_opt, t_plan)
    eta = float(rng.choice([1.0, 1.2, 2.0]))
    return cost, start, goal, Window(t_opt, t_plan, eta)


@pytest.mark.parametrize("block", range(4))
def test_solve_matches_brute_force_detours(block):
    """Another 4 x 50 instances where the direct routes are costly or blocked."""
    rng = np.random.default_rng(2000 + block)
    detours = 0
    for _ in range(50):
        cost, start, goal, w = _detour_instance(rng)
        res = _matches_brute_force(cost, start, goal, w)
        if res is not None:
            detours += res.steps > manhattan(start, goal)
    assert detours >= 1  # about 1 in 9 instances detours (23 of 200 over the 4 blocks)


@pytest.mark.parametrize("seed", range(4))
def test_infeasible_reasons_on_random_grids(seed):
    rng = np.random.default_rng(50 + seed)
    for _ in range(60):
        cost, start, goal, w = _random_instance(rng)
        res = solve(cost, start, goal, w)
        if isinstance(res, Plan):
            continue
        assert start != goal
        T = w.max_steps
        if not math.isfinite(cost[goal]):
            assert res.reason is InfeasibleReason.GOAL_BLOCKED
        elif manhattan(start, goal) > T:
            assert res.reason is InfeasibleReason.BUDGET_TOO_SMALL
        elif bfs_distance(cost, start, goal) is None:
            assert res.reason is InfeasibleReason.GOAL_UNREACHABLE
        else:
            assert bfs_distance(cost, start, goal) > T
            assert res.reason is InfeasibleReason.BUDGET_TOO_SMALL
        assert res.reason.value in str(res)


def _line(n):
    return np.zeros((n, 1, 1))


def test_goal_blocked():
    cost = _line(4)
    cost[3, 0, 0] = math.inf
    res = solve(cost, (0, 0, 0), (3, 0, 0), Window(5, 6))
    assert isinstance(res, Infeasible) and res.reason is InfeasibleReason.GOAL_BLOCKED
    assert "(3, 0, 0)" in res.detail


def test_budget_too_small_manhattan():
    cost = np.zeros((5, 5, 5))
    res = solve(cost, (0, 0, 0), (4, 4, 4), Window(10, 11.9))
    assert isinstance(res, Infeasible) and res.reason is InfeasibleReason.BUDGET_TOO_SMALL
    assert "12" in res.detail and "11" in res.detail
    ok = solve(cost, (0, 0, 0), (4, 4, 4), Window(12, 12))
    assert isinstance(ok, Plan) and ok.steps == 12 and ok.objective == 0.0


def test_goal_unreachable_walled_off():
    cost = np.zeros((5, 5, 1))
    cost[2, :, :] = math.inf          # a wall across x = 2
    res = solve(cost, (0, 0, 0), (4, 4, 0), Window(20, 30))
    assert isinstance(res, Infeasible) and res.reason is InfeasibleReason.GOAL_UNREACHABLE


def test_budget_too_small_detour():
    cost = np.zeros((5, 5, 1))
    cost[2, :4, :] = math.inf         # wall with a gap at y = 4
    # Manhattan (0,0) -> (4,0) is 4, the detour through the gap takes 4 + 8 = 12
    res = solve(cost, (0, 0, 0), (4, 0, 0), Window(10, 11))
    assert isinstance(res, Infeasible) and res.reason is InfeasibleReason.BUDGET_TOO_SMALL
    assert shortest_free_distance(cost, (0, 0, 0), (4, 0, 0)) == 12
    ok = solve(cost, (0, 0, 0), (4, 0, 0), Window(10, 12))
    assert isinstance(ok, Plan) and ok.steps == 12
    check_plan(ok, cost, (0, 0, 0), (4, 0, 0), Window(10, 12))


def test_start_equals_goal():
    cost = np.full((2, 2, 2), 5.0)
    res = solve(cost, (1, 1, 1), (1, 1, 1), Window(0, 0))
    assert isinstance(res, Plan) and res.steps == 0 and res.objective == 0.0 and len(res.modes) == 0


def test_start_equals_goal_phi_is_eq3_at_tau_0():
    """Plan.phi is the penalty at tau = n; with T_opt < 0 that is > 1 even at tau = 0."""
    cost = np.zeros((2, 2, 2))
    w = Window(-1.0, 3.0, 2.0)
    res = solve(cost, (1, 1, 1), (1, 1, 1), w)
    assert isinstance(res, Plan) and res.steps == 0 and res.objective == 0.0
    assert res.phi == pytest.approx(phi(0, w.t_opt, w.t_plan, w.eta))  # 2 e^(1/4)


def test_start_in_infinite_cell_may_be_left_not_reentered():
    cost = np.array([math.inf, 1.0, 0.0, 0.0]).reshape(4, 1, 1)
    res = solve(cost, (0, 0, 0), (3, 0, 0), Window(3, 8))
    check_plan(res, cost, (0, 0, 0), (3, 0, 0), Window(3, 8))
    assert res.steps == 3 and res.risk == 1.0
    # a walk that would step back onto the infinite start is never produced
    res2 = solve(cost, (0, 0, 0), (1, 0, 0), Window(0, 8))
    assert isinstance(res2, Plan) and res2.steps == 1


def test_prefers_risk_free_detour_then_fewest_steps():
    cost = np.zeros((3, 3, 1))
    cost[1, 1, 0] = 4.0
    cost[1, 0, 0] = 4.0
    # (0,0) -> (2,0): straight through (1,0) costs 4 in 2 steps; detour via y=2 costs 0 in 6
    tight = solve(cost, (0, 0, 0), (2, 0, 0), Window(2, 5))
    assert tight.steps == 2 and tight.risk == 4.0
    loose = solve(cost, (0, 0, 0), (2, 0, 0), Window(2, 6, eta=1.0))
    assert loose.steps == 6 and loose.risk == 0.0 and loose.objective == 0.0
    # a zero-risk walk beats any risky one whatever the penalty
    big_eta = solve(cost, (0, 0, 0), (2, 0, 0), Window(2, 6, eta=100.0))
    assert big_eta.objective == 0.0 and big_eta.steps == 6


def test_penalty_trades_risk_against_time():
    # two routes: 2 moves through a cell of risk 3, or 4 moves through a cell of risk 1
    cost = np.zeros((3, 2, 1))
    cost[1, 0, 0] = 3.0
    cost[1, 1, 0] = 1.0
    w = Window(2, 4, eta=1.0)
    # long route: phi(4) = e^1 = 2.718 -> objective 2.718 < 3
    res = solve(cost, (0, 0, 0), (2, 0, 0), w)
    assert res.steps == 4 and res.objective == pytest.approx(math.e)
    w2 = Window(2, 4, eta=1.2)       # 1.2 e = 3.26 > 3: the short route wins
    res2 = solve(cost, (0, 0, 0), (2, 0, 0), w2)
    assert res2.steps == 2 and res2.objective == pytest.approx(3.0)


def test_modes_mapped_onto_path():
    rng = np.random.default_rng(5)
    cost = rng.random((6, 5, 4))
    modes = rng.integers(0, 4, size=cost.shape).astype(np.int8)
    res = solve(cost, (0, 0, 0), (5, 4, 3), Window(12, 14), modes)
    check_plan(res, cost, (0, 0, 0), (5, 4, 3), Window(12, 14), modes)
    assert res.modes.dtype == np.int8
    res0 = solve(cost, (0, 0, 0), (5, 4, 3), Window(12, 14))
    assert np.all(res0.modes == 0)
    np.testing.assert_array_equal(res0.path, res.path)


# ---------------------------------------------------------------- larger grids vs a plain DP


def reference_dp(cost, start, goal, window):
    """Layered DP over the whole grid (no cropping): least risk of exactly-t-move walks."""
    T = window.max_steps
    C = np.full(cost.shape, np.inf)
    C[start] = 0.0
    best, best_t = (0.0, 0) if start == goal else (math.inf, None)
    for t in range(1, T + 1):
        P = np.pad(C, 1, constant_values=np.inf)
        m = np.minimum.reduce([P[2:, 1:-1, 1:-1], P[:-2, 1:-1, 1:-1], P[1:-1, 2:, 1:-1],
                               P[1:-1, :-2, 1:-1], P[1:-1, 1:-1, 2:], P[1:-1, 1:-1, :-2]])
        C = m + cost  # inf cost -> inf
        if math.isfinite(C[goal]):
            obj = phi(t, window.t_opt, window.t_plan, window.eta) * C[goal]
            if obj < best * (1 - 1e-12) or best_t is None:
                best, best_t = obj, t
    return best, best_t


def test_large_grid_matches_reference_dp():
    feasible = 0
    for seed in range(6):
        rng = np.random.default_rng(900 + seed)
        shape = (30, 30, 5)
        cost = rng.random(shape) * (rng.random(shape) < 0.4) * 5.0   # about 60 % risk-free
        cost[rng.random(shape) < 0.2] = np.inf
        start = (int(rng.integers(0, 8)), int(rng.integers(0, 8)), int(rng.integers(0, 5)))
        goal = (int(rng.integers(20, 30)), int(rng.integers(20, 30)), int(rng.integers(0, 5)))
        cost[start] = 0.0
        cost[goal] = float(rng.random())
        d = manhattan(start, goal)
        t_b = d + int(rng.integers(0, 6))
        w = Window(t_b, 1.125 * t_b, float(rng.choice([1.0, 2.0])))
        best, best_t = reference_dp(cost, start, goal, w)
        res = solve(cost, start, goal, w)
        if best_t is None:
            assert isinstance(res, Infeasible), seed
            continue
        feasible += 1
        assert isinstance(res, Plan), (seed, res)
        assert res.objective == pytest.approx(best, rel=1e-9, abs=1e-12), seed
        assert res.steps == best_t, seed
        check_plan(res, cost, start, goal, w)
    assert feasible >= 3  # the instances exercise the optimum, not only infeasibility


def test_start_boxed_in_is_start_blocked():
    cost = np.zeros((3, 3, 3))
    for c in [(1, 0, 0), (0, 1, 0), (0, 0, 1)]:
        cost[c] = np.inf
    res = solve(cost, (0, 0, 0), (2, 2, 2), Window(6, 8))
    assert isinstance(res, Infeasible) and res.reason is InfeasibleReason.START_BLOCKED
    cost[0, 0, 1] = 0.0  # one way out: the goal is reachable again
    assert isinstance(solve(cost, (0, 0, 0), (2, 2, 2), Window(6, 8)), Plan)
