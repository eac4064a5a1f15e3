"""planner.choices: every named evaluation choice, switched alone on a small hand-made world.

Each test flies (or plans one step of) a world built by hand so that the outcome under the
paper's default and under the switched value can be worked out on paper; both are asserted.
The experiment layer (profiles, the ablation) is tested in test_profiles.py.

Risk values (eq 1, dense class h = 2, r_high = 1): a cell at d = 1 from a region's centre costs
E25 = 2 exp(-0.25) with the nominal camera (ws = 0.5) and E50 = 2 exp(-0.5) in privacy mode
(ws = 1); the region's centre itself is denied (inf). Cells at d >= sqrt(2) carry no risk.
Grids are written (x, y) with z = 0.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from planner.choices import (
    CODE_BUDGETS,
    NAMES,
    Choices,
    format_value,
    parse_settings,
    parse_value,
)
from planner.episode import GroundTruth, run_episode
from planner.exact import Plan, Window, phi, solve, step_penalty
from planner.generate import prior_mask, random_world
from planner.model import (
    DEFAULT_RISK_CLASSES,
    CameraConfig,
    GridWorld,
    PlannerInputError,
    RiskClass,
    TimeBudget,
    manhattan,
)
from planner.online import SCMP, Knowledge, Mission, StepInfo, Trajectory, make_planner
from planner.risk import true_fields

E25 = 2 * math.exp(-0.25)   # dense class at d = 1, nominal camera
E50 = 2 * math.exp(-0.5)    # dense class at d = 1, privacy camera
DENSE = 2                   # index of the dense class in DEFAULT_RISK_CLASSES

#: the authors' code, every choice (scmp_sim/data/profiles.toml's paper-code, fixed_map aside)
PAPER_CODE = ("h=3/2/1,r_low=0,budget=code,objective=per-step-free,sense_in_privacy=off,trigger=next,"
              "segment_map=true,late_detour=camera,failed_segment=skip,loop_check=on,intrusion_cells=interior,"
              "intrusion_mean=pooled,replanning=attempts")


def cells2(a) -> list[tuple[int, int]]:
    """(x, y) of each cell of an (n, 3) array: the hand-made worlds are flat (z = 0)."""
    return [(int(c[0]), int(c[1])) for c in np.asarray(a)]


def one_line_error(fn, *names):
    with pytest.raises(PlannerInputError) as e:
        fn()
    msg = str(e.value)
    assert "\n" not in msg
    for n in names:
        assert n in msg, (n, msg)
    return msg


# ---------------------------------------------------------------- parsing, names, keys


def test_default_choices_are_the_paper():
    ch = Choices()
    assert ch.key() == "" and ch.changed() == {}
    assert ch.h == (8.0, 5.0, 2.0) and ch.r_low == 0.5 and ch.fixed_map is None
    assert (ch.budget, ch.objective, ch.trigger, ch.segment_map) == ("caption", "product", "ahead", "known")
    assert (ch.late_detour, ch.failed_segment, ch.intrusion_cells) == ("accept", "keep", "flown")
    assert (ch.intrusion_mean, ch.replanning) == ("episodes", "changed")
    assert ch.sense_in_privacy is True and ch.loop_check is False
    assert ch.risk_classes() == DEFAULT_RISK_CLASSES


def test_bad_settings_are_one_line_errors_naming_the_choice():
    one_line_error(lambda: Choices().with_settings({"objectiv": "per-step"}), "unknown choice", "'objectiv'")
    one_line_error(lambda: Choices().with_settings({"trigger": "soon"}), "choice trigger", "ahead, next", "'soon'")
    one_line_error(lambda: Choices().with_settings({"objective": "sum"}), "choice objective", "per-step-free")
    one_line_error(lambda: Choices().with_settings({"h": "3/2"}), "choice h", "3 impacts")
    one_line_error(lambda: Choices().with_settings({"h": "a/b/c"}), "choice h", "'a/b/c'")
    one_line_error(lambda: Choices().with_settings({"h": "3/-2/1"}), "choice h", ">= 0")
    one_line_error(lambda: Choices().with_settings({"loop_check": "maybe"}), "choice loop_check", "on or off")
    one_line_error(lambda: Choices().with_settings({"r_low": "wide"}), "choice r_low")
    one_line_error(lambda: Choices().with_settings({"r_low": "1.5"}), "choice r_low", "[0, 1]")
    one_line_error(lambda: parse_settings("objective"), "name=value", "'objective'")
    one_line_error(lambda: Choices().with_settings(parse_settings("trigger=next,budget=cap")), "choice budget",
                   "caption, code")


def test_parse_settings_and_key_round_trip():
    s = parse_settings("h=3/2/1,objective=per-step")
    assert s == {"h": "3/2/1", "objective": "per-step"}
    ch = Choices().with_settings(s)
    assert ch.h == (3.0, 2.0, 1.0) and ch.objective == "per-step"
    assert ch.key() == "h=3/2/1,objective=per-step"
    assert Choices().with_settings(parse_settings(ch.key())) == ch
    assert parse_settings(" h = 3/2/1 , , objective=per-step ") == s  # blanks and empty parts ignored
    # the whole paper-code set: changed() names all 13, key() leaves out the summary-only two
    code = Choices().with_settings(parse_settings(PAPER_CODE))
    assert code.changed() == dict(p.split("=") for p in PAPER_CODE.split(","))
    assert "intrusion_mean" not in code.key() and "replanning" not in code.key()
    back = Choices().with_settings(parse_settings(code.key()))
    assert back == replace(code, intrusion_mean="episodes", replanning="changed")
    assert Choices().with_settings(code.changed()) == code
    # every field is a named choice whose default formats and parses back to itself
    for name in NAMES:
        v = getattr(Choices(), name)
        assert parse_value(name, format_value(v)) == v, name


# ---------------------------------------------------------------- world generator choices


def _goal_in_zone_world(risk_classes=DEFAULT_RISK_CLASSES) -> GridWorld:
    """6 x 3: start (0,1), goal (4,1) at d = 1 from a dense region centred on the obstacle (5,1):
    the straight 4-move flight is the only shortest one and its last cell, the goal, is risky."""
    obs = np.zeros((6, 3, 1), dtype=bool)
    obs[5, 1, 0] = True
    return GridWorld(obs, [[5, 1, 0]], [DENSE], (0, 1, 0), (4, 1, 0), risk_classes)


def test_h_sets_the_impacts_of_the_classes():
    code = Choices().with_settings({"h": "3/2/1"})
    assert [rc.h for rc in code.risk_classes()] == [3.0, 2.0, 1.0]
    # only the impacts change: the radii stay the paper's
    assert [(rc.name, rc.r_low, rc.r_high) for rc in code.risk_classes()] == \
        [(rc.name, rc.r_low, rc.r_high) for rc in DEFAULT_RISK_CLASSES]
    # the unavoidable risky goal: SC-MP enters it in privacy mode, PP nominal; h_dense 2 -> 1
    for ch, scale in ((Choices(), 1.0), (code, 0.5)):
        mission = Mission(_goal_in_zone_world(ch.risk_classes()), TimeBudget(4))
        prior = np.ones(1, dtype=bool)
        scmp = run_episode(mission, make_planner("SC-MP", ch), prior, 2.0, choices=ch)
        pp = run_episode(mission, make_planner("PP", ch), prior, 2.0, choices=ch)
        assert scmp.status == pp.status == "reached" and scmp.steps == pp.steps == 4
        assert scmp.risk == pytest.approx(scale * E50, rel=1e-12)
        assert pp.risk == pytest.approx(scale * E25, rel=1e-12)


def test_r_low():
    zero = Choices().with_settings({"r_low": "0"})
    assert zero.r_low == 0.0 and zero.key() == "r_low=0"
    assert all(rc.r_low == 0.0 for rc in zero.risk_classes())
    # one region of each class: on a grid the distances are 0, 1, sqrt 2, ...: any r_low < 1
    # denies the centre voxel only, so 0 and the paper's 0.5 give the same fields (inf at d = 0)
    obs = np.zeros((9, 5, 5), dtype=bool)
    centres, classes = [[2, 2, 2], [5, 2, 2], [7, 2, 2]], [0, 1, 2]
    fields = []
    for ch in (Choices(), zero):
        f = true_fields(GridWorld(obs, centres, classes, (0, 0, 0), (8, 4, 4), ch.risk_classes()), CameraConfig())
        assert np.isinf(f[:, 2, 2, 2]).all() and np.isfinite(f[:, 2, 2, 3]).all()
        assert np.isinf(f).sum() == 2 * 3  # the three centres, in both camera modes
        fields.append(f)
    f0, f1 = fields
    np.testing.assert_array_equal(f0, f1)
    # r_low = 1 (the largest allowed: the dense class's r_high) denies the d = 1 ring as well:
    # the goal at d = 1 becomes a forbidden cell and no reference path exists
    one = Choices().with_settings({"r_low": "1"})
    ok = run_episode(Mission(_goal_in_zone_world(), TimeBudget(4)), make_planner("SC-MP"), np.ones(1, bool), 2.0)
    bad = run_episode(Mission(_goal_in_zone_world(one.risk_classes()), TimeBudget(4)),
                      make_planner("SC-MP", one), np.ones(1, bool), 2.0, choices=one)
    assert ok.status == "reached" and ok.steps == 4
    assert bad.status == "infeasible" and bad.steps == 0 and bad.detail.startswith("reference:")
    assert "goal blocked" in bad.detail


def test_fixed_map_parsing_and_key():
    # the experiment applies it (test_profiles.py); here: the values and the episode key
    assert parse_value("fixed_map", "off") is None
    assert parse_value("fixed_map", "on") == 0 and parse_value("fixed_map", "yes") == 0
    assert parse_value("fixed_map", "4") == 4
    assert Choices().with_settings({"fixed_map": "on"}).key() == "fixed_map=0"
    four = Choices().with_settings({"fixed_map": "4"})
    assert four.fixed_map == 4 and four.key() == "fixed_map=4"
    assert Choices().with_settings(parse_settings(four.key())) == four
    assert Choices().with_settings({"fixed_map": "off"}) == Choices()
    one_line_error(lambda: parse_value("fixed_map", "-1"), "choice fixed_map", "'-1'")
    one_line_error(lambda: parse_value("fixed_map", "first"), "choice fixed_map", "'first'")
    one_line_error(lambda: Choices(fixed_map=-2), "choice fixed_map")


# ---------------------------------------------------------------- time budget


def test_budget_caption_versus_code():
    cap, code = Choices(), Choices(budget="code")
    d = 27  # Table I's 10 x 10 x 10 grid, (0,0,0) -> (9,9,9)
    assert d == manhattan((0, 0, 0), (9, 9, 9))
    # caption: T_b and delta as given; code: T_opt = ceil(k_opt d), T_plan = ceil(5/3 d) = 45
    expect = {32: ((32, 36), (36, 45)), 30: ((30, 33.75), (30, 45)), 36: ((36, 40.5), (36, 45))}
    for tb, ((c_opt, c_plan), (k_opt, k_plan)) in expect.items():
        b = cap.time_budget(tb, 0.125, d)
        assert (b.t_b, b.delta) == (tb, 0.125) and b.t_plan == pytest.approx(c_plan)
        b = code.time_budget(tb, 0.125, d)
        assert b.t_b == k_opt
        assert b.t_plan == pytest.approx(k_plan, abs=1e-9)
        assert Window(b.t_b, b.t_plan).max_steps == k_plan  # the hard cap, not 44 by rounding
    assert set(CODE_BUDGETS) == {30.0, 32.0, 36.0}
    # the objective and eta travel with the budget
    b = Choices(budget="code", objective="per-step").time_budget(32, 0.125, d, eta=2.0)
    assert (b.objective, b.eta) == ("per-step", 2.0)
    # the caption's budget works for any T_b; the code's only knows the three captions
    assert cap.time_budget(33, 0.125, d).t_b == 33
    msg = one_line_error(lambda: code.time_budget(33, 0.125, d), "budget=code", "33")
    assert all(f"{k:g}" in msg for k in CODE_BUDGETS)  # it names the T_b it knows


# ---------------------------------------------------------------- planning objective


def test_objective_late_risk_free_detour_versus_short_risky_path():
    """2 x 5: start (0,0), goal (0,4); (0,2) costs 1, (1,0) and (1,4) are blocked. The straight
    path takes 4 moves (risk 1); the only risk-free one, down at y = 1 and up at y = 3, takes
    6 = T_plan > T_opt = 4 moves, its steps 5 and 6 late and risk-free."""
    cost = np.zeros((2, 5, 1))
    cost[0, 2, 0] = 1.0
    cost[1, 0, 0] = cost[1, 4, 0] = np.inf
    detour = [(0, 0), (0, 1), (1, 1), (1, 2), (1, 3), (0, 3), (0, 4)]
    straight = [(0, y) for y in range(5)]
    got = {o: solve(cost, (0, 0, 0), (0, 4, 0), Window(4, 6, 1.0, o)) for o in ("product", "per-step", "per-step-free")}
    # product: phi(6) * 0 = 0 beats phi(4) * 1 = 1
    p = got["product"]
    assert cells2(p.path) == detour and p.risk == 0.0 and p.objective == 0.0 and p.phi == pytest.approx(math.e)
    # per-step: the two late risk-free steps cost 1 each: 2 > 1, the straight path wins
    p = got["per-step"]
    assert cells2(p.path) == straight and p.risk == 1.0 and p.objective == 1.0 and p.phi == 1.0
    # per-step-free: late risk-free steps cost nothing: the detour again, objective 0
    p = got["per-step-free"]
    assert cells2(p.path) == detour and p.risk == 0.0 and p.objective == 0.0


def test_objective_early_risk_is_not_multiplied_per_step():
    """2 x 6: start (0,0) whose only free neighbour (0,1) costs 1 (unavoidable); (0,3) costs 1;
    (1,0), (1,1), (1,5) blocked. Straight: 5 moves, PR 2. Detour (down at y = 2, up at y = 4):
    7 = T_plan moves, PR 1, steps 6 and 7 late and risk-free. T_opt = 5: phi(7) = e."""
    cost = np.zeros((2, 6, 1))
    cost[0, 1, 0] = cost[0, 3, 0] = 1.0
    cost[1, 0, 0] = cost[1, 1, 0] = cost[1, 5, 0] = np.inf
    detour = [(0, 0), (0, 1), (0, 2), (1, 2), (1, 3), (1, 4), (0, 4), (0, 5)]
    straight = [(0, y) for y in range(6)]
    w = {o: Window(5, 7, 1.0, o) for o in ("product", "per-step", "per-step-free")}
    # product: straight phi(5) * 2 = 2 < detour phi(7) * 1 = e
    p = solve(cost, (0, 0, 0), (0, 5, 0), w["product"])
    assert cells2(p.path) == straight and p.risk == 2.0 and p.objective == 2.0
    # per-step: detour 1 + 1 + 1 = 3 > 2
    p = solve(cost, (0, 0, 0), (0, 5, 0), w["per-step"])
    assert cells2(p.path) == straight and p.risk == 2.0 and p.objective == 2.0
    # per-step-free: detour 1 + 0 + 0 = 1 < 2; Plan.risk is the PR along it, phi its penalty
    p = solve(cost, (0, 0, 0), (0, 5, 0), w["per-step-free"])
    assert cells2(p.path) == detour and p.risk == 1.0 and p.objective == 1.0
    assert p.phi == pytest.approx(math.e) and p.steps == 7


def test_objective_late_risky_step_charged_at_its_step():
    """1 x 4 corridor, every cell costs 1, T_opt = 2, T_plan = 4: the only path enters its third
    cell at step 3 > T_opt: per-step charges 1 + 1 + phi(3) * 1, product phi(3) * 3."""
    cost = np.ones((1, 4, 1))
    e = math.exp(0.5)  # phi(3) = exp((3 - 2) / (4 - 2))
    assert step_penalty(3, 2, 4) == pytest.approx(e) == pytest.approx(phi(3, 2, 4))
    for o, obj in (("product", 3 * e), ("per-step", 2 + e), ("per-step-free", 2 + e)):
        p = solve(cost, (0, 0, 0), (0, 3, 0), Window(2, 4, 1.0, o))
        assert isinstance(p, Plan) and p.steps == 3
        assert p.risk == 3.0 and p.phi == pytest.approx(e)
        assert p.objective == pytest.approx(obj, rel=1e-12), o
    # incurred risk is added to the per-step sum (not multiplied)
    p = solve(cost, (0, 0, 0), (0, 3, 0), Window(2, 4, 1.0, "per-step"), incurred=0.5)
    assert p.objective == pytest.approx(2.5 + e, rel=1e-12)


def _gap_world() -> GridWorld:
    """9 x 5 (test_planners): a dense region on the obstacle (4,2) between start (0,2) and goal
    (8,2): every 10-move path crosses x = 4 at y = 1 or 3 (risky, E25); risk-free ones take 12."""
    obs = np.zeros((9, 5, 1), dtype=bool)
    obs[4, 2, 0] = True
    return GridWorld(obs, [[4, 2, 0]], [DENSE], (0, 2, 0), (8, 2, 0))


def test_objective_reaches_the_flight_through_the_budget():
    """T_b = 10, delta = 0.25 (T_plan = 12.5), region known: PP (no camera) detours risk-free
    (12 moves) under product and per-step-free; per-step charges the two late steps 2 > E25 and
    flies 10 moves through the risky cell."""
    world = _gap_world()
    for o, steps, risk in (("product", 12, 0.0), ("per-step", 10, E25), ("per-step-free", 12, 0.0)):
        ch = Choices(objective=o)
        b = ch.time_budget(10, 0.25, manhattan(world.start, world.goal))
        assert b.objective == o
        r = run_episode(Mission(world, b), make_planner("PP", ch), np.ones(1, bool), 10.0, record=True, choices=ch)
        assert r.status == "reached" and r.steps == steps and len(r.reference) - 1 == steps, o
        assert r.risk == pytest.approx(risk, rel=1e-12, abs=0.0), o


# ---------------------------------------------------------------- sensing


def test_sense_in_privacy_off_misses_a_region_seen_only_in_privacy_mode():
    """2 x 7 corridor y = 0..6 at x = 0 (x = 1 all obstacles). Dense regions A1 (1,2) and A2
    (1,3) are known, making (0,2) and (0,3) risky; B (1,4), unknown, makes (0,4) risky. R = 2.5:
    B is in view from (0,2) (d = sqrt 5) and (0,3), not from (0,1) (d = sqrt 10). SC flies (0,2)
    and (0,3) in privacy mode: sensing on, it sees B there and enters (0,4) in privacy mode too;
    off, the camera is off in those cells, B is first seen from (0,4) itself, entered nominal."""
    obs = np.zeros((2, 7, 1), dtype=bool)
    obs[1, :, 0] = True
    world = GridWorld(obs, [[1, 2, 0], [1, 3, 0], [1, 4, 0]], [DENSE] * 3, (0, 0, 0), (0, 6, 0))
    mission = Mission(world, TimeBudget(6))
    prior = np.array([True, True, False])
    out = {}
    for value in ("on", "off"):
        ch = Choices().with_settings({"sense_in_privacy": value})
        out[value] = run_episode(mission, make_planner("SC", ch), prior, 2.5, record=True, choices=ch)
        assert out[value].status == "reached" and out[value].steps == 6
        assert cells2(out[value].path) == [(0, y) for y in range(7)]
    assert out["on"].modes.tolist() == [0, 0, 1, 1, 1, 0, 0]
    assert out["off"].modes.tolist() == [0, 0, 1, 1, 0, 0, 0]
    assert out["on"].risk == pytest.approx(3 * E50, rel=1e-12)
    assert out["off"].risk == pytest.approx(2 * E50 + E25, rel=1e-12)
    assert out["on"].exposure_rate == 0.0 and out["off"].exposure_rate == pytest.approx(1 / 6)
    assert Choices(sense_in_privacy=False).key() == "sense_in_privacy=off"


# ---------------------------------------------------------------- replanning (SCMP)


def _corridor_world(with_b: bool = False, h3: bool = False) -> GridWorld:
    """3 x 7 (4 x 7 with B): start (1,0), goal (1,6). Region A on the obstacle (0,4) makes the
    straight line's (1,4) risky (d = 1). The reference (A unknown) is the straight line, the only
    6-move path. The only 4-move risk-free detour of (1,3) -> (1,5) is (2,3), (2,4), (2,5).
    with_b: a dense region B on the obstacle (3,4) puts risk on (2,4) (and (3,3), (3,5)): then
    no risk-free way across y = 4 exists. h3: A is of a class with h = 3 (r_high 1)."""
    shape = (4 if with_b else 3, 7, 1)
    obs = np.zeros(shape, dtype=bool)
    obs[0, 4, 0] = True
    centres, classes = [[0, 4, 0]], [3 if h3 else DENSE]
    if with_b:
        obs[3, 4, 0] = True
        centres.append([3, 4, 0])
        classes.append(DENSE)
    rcs = DEFAULT_RISK_CLASSES + (RiskClass("h3", 3.0, 0.5, 1.0),) if h3 else DEFAULT_RISK_CLASSES
    return GridWorld(obs, centres, classes, (1, 0, 0), (1, 6, 0), rcs)


STRAIGHT = [(1, y) for y in range(7)]
DETOUR = [(1, 0), (1, 1), (1, 2), (1, 3), (2, 3), (2, 4), (2, 5), (1, 5), (1, 6)]


def _first_step(world, budget, choices, detect=(0,)):
    """The reference (no region known), region(s) ``detect`` sensed at the start, step 0."""
    mission = Mission(world, budget)
    kn = Knowledge(world, mission.camera, np.zeros(world.n_regions, dtype=bool))
    planner = SCMP(choices=choices)
    ref = planner.start(mission, kn)
    assert cells2(ref.cells) == STRAIGHT
    kn.detect(np.array(detect))
    new, info = planner.step(0, ref, kn)
    return planner, kn, ref, new, info


def test_trigger_ahead_replans_a_risky_run_ahead_next_waits_for_it():
    """T_b = 8: at t = 0 A is detected; the risky cell (1,4) is 4 cells ahead, not next."""
    world, budget = _corridor_world(), TimeBudget(8)
    # ahead (the paper): the run is replanned at once, by the risk-free (7) detour
    _, _, ref, new, info = _first_step(world, budget, Choices())
    assert (info.segments, info.solved_by_7, info.solved_by_8, info.kept) == (1, 1, 0, 0)
    assert cells2(new.cells) == DETOUR and new.modes.tolist() == [0] * 9
    # next: no replanning at this step, the trajectory is returned unchanged
    planner, kn, ref, new, info = _first_step(world, budget, Choices(trigger="next"))
    assert info == StepInfo() and info.segments == 0
    assert new is ref and cells2(new.cells) == STRAIGHT
    # ... until the risky cell is the next one (t = 3 at (1,3)), with the region in view:
    # one segment from the current cell (1,3) to the first risk-free cell (1,5)
    at3 = Trajectory(ref.cells[3:], ref.modes[3:])
    new, info = planner.step(3, at3, kn)
    assert (info.segments, info.solved_by_7) == (1, 1)
    assert cells2(new.cells) == DETOUR[3:]
    # ... and only with a region in view: the same step with nothing in view does nothing
    kn.in_view = np.zeros(0, dtype=np.int64)
    new, info = planner.step(3, at3, kn)
    assert info.segments == 0 and new is at3


def test_segment_map_true_searches_the_true_map():
    """4 x 7 with B unknown (only A is detected). Known map: the detour via (2,4) looks risk-free
    and is taken, though (2,4) is in B's zone. True map (oracle): no risk-free crossing of y = 4
    exists (x = 0, 3 obstacles, x = 1, 2 risky), so (7) finds none and SC-MP goes to (8): the
    straight line with the privacy camera at (1,4), never entering B's zone."""
    world, budget = _corridor_world(with_b=True), TimeBudget(8)
    truth = GroundTruth(Mission(world, budget))
    _, _, _, new, info = _first_step(world, budget, Choices())
    assert (info.segments, info.solved_by_7, info.solved_by_8) == (1, 1, 0)
    assert cells2(new.cells) == DETOUR
    assert truth.inside[2, 4, 0]  # the known-map detour enters B's (undetected) zone
    _, _, _, new, info = _first_step(world, budget, Choices(segment_map="true"))
    assert (info.segments, info.solved_by_7, info.solved_by_8) == (1, 0, 1)
    assert cells2(new.cells) == STRAIGHT and new.modes.tolist() == [0, 0, 0, 0, 1, 0, 0]
    assert (2, 4) not in cells2(new.cells)


def test_late_detour_camera_sends_a_late_detour_to_phase_2():
    """3 x 7 with A of impact 3; T_b = 6, delta = 1/3 (T_plan = 8). At t = 0 the segment
    (1,3) -> (1,5) has T'_opt = 6 - 3 - 1 = 2 and T'_plan = 4: the 4-move risk-free detour is late.
    accept takes it by (7); camera sends it to (8)."""
    world = _corridor_world(h3=True)
    # the paper's objective (product): (8)'s optimum is then the same risk-free detour (objective 0),
    # so camera only moves the count from solved_by_7 to solved_by_8
    b = TimeBudget(6, 1 / 3)
    _, _, _, new, info = _first_step(world, b, Choices())
    assert (info.solved_by_7, info.solved_by_8) == (1, 0) and cells2(new.cells) == DETOUR
    _, _, _, new, info = _first_step(world, b, Choices(late_detour="camera"))
    assert (info.solved_by_7, info.solved_by_8) == (0, 1) and cells2(new.cells) == DETOUR
    assert new.modes.tolist() == [0] * 9
    # objective per-step: (7) still prefers the detour (2 late steps, 2 < 3 e^-0.25 = 2.34), but
    # (8) the straight line with privacy at (1,4) (3 e^-0.5 = 1.82 < 2)
    ps = TimeBudget(6, 1 / 3, objective="per-step")
    base = Choices(objective="per-step")
    _, _, _, new, info = _first_step(world, ps, base)
    assert (info.solved_by_7, info.solved_by_8) == (1, 0) and cells2(new.cells) == DETOUR
    _, _, _, new, info = _first_step(world, ps, replace(base, late_detour="camera"))
    assert (info.solved_by_7, info.solved_by_8) == (0, 1)
    assert cells2(new.cells) == STRAIGHT and new.modes.tolist() == [0, 0, 0, 0, 1, 0, 0]
    # flown (A unknown, R = 3: seen from (1,2), d = sqrt 5)
    flights = (("accept", 8, 0.0, [0] * 9), ("camera", 6, 3 * math.exp(-0.5), [0, 0, 0, 0, 1, 0, 0]))
    for ld, steps, risk, modes in flights:
        ch = replace(base, late_detour=ld)
        r = run_episode(Mission(world, ps), make_planner("SC-MP", ch), np.zeros(1, bool), 3.0, record=True, choices=ch)
        assert r.status == "reached" and r.steps == steps and r.modes.tolist() == modes, ld
        assert r.risk == pytest.approx(risk, rel=1e-12, abs=0.0)


def _blocked_corridor() -> GridWorld:
    """7 x 1 corridor, start (0,0), goal (6,0); a dense region centred on the free cell (3,0): its
    centre is denied, so once it is seen (from (1,0), d = 2 = R) no path to the goal exists."""
    return GridWorld(np.zeros((7, 1, 1), dtype=bool), [[3, 0, 0]], [DENSE], (0, 0, 0), (6, 0, 0))


def test_failed_segment_skip_jumps_over_a_segment_with_no_solution():
    mission = Mission(_blocked_corridor(), TimeBudget(6))
    prior = np.zeros(1, dtype=bool)
    out = {}
    for name in ("PP", "SC-MP"):
        for fs in ("keep", "skip"):
            ch = Choices(failed_segment=fs)
            out[name, fs] = run_episode(mission, make_planner(name, ch), prior, 2.0, record=True, choices=ch)
    # keep: the segment (2,0)..(4,0) is kept, enters the denied centre: the full replan fails too
    for key in (("PP", "keep"), ("SC-MP", "keep"), ("SC-MP", "skip")):
        r = out[key]
        assert r.status == "infeasible" and r.steps == 1 and "unreachable" in r.detail, key
        assert [c[0] for c in cells2(r.path)] == [0, 1]
    # skip (PP only): the segment is dropped, (1,0) -> (5,0) is one move; then the goal
    rec = _Recorder(make_planner("PP", Choices(failed_segment="skip")))
    r = run_episode(mission, rec, prior, 2.0, record=True, choices=Choices(failed_segment="skip"))
    np.testing.assert_array_equal(r.path, out["PP", "skip"].path)
    assert check_flight("PP", r, rec, mission, GroundTruth(mission), interior=False) == 1
    assert r.status == "reached" and r.steps == 3 and r.risk == 0.0 and r.intrusions == 0
    assert [c[0] for c in cells2(r.path)] == [0, 1, 5, 6]
    # the step itself: one kept segment, the jump ends on p_j = (5,0) of the previous plan
    pp = make_planner("PP", Choices(failed_segment="skip"))
    kn = Knowledge(mission.world, mission.camera, prior)
    ref = pp.start(mission, kn)
    kn.detect(np.array([0]))
    at1 = Trajectory(ref.cells[1:], ref.modes[1:])
    new, info = pp.step(1, at1, kn)
    assert (info.segments, info.kept, info.solved_by_7, info.full_replan, info.aborted) == (1, 1, 0, False, False)
    assert [c[0] for c in cells2(new.cells)] == [1, 5, 6]


def _backtrack_world() -> GridWorld:
    """4 x 5, start (2,0), goal (2,4); obstacles (1,1), (3,1) (walls beside (2,1)), (0,3), and
    regions A on the obstacle (3,2) and C on the obstacle (1,4), both dense, both unknown.

        y:   0 1 2 3 4
        x=0  . . . # .
        x=1  . # . r C      r: risky from C;  a: risky from A
        x=2  S . a . G/r
        x=3  . # A a .

    At t = 0, A is seen (d = sqrt 5 <= R = 2.5): (2,2) is risky. p_i = (2,1) is a dead end, so
    the only risk-free detour to p_j = (2,3) (8 moves, the window's T'_plan = 10 - 1 - 1) goes
    back through the start: (2,1) (2,0) (1,0) (0,0) (0,1) (0,2) (1,2) (1,3) (2,3). C, seen from
    (0,2) (d = sqrt 5), makes (1,3) and the goal risky, unavoidably."""
    obs = np.zeros((4, 5, 1), dtype=bool)
    for c in ((1, 1), (3, 1), (3, 2), (0, 3), (1, 4)):
        obs[c[0], c[1], 0] = True
    return GridWorld(obs, [[3, 2, 0], [1, 4, 0]], [DENSE, DENSE], (2, 0, 0), (2, 4, 0))


def test_loop_check_leaves_a_plan_that_revisits_without_a_risky_run_alone():
    # the spliced SC-MP plan of this world revisits the start ((2,0) (2,1) (2,0) ...), but not
    # straight after a run of known risk: the code's check (a segment ending on the current
    # cell) does not fire, and the flight is the same with it on
    mission = Mission(_backtrack_world(), TimeBudget(10, 0.0))
    prior = np.zeros(2, dtype=bool)
    loop = [(2, 0), (2, 1), (2, 0), (1, 0), (0, 0), (0, 1), (0, 2), (1, 2), (1, 3), (2, 3), (2, 4)]
    off = run_episode(mission, make_planner("SC-MP"), prior, 2.5, record=True)
    assert off.status == "reached" and off.steps == 10 and off.loops_cut == 0
    assert cells2(off.path) == loop
    ch = Choices(loop_check=True)
    on = run_episode(mission, make_planner("SC-MP", ch), prior, 2.5, record=True, choices=ch)
    assert on.loops_cut == 0 and cells2(on.path) == loop and on.modes.tolist() == off.modes.tolist()


class _GivenPlan:
    """A test-local planner whose plan is a given trajectory (the loop check's input), never replanned."""

    name = "GIVEN"

    def __init__(self, cells):
        self.cells = np.array([(x, 0, 0) for x in cells], dtype=np.int64)

    def start(self, mission, knowledge):
        return Trajectory(self.cells, np.zeros(len(self.cells), dtype=np.int8))

    def step(self, t, traj, knowledge):
        return traj, StepInfo()


def _risky_corridor_world():
    """Corridor y = 0, x = 0..4; a dense region (h 2, r_high 1) centred on the obstacle (1, 1):
    of the corridor only (1, 0) is within r_high (d = 1); (0, 0) and (2, 0) are at sqrt 2."""
    obs = np.zeros((5, 2, 1), dtype=bool)
    obs[1, 1, 0] = True
    return GridWorld(obs, [(1, 1, 0)], [2], (0, 0, 0), (4, 0, 0))


def test_loop_check_cuts_a_risky_run_back_to_the_current_cell():
    mission = Mission(_risky_corridor_world(), TimeBudget(8))
    known = np.ones(1, dtype=bool)
    ch = Choices(loop_check=True)
    # 0 -> 1 (risky) -> 0: the run of risk ends on the current cell: cut, then flown as it is
    plan = [0, 1, 0, 1, 2, 3, 4]
    off = run_episode(mission, _GivenPlan(plan), known, 1.0, record=True)
    assert off.status == "reached" and off.steps == 6 and off.loops_cut == 0
    assert [c[0] for c in cells2(off.path)] == plan and off.intrusions == 2
    on = run_episode(mission, _GivenPlan(plan), known, 1.0, record=True, choices=ch)
    assert on.status == "reached" and on.steps == 4 and on.loops_cut == 1
    assert [c[0] for c in cells2(on.path)] == [0, 1, 2, 3, 4] and on.intrusions == 1
    # 0 -> 1 (risky) -> 2 -> 1 -> 0: the risky run ends on 2, not on the current cell: no cut
    plan = [0, 1, 2, 1, 0, 1, 2, 3, 4]
    on = run_episode(mission, _GivenPlan(plan), known, 1.0, record=True, choices=ch)
    assert on.loops_cut == 0 and [c[0] for c in cells2(on.path)] == plan
    # the region unknown: nothing ahead is risky, so no cut either
    on = run_episode(mission, _GivenPlan([0, 1, 0, 1, 2, 3, 4]), np.zeros(1, bool), 0.0, record=True, choices=ch)
    assert on.loops_cut == 0 and on.steps == 6


# ---------------------------------------------------------------- metrics


def test_intrusion_cells_interior_leaves_the_goal_out():
    # goal inside the region's r_high sphere: counted in flown, not in interior; 4 moves either way
    mission = Mission(_goal_in_zone_world(), TimeBudget(4))
    out = {}
    for ic in ("flown", "interior"):
        ch = Choices(intrusion_cells=ic)
        out[ic] = run_episode(mission, make_planner("SC-MP", ch), np.ones(1, bool), 2.0, choices=ch)
        assert out[ic].status == "reached" and out[ic].steps == 4
        assert out[ic].risk == pytest.approx(E50, rel=1e-12)
    assert (out["flown"].intrusions, out["flown"].intrusion_rate) == (1, 0.25)
    assert (out["interior"].intrusions, out["interior"].intrusion_rate) == (0, 0.0)
    # an intrusion in mid-flight counts in both (gap world, T_b = 10: one risky cell, goal clear)
    for ic in ("flown", "interior"):
        ch = Choices(intrusion_cells=ic)
        r = run_episode(Mission(_gap_world(), TimeBudget(10)), make_planner("SC-MP", ch), np.ones(1, bool), 10.0,
                        choices=ch)
        assert r.steps == 10 and r.intrusions == 1 and r.intrusion_rate == pytest.approx(0.1), ic


def test_intrusion_mean_episodes_versus_pooled():
    ch = Choices().with_settings({"intrusion_mean": "pooled"})
    assert ch.intrusion_mean == "pooled" and ch.changed() == {"intrusion_mean": "pooled"}
    assert ch.key() == ""  # summary-only: the episodes are the paper's
    one_line_error(lambda: Choices().with_settings({"intrusion_mean": "median"}), "choice intrusion_mean")
    # the summary: 1 intrusion in 4 moves and 0 in 12: the mean of the rates 0.125, pooled 1/16
    from scmp_sim.experiments.grid import summarise
    from scmp_sim.experiments.tables import intrusion_metric
    cond = {"lambda_o": 0.3, "lambda_p": 0.1, "t_b": 32, "delta": 0.125, "view_radius": 2.0,
            "exploration_rate": 0.3, "planner": "PP"}
    rows = [{**cond, "intrusions": 1, "steps": 4, "intrusion_rate": 0.25},
            {**cond, "intrusions": 0, "steps": 12, "intrusion_rate": 0.0}]
    (s,) = summarise(rows)
    assert s[intrusion_metric(Choices())] == pytest.approx(0.125)
    assert s[intrusion_metric(ch)] == pytest.approx(1 / 16)


def test_replanning_parsing_and_the_two_rates():
    ch = Choices().with_settings({"replanning": "attempts"})
    assert ch.replanning == "attempts" and ch.changed() == {"replanning": "attempts"} and ch.key() == ""
    one_line_error(lambda: Choices().with_settings({"replanning": "all"}), "choice replanning", "changed, attempts")
    from scmp_sim.experiments.tables import replanning_metric
    assert replanning_metric(Choices()) == "replanning_rate" and replanning_metric(ch) == "replan_attempt_rate"
    # the two rates differ where (8) keeps the waypoints: the late_detour=camera flight above searches
    # a segment at t = 2 and 3 (A seen from (1,2)) and never changes where it flies
    world = _corridor_world(h3=True)
    c = Choices(objective="per-step", late_detour="camera")
    r = run_episode(Mission(world, TimeBudget(6, 1 / 3, objective="per-step")), make_planner("SC-MP", c),
                    np.zeros(1, bool), 3.0, choices=c)
    assert r.steps == 6 and r.replanning_rate == 0.0 and r.replan_attempt_rate == pytest.approx(2 / 6)


# ---------------------------------------------------------------- property: the paper-code set


class _Recorder:
    """Passes start/step through to a planner and keeps the plan each step was given."""

    def __init__(self, planner):
        self.planner = planner
        self.name = planner.name
        self.given: dict[int, np.ndarray] = {}

    def start(self, mission, knowledge):
        return self.planner.start(mission, knowledge)

    def step(self, t, traj, knowledge):
        self.given[t] = traj.cells.copy()
        return self.planner.step(t, traj, knowledge)


def check_flight(name, r, rec, mission, truth, interior):
    """A flight under skip-capable choices: never an obstacle or a forbidden cell, status reached
    or infeasible, every move to a neighbour except PP's jumps (failed_segment=skip), each onto
    a cell of the plan it was flying (``rec``: a :class:`_Recorder`); intrusions as counted."""
    world = mission.world
    assert r.status in ("reached", "infeasible"), (name, r.status, r.detail)
    path = r.path
    assert len(path) == r.steps + 1 and tuple(path[0]) == world.start
    if r.status == "reached":
        assert tuple(path[-1]) == world.goal
    assert not world.obstacles[path[:, 0], path[:, 1], path[:, 2]].any(), name
    assert not truth.forbidden[path[1:, 0], path[1:, 1], path[1:, 2]].any(), name
    assert r.steps <= math.floor(mission.budget.t_plan + 1e-9) or r.status != "reached", name
    moves = np.abs(np.diff(path, axis=0)).sum(axis=1)
    jumps = 0
    for k in np.flatnonzero(moves != 1):
        assert name == "PP" and moves[k] > 1, (name, k)
        plan = rec.given[max(t for t in rec.given if t <= k)]  # the plan in force at move k
        assert tuple(plan[0]) == tuple(path[k])
        assert any(tuple(c) == tuple(path[k + 1]) for c in plan[1:]), (name, k)
        jumps += 1
    inside = truth.inside[path[1:, 0], path[1:, 1], path[1:, 2]].copy()
    if interior and r.status == "reached" and len(inside):
        inside[-1] = False
    assert r.intrusions == int(inside.sum())
    return jumps


def test_paper_code_choices_fly_safely_on_random_worlds():
    code = Choices().with_settings(parse_settings(PAPER_CODE))
    d = manhattan((0, 0, 0), (9, 9, 9))
    budget = code.time_budget(32, 0.125, d)
    assert (budget.t_b, round(budget.t_plan, 9)) == (36, 45)
    cap = math.floor(budget.t_plan + 1e-9)
    statuses, cut = set(), 0
    for seed in range(10):
        rng = np.random.default_rng(seed)
        draw = random_world(rng, (10, 10, 10), 0.3, 0.1, risk_classes=code.risk_classes(), max_moves=cap)
        world = draw.world
        assert [rc.h for rc in world.risk_classes] == [3.0, 2.0, 1.0]
        mission = Mission(world, budget)
        prior = prior_mask(rng, world.n_regions, 0.3)
        truth = GroundTruth(mission)
        for name in ("SC", "PP", "SC-MP"):
            rec = _Recorder(make_planner(name, code))
            r = run_episode(mission, rec, prior, 3.0, truth, record=True, choices=code)
            check_flight(name, r, rec, mission, truth, interior=True)
            statuses.add(r.status)
            cut += r.loops_cut
    assert "reached" in statuses
