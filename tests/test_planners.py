"""Online planners (SC-MP, PP, SC, EXACT, EXACT-NOCAM) flown through planner.episode.run_episode.

Property tests draw random worlds from planner.generate.random_world with hypothesis; the
scenario tests use small hand-made worlds whose outcome can be worked out by hand.

Objective of a whole flight (eq 4/8 at t = 0): phi(tau, T_b, T_plan, eta) * PR, PR being the
true accumulated risk with the camera modes actually used (EpisodeResult.risk).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from planner.episode import GroundTruth, run_episode
from planner.exact import Plan, phi
from planner.generate import prior_mask, random_world
from planner.model import DEFAULT_RISK_CLASSES, GridWorld, PlannerInputError, RiskClass, TimeBudget, manhattan
from planner.online import PLANNERS, Knowledge, Mission, make_planner, solve_full

from planner_contract import check_flight

E25 = 2 * math.exp(-0.25)   # dense class (h = 2) at d = 1, nominal camera (ws = 0.5)
E50 = 2 * math.exp(-0.5)    # dense class at d = 1, privacy camera (ws = 1)

# derandomize: the same examples every run (reproducible CI); no example database written
SETTINGS = dict(deadline=None, derandomize=True, database=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])


# ---------------------------------------------------------------- helpers


def objective(result, budget: TimeBudget) -> float:
    """phi(tau) * PR of the whole flown trajectory; inf unless the goal was reached."""
    if result.status != "reached":
        return math.inf
    return phi(result.steps, budget.t_b, budget.t_plan, budget.eta) * result.risk


def fly_all(mission, prior, view_radius, truth=None):
    truth = truth or GroundTruth(mission)
    return {name: run_episode(mission, make(), prior, view_radius, truth, record=True)
            for name, make in PLANNERS.items()}, truth


@dataclass(frozen=True)
class Case:
    """Parameters of one random mission (printed compactly by hypothesis on failure)."""

    shape: tuple[int, int, int]
    seed: int
    lambda_o: float
    lambda_p: float
    extra: int          # T_b = Manhattan(start, goal) + extra
    delta: float
    eta: float

    def build(self) -> tuple[Mission, np.random.Generator]:
        d = manhattan((0, 0, 0), tuple(s - 1 for s in self.shape))
        budget = TimeBudget(d + self.extra, self.delta, self.eta)
        rng = np.random.default_rng(self.seed)
        try:
            wd = random_world(rng, self.shape, self.lambda_o, self.lambda_p,
                              max_moves=int(math.floor(budget.t_plan + 1e-9)), max_draws=30)
        except PlannerInputError:
            assume(False)
        return Mission(wd.world, budget), rng


cases = st.builds(
    Case,
    shape=st.one_of(st.just((10, 10, 10)),
                    st.tuples(st.integers(4, 8), st.integers(4, 8), st.integers(4, 8))),
    seed=st.integers(0, 2**32 - 1),
    lambda_o=st.sampled_from([0.0, 0.1, 0.2, 0.3]),
    lambda_p=st.sampled_from([0.02, 0.05, 0.1, 0.15]),
    extra=st.integers(0, 6),
    delta=st.sampled_from([0.0, 0.125, 0.25, 0.5]),
    eta=st.sampled_from([1.0, 2.0]),
)


# ---------------------------------------------------------------- properties on random worlds


@settings(max_examples=200, **SETTINGS)
@given(case=cases, view_radius=st.sampled_from([1.0, 2.0, 3.0]),
       er=st.sampled_from([0.0, 0.3, 0.5, 0.7, 1.0]))
def test_flight_invariants_every_planner(case, view_radius, er):
    mission, rng = case.build()
    prior = prior_mask(rng, mission.world.n_regions, er)
    results, truth = fly_all(mission, prior, view_radius)
    for name, r in results.items():
        check_flight(name, r, mission, truth)
        # generated worlds are reachable within T_plan and every r_low zone is an obstacle
        # voxel known before flight, so no planner may fail
        assert r.status == "reached", f"{name}: {r.status} {r.detail}"
    # SC never changes waypoints; PP and EXACT-NOCAM never reconfigure the camera
    sc = results["SC"]
    np.testing.assert_array_equal(sc.path, sc.reference)
    assert sc.replanning_rate == 0.0
    for name in ("PP", "EXACT-NOCAM"):
        assert results[name].reconfiguration_rate == 0.0
        assert np.all(results[name].modes == mission.camera.nominal)
    # the reference path is the same (4)-on-the-prior-map solve for every planner
    for r in results.values():
        np.testing.assert_array_equal(r.reference, sc.reference)


@settings(max_examples=200, **SETTINGS)
@given(case=cases, view_radius=st.sampled_from([1.0, 2.0, 3.0]))
def test_full_knowledge_step0_optimum_bounds_every_planner(case, view_radius):
    """With every region known (ER = 1), the t = 0 optimum of (8) is a lower bound on the
    whole-flight objective of every planner, and that of (4) on PP and EXACT-NOCAM."""
    mission, _ = case.build()
    prior = np.ones(mission.world.n_regions, dtype=bool)
    results, _ = fly_all(mission, prior, view_radius)
    kn = Knowledge(mission.world, mission.camera, prior)
    opt8 = solve_full(mission, kn, mission.world.start, 0, with_camera=True)
    opt4 = solve_full(mission, kn, mission.world.start, 0, with_camera=False)
    assert isinstance(opt8, Plan) and isinstance(opt4, Plan)
    assert opt8.objective <= opt4.objective + 1e-9          # (8) searches a superset of (4)
    obj = {n: objective(r, mission.budget) for n, r in results.items()}
    for name, o in obj.items():
        assert opt8.objective <= o + 1e-9 * max(1.0, o), (name, opt8.objective, o)
    for name in ("PP", "EXACT-NOCAM"):
        assert opt4.objective <= obj[name] + 1e-9 * max(1.0, obj[name]), (name, opt4.objective, obj[name])


@settings(max_examples=200, **SETTINGS)
@given(case=cases, view_radius=st.sampled_from([1.0, 2.0, 3.0]))
def test_full_knowledge_exact_never_worse(case, view_radius):
    """ER = 1: EXACT's flown objective <= SC-MP, PP and SC; EXACT-NOCAM's <= PP's.

    This holds because EXACT re-solves the whole flight's objective, risk already flown
    included (see test_exact_full_knowledge_keeps_its_optimal_plan).
    """
    mission, _ = case.build()
    prior = np.ones(mission.world.n_regions, dtype=bool)
    results, _ = fly_all(mission, prior, view_radius)
    obj = {n: objective(r, mission.budget) for n, r in results.items()}
    worse = [f"{a} {obj[a]:.6g} > {b} {obj[b]:.6g}"
             for a, b in [("EXACT", "SC-MP"), ("EXACT", "PP"), ("EXACT", "SC"), ("EXACT-NOCAM", "PP")]
             if obj[a] > obj[b] + 1e-9 * max(1.0, obj[b])]
    assert not worse, "; ".join(worse)


def test_random_worlds_exercise_replanning_and_reconfiguration():
    """Guard against vacuous property tests: on paper-like worlds (10^3, lambda_o = 0.3,
    lambda_p = 0.1, T_b = 32, ER = 0.3, R = 2) SC-MP does replan and reconfigure, and in
    total its true risk is lower than PP's (as in the paper's Table I)."""
    replanned = reconfigured = 0
    risk = {"SC-MP": 0.0, "PP": 0.0}
    for seed in range(12):
        rng = np.random.default_rng(seed)
        budget = TimeBudget(32)
        wd = random_world(rng, (10, 10, 10), 0.3, 0.1, max_moves=36)
        mission = Mission(wd.world, budget)
        prior = prior_mask(rng, wd.world.n_regions, 0.3)
        results, truth = fly_all(mission, prior, 2.0)
        for name, r in results.items():
            check_flight(name, r, mission, truth)
        s = results["SC-MP"]
        replanned += s.replanning_rate > 0
        reconfigured += s.reconfiguration_rate > 0
        for k in risk:
            risk[k] += results[k].risk
    assert replanned >= 10 and reconfigured >= 10  # 12 and 12 at the time of writing
    assert risk["SC-MP"] < risk["PP"]


# ---------------------------------------------------------------- hand-made scenarios


def _gap_world():
    """9 x 5 x 1: a dense region (h = 2, r_high = 1) whose centre (an obstacle) sits at (4, 2)
    between start (0, 2) and goal (8, 2). Its 6-neighbours at d = 1 carry risk. The shortest
    paths (10 moves) all cross x = 4 at y = 1 or 3, both risky; a risk-free path must cross at
    y = 0 or 4 and takes 12 moves."""
    obs = np.zeros((9, 5, 1), dtype=bool)
    obs[4, 2, 0] = True
    return GridWorld(obs, [[4, 2, 0]], [2], (0, 2, 0), (8, 2, 0))


@pytest.mark.parametrize("er", [0.0, 1.0])
def test_risk_free_detour_within_budget(er):
    world = _gap_world()
    mission = Mission(world, TimeBudget(12))          # T_plan = 13.5: the 12-move detour fits
    prior = np.full(1, er >= 0.5)
    results, truth = fly_all(mission, prior, view_radius=10.0)
    for name, r in results.items():
        check_flight(name, r, mission, truth)
        assert r.status == "reached", name
    for name in ("SC-MP", "PP", "EXACT", "EXACT-NOCAM"):
        r = results[name]
        assert r.risk == 0.0 and r.steps == 12, name
        assert r.intrusion_rate == 0.0 and r.reconfiguration_rate == 0.0, name
        assert not np.any(truth.inside[r.path[1:, 0], r.path[1:, 1], r.path[1:, 2]])
    if er == 0.0:
        # the reference (no region known) is a 10-move risky path; SC-MP and PP detour from it
        ref = results["SC-MP"].reference
        assert len(ref) - 1 == 10
        assert truth.inside[ref[1:, 0], ref[1:, 1], ref[1:, 2]].any()
        for name in ("SC-MP", "PP"):
            assert not np.array_equal(results[name].path, ref), name
            assert results[name].replanning_rate > 0.0
        # SC keeps the risky reference and only switches the camera
        sc = results["SC"]
        assert sc.steps == 10 and sc.risk > 0 and sc.reconfiguration_rate > 0


@pytest.mark.parametrize("er", [0.0, 1.0])
def test_no_detour_in_budget_scmp_reconfigures(er):
    world = _gap_world()
    mission = Mission(world, TimeBudget(10))          # T_plan = 11.25: walks here have even length
    prior = np.full(1, er >= 0.5)
    results, truth = fly_all(mission, prior, view_radius=10.0)
    for name, r in results.items():
        check_flight(name, r, mission, truth)
        assert r.status == "reached" and r.steps == 10, name
    scmp, pp = results["SC-MP"], results["PP"]
    assert scmp.reconfiguration_rate > 0.0
    assert pp.reconfiguration_rate == 0.0
    assert scmp.risk < pp.risk
    # exactly one unavoidable risky cell: privacy mode there (SC-MP) or nominal (PP)
    assert scmp.risk == pytest.approx(E50, rel=1e-12)
    assert pp.risk == pytest.approx(E25, rel=1e-12)
    assert scmp.exposure_rate == 0.0 and pp.exposure_rate == pytest.approx(0.1)
    assert results["EXACT"].risk == pytest.approx(E50, rel=1e-12)
    assert results["EXACT-NOCAM"].risk == pytest.approx(E25, rel=1e-12)


@pytest.mark.parametrize("er", [0.0, 1.0])
def test_goal_inside_risk_zone(er):
    """The goal (4,1) is at d = 1 from a dense region at (5,1): its own risk is unavoidable
    and counted; SC-MP flies into it in privacy mode, PP in nominal mode."""
    obs = np.zeros((6, 3, 1), dtype=bool)
    obs[5, 1, 0] = True
    world = GridWorld(obs, [[5, 1, 0]], [2], (0, 1, 0), (4, 1, 0))
    mission = Mission(world, TimeBudget(4))
    results, truth = fly_all(mission, np.full(1, er >= 0.5), view_radius=2.0)
    for name, r in results.items():
        check_flight(name, r, mission, truth)
        assert r.status == "reached" and r.steps == 4, name
        assert truth.inside[world.goal]
    assert results["SC-MP"].risk == pytest.approx(E50, rel=1e-12)
    assert results["SC-MP"].modes[-1] == mission.camera.privacy
    assert results["PP"].risk == pytest.approx(E25, rel=1e-12)
    assert results["EXACT"].risk == pytest.approx(E50, rel=1e-12)


@pytest.mark.parametrize("er", [0.0, 1.0])
def test_start_inside_risk_zone(er):
    """Start (1,0) at d = 1 from a dense region at (0,0): the start's risk is not counted and
    a risk-free way out exists, so every planner flies risk-free."""
    obs = np.zeros((6, 3, 1), dtype=bool)
    obs[0, 0, 0] = True
    world = GridWorld(obs, [[0, 0, 0]], [2], (1, 0, 0), (5, 2, 0))
    mission = Mission(world, TimeBudget(6))
    results, truth = fly_all(mission, np.full(1, er >= 0.5), view_radius=2.0)
    assert truth.inside[world.start]
    for name, r in results.items():
        check_flight(name, r, mission, truth)
        assert r.status == "reached" and r.steps == 6, name
        assert r.risk == 0.0, name


@pytest.mark.parametrize("er", [0.0, 1.0])
def test_start_inside_r_low_zone(er):
    """The region's centre is the start itself (not an obstacle): the start is in its r_low
    zone, which may be left; every neighbour is at d = 1, so one risky step is unavoidable."""
    world = GridWorld(np.zeros((6, 3, 1), dtype=bool), [[0, 1, 0]], [2], (0, 1, 0), (5, 1, 0))
    mission = Mission(world, TimeBudget(5))
    results, truth = fly_all(mission, np.full(1, er >= 0.5), view_radius=2.0)
    assert truth.forbidden[world.start]
    for name, r in results.items():
        check_flight(name, r, mission, truth)
        assert r.status == "reached" and r.steps == 5, name
        assert math.isfinite(r.risk)
    assert results["SC-MP"].risk == pytest.approx(E50, rel=1e-12)
    assert results["PP"].risk == pytest.approx(E25, rel=1e-12)


def test_replanning_finds_nothing_aborts_safely():
    """A 1-wide corridor whose only way to the goal is a region's r_low zone, unknown before
    flight: once it is sensed nothing can be replanned, so the mission stops (infeasible)
    without ever entering the zone."""
    world = GridWorld(np.zeros((7, 1, 1), dtype=bool), [[3, 0, 0]], [2], (0, 0, 0), (6, 0, 0))
    mission = Mission(world, TimeBudget(6))
    results, truth = fly_all(mission, np.zeros(1, dtype=bool), view_radius=2.0)
    for name, r in results.items():
        check_flight(name, r, mission, truth)
        assert r.status == "infeasible", name
        assert r.steps == 1  # sensed at (1,0), d = 2; then no safe move
        assert r.detail
    assert "unreachable" in results["SC-MP"].detail
    # known before flight: no reference path at all
    results, _ = fly_all(mission, np.ones(1, dtype=bool), view_radius=2.0)
    for name, r in results.items():
        assert r.status == "infeasible" and r.steps == 0 and r.detail.startswith("reference:"), name


def test_segment_replan_fails_full_replan_succeeds():
    """Corridor y = 0 (walls at y = 1, x = 1..5) with an unknown r_low zone at (3,0). The
    segment (1,0) -> (5,0) cannot be repaired within its window (12 moves > T'_plan = 10), so
    Algorithm 1 keeps it, sees it is unsafe, and falls back to a full-horizon replan from
    (0,0) over y = 2 (10 moves <= T_plan = 12). SC does not replan and must stop."""
    obs = np.zeros((7, 3, 1), dtype=bool)
    obs[1:6, 1, 0] = True
    world = GridWorld(obs, [[3, 0, 0]], [2], (0, 0, 0), (6, 0, 0))
    mission = Mission(world, TimeBudget(10, 0.2))
    results, truth = fly_all(mission, np.zeros(1, dtype=bool), view_radius=3.0)
    for name, r in results.items():
        check_flight(name, r, mission, truth)
    for name in ("SC-MP", "PP", "EXACT", "EXACT-NOCAM"):
        r = results[name]
        assert r.status == "reached" and r.steps == 10 and r.risk == 0.0, name
        assert (3, 0, 0) not in {tuple(c) for c in r.path}
        assert np.any(r.path[:, 1] == 2), name  # went round the wall
    assert results["SC"].status == "infeasible" and results["SC"].steps == 0


def _inconsistency_world():
    """8 x 4 x 1. Start (0,0): its only free neighbour (1,0) lies at d = 1 from a 'big' region
    (h = 8, r_high = 1) at (1,1), so risk D is unavoidable. The straight route then passes
    (5,0), at d = 1 from a dense region at (5,1) (risk x); avoiding it takes 13 moves instead
    of 7. T_b = 7, delta = 1: T_plan = 14, phi(13) = e^(6/7) = 2.36."""
    classes = DEFAULT_RISK_CLASSES + (RiskClass("big", 8.0, 0.5, 1.0),)
    obs = np.zeros((8, 4, 1), dtype=bool)
    obs[0, 1, 0] = obs[1, 1, 0] = obs[5, 1, 0] = True
    world = GridWorld(obs, [[1, 1, 0], [5, 1, 0]], [3, 2], (0, 0, 0), (7, 0, 0), classes)
    return Mission(world, TimeBudget(7, 1.0))


def test_exact_full_knowledge_keeps_its_optimal_plan():
    """With every region known, EXACT's plan at t = 0 is the straight route, objective
    D' + x' = 8 e^-0.5 + 2 e^-0.5 = 6.07 (privacy camera). Once D is incurred, a re-solve of
    phi(t + tau) * PR(remaining) alone would prefer the 13-move zero-risk tail and fly
    phi(13) * D' = 2.36 * 4.85 = 11.43; minimising the whole-flight objective keeps 6.07."""
    mission = _inconsistency_world()
    prior = np.ones(2, dtype=bool)
    kn = Knowledge(mission.world, mission.camera, prior)
    plan0 = solve_full(mission, kn, mission.world.start, 0, with_camera=True)
    assert plan0.steps == 7
    assert plan0.objective == pytest.approx(10 * math.exp(-0.5), rel=1e-12)
    results, truth = fly_all(mission, prior, view_radius=1.0)
    for name, r in results.items():
        check_flight(name, r, mission, truth)
        assert r.status == "reached", name
    b = mission.budget
    assert objective(results["SC"], b) == pytest.approx(plan0.objective, rel=1e-12)
    assert objective(results["SC-MP"], b) == pytest.approx(plan0.objective, rel=1e-12)
    # EXACT with full knowledge should fly its t = 0 optimum
    assert objective(results["EXACT"], b) == pytest.approx(plan0.objective, rel=1e-9)
    np.testing.assert_array_equal(results["EXACT"].path, plan0.path)


def test_exact_nocam_full_knowledge_keeps_its_optimal_plan():
    """Same defect for EXACT-NOCAM (problem 4): it flies 2.36 * 8 e^-0.25 = 14.68 while PP,
    flying the t = 0 optimum of (4), gets 8 e^-0.25 + 2 e^-0.25 = 7.79."""
    mission = _inconsistency_world()
    prior = np.ones(2, dtype=bool)
    results, _ = fly_all(mission, prior, view_radius=1.0)
    b = mission.budget
    assert objective(results["PP"], b) == pytest.approx(10 * math.exp(-0.25), rel=1e-12)
    assert objective(results["EXACT-NOCAM"], b) <= objective(results["PP"], b) + 1e-9


def test_make_planner_names():
    for name in PLANNERS:
        p = make_planner(name)
        assert p.name == name
        assert make_planner(name.lower()).name == name
