"""Bad planner input fails early with a one-line PlannerInputError naming the problem."""

from __future__ import annotations

import math

import numpy as np
import pytest

from planner.generate import prior_mask, random_world
from planner.model import (CameraConfig, CameraMode, GridWorld, PlannerInputError, RiskClass, TimeBudget,
                           nearest_free_cell, risk_classes_from_mapping)
from planner.online import Knowledge, Mission, make_planner, reference_plan


def _raises(match, fn, *args, **kwargs):
    with pytest.raises(PlannerInputError, match=match) as ei:
        fn(*args, **kwargs)
    msg = str(ei.value)
    assert msg and "\n" not in msg, "message must be one line"
    return msg


def _world(**kw):
    args = dict(obstacles=np.zeros((4, 4, 4), bool), region_centres=np.zeros((0, 3)),
                region_classes=np.zeros(0, int), start=(0, 0, 0), goal=(3, 3, 3))
    args.update(kw)
    return GridWorld(**args)


def test_error_is_a_value_error():
    assert issubclass(PlannerInputError, ValueError)


@pytest.mark.parametrize("which, cell", [("start", (0, 0, 0)), ("goal", (3, 3, 3))])
def test_endpoint_inside_obstacle(which, cell):
    obs = np.zeros((4, 4, 4), bool)
    obs[cell] = True
    world = _world(obstacles=obs)
    msg = _raises(which, Mission, world, TimeBudget(9))
    assert "obstacle" in msg and str(cell) in msg


def test_blocked_endpoint_names_the_nearest_free_cell():
    obs = np.zeros((4, 4, 2), bool)
    obs[0:2, 0:2, 0] = True                        # start (0, 0, 0) in a 2x2 block on layer 0
    msg = _raises("start", Mission, _world(obstacles=obs, goal=(3, 3, 1)), TimeBudget(12))
    assert msg == "world: start (0, 0, 0) is inside an obstacle; nearest free cell (0, 2, 0) on the same layer"
    obs[:, :, 0] = True                            # the whole layer: the nearest free cell is above
    assert nearest_free_cell(obs, (1, 1, 0)) == (1, 1, 1)
    assert "nearest free cell (0, 0, 1) on layer 1 (layer 0 has none)" in _raises(
        "start", Mission, _world(obstacles=obs, goal=(3, 3, 1)), TimeBudget(12))
    assert nearest_free_cell(np.ones((2, 2, 2), bool), (0, 0, 0)) is None
    assert nearest_free_cell(obs, (2, 3, 1)) == (2, 3, 1)     # a free cell is its own nearest


def test_describe_only_mission_is_built_but_not_planned():
    obs = np.zeros((4, 4, 4), bool)
    obs[0, 0, 0] = True
    world = _world(obstacles=obs)
    [b] = world.blocked_endpoints()
    assert (b.what, b.cell, b.nearest_free) == ("start", (0, 0, 0), (0, 1, 0))
    assert b.message("grid.start").endswith("set grid.start = [0, 1, 0]")
    m = Mission(world, TimeBudget(9), describe_only=True)       # e.g. for `scmp-sim world info`
    with pytest.raises(PlannerInputError, match=r"start \(0, 0, 0\) is inside an obstacle"):
        reference_plan(m, Knowledge(world, m.camera))


def test_endpoint_outside_grid_or_malformed():
    assert "outside" in _raises("start", _world, start=(4, 0, 0))
    assert "outside" in _raises("goal", _world, goal=(0, -1, 0))
    _raises("start must be three integers", _world, start=(0.5, 0, 0))
    _raises("goal must be three integers", _world, goal=(1, 2))
    _raises("start must be three integers", _world, start="abc")


def test_world_regions_malformed():
    _raises("3D grid", _world, obstacles=np.zeros((4, 4), bool))
    _raises("3D grid", _world, obstacles=np.zeros((4, 0, 4), bool))
    _raises("outside the grid", _world, region_centres=[[4, 0, 0]], region_classes=[0])
    _raises("integer cells", _world, region_centres=[[1.5, 0, 0]], region_classes=[0])
    _raises("integer cells", _world, region_centres=[[np.nan, 0, 0]], region_classes=[0])
    _raises("2 region centres but 1 region classes", _world,
            region_centres=[[1, 1, 1], [2, 2, 2]], region_classes=[0])
    _raises("class index", _world, region_centres=[[1, 1, 1]], region_classes=[3])
    _raises("class index", _world, region_centres=[[1, 1, 1]], region_classes=[-1])
    _raises("no risk classes", _world, region_centres=[[1, 1, 1]], region_classes=[0], risk_classes=())


@pytest.mark.parametrize("kw, match", [
    (dict(h=8.0, r_low=-0.5, r_high=2.0), "radii must be >= 0"),
    (dict(h=8.0, r_low=0.5, r_high=-1.0), "radii must be >= 0"),
    (dict(h=8.0, r_low=2.0, r_high=1.0), r"r_high \(1.0\) must be >= r_low \(2.0\)"),
    (dict(h=-1.0, r_low=0.5, r_high=2.0), "impact h must be >= 0"),
    (dict(h=math.nan, r_low=0.5, r_high=2.0), "h must be a finite number"),
    (dict(h=8.0, r_low=math.inf, r_high=math.inf), "r_low must be a finite number"),
    (dict(h=8.0, r_low=0.5, r_high=math.nan), "r_high must be a finite number"),
    (dict(h="8", r_low=0.5, r_high=2.0), "h must be a finite number"),
])
def test_risk_class_bad(kw, match):
    msg = _raises(match, RiskClass, "sparse", **kw)
    assert "'sparse'" in msg


def test_risk_class_table_from_mapping_bad():
    _raises("missing field 'r_high'", risk_classes_from_mapping, {"a": {"h": 1, "r_low": 0.5}})
    _raises("must be numbers", risk_classes_from_mapping, {"a": {"h": "x", "r_low": 0.5, "r_high": 1}})
    _raises("r_high", risk_classes_from_mapping, {"a": {"h": 1, "r_low": 2, "r_high": 1}})
    ok = risk_classes_from_mapping({"a": {"h": 1, "r_low": 0.5, "r_high": 1}})
    assert ok == (RiskClass("a", 1.0, 0.5, 1.0),)


@pytest.mark.parametrize("ws", [math.nan, 0.0, 0, -0.5, 1.0000001, 2.0, math.inf, "0.5", None])
def test_camera_mode_bad_ws(ws):
    msg = _raises(r"ws must be in \(0, 1\]", CameraMode, "m", ws)
    assert "'m'" in msg


def test_camera_mode_good_ws_boundaries():
    assert CameraMode("a", 1.0).ws == 1.0
    assert CameraMode("b", 1e-9).ws == 1e-9


def test_camera_config_bad():
    _raises("at least one camera mode", CameraConfig, ())
    _raises("nominal index 2 out of range", CameraConfig, (CameraMode("a", 0.5), CameraMode("b", 1.0)), 2)
    _raises("nominal index -1 out of range", CameraConfig, (CameraMode("a", 0.5),), -1)
    _raises("duplicate mode names", CameraConfig, (CameraMode("a", 0.5), CameraMode("a", 1.0)))


@pytest.mark.parametrize("kw, match", [
    (dict(t_b=32, eta=0.5), "eta must be >= 1"),
    (dict(t_b=32, eta=0.999), "eta must be >= 1"),
    (dict(t_b=-1), "T_b must be >= 0"),
    (dict(t_b=32, delta=-0.1), "delta must be >= 0"),
    (dict(t_b=math.nan), "t_b must be a finite number"),
    (dict(t_b=math.inf), "t_b must be a finite number"),
    (dict(t_b=32, eta=math.nan), "eta must be a finite number"),
    (dict(t_b=32, delta=math.inf), "delta must be a finite number"),
    (dict(t_b="32"), "t_b must be a finite number"),
])
def test_time_budget_bad(kw, match):
    _raises(match, TimeBudget, **kw)


def test_time_budget_boundaries_accepted():
    assert TimeBudget(0).t_plan == 0.0
    assert TimeBudget(32, 0.0, 1.0).t_plan == 32.0


@pytest.mark.parametrize("lo, lp, match", [
    (-0.1, 0.1, "obstacle density must be in"),
    (1.5, 0.1, "obstacle density must be in"),
    (math.nan, 0.1, "obstacle density must be in"),
    (0.1, -0.01, "private density must be in"),
    (0.1, 1.01, "private density must be in"),
    (0.1, math.nan, "private density must be in"),
    (0.6, 0.4, "must be < 1"),
    (0.9, 0.2, "must be < 1"),
])
def test_random_world_bad_densities(lo, lp, match):
    _raises(match, random_world, np.random.default_rng(0), (5, 5, 5), lo, lp)


def test_random_world_densities_leave_no_free_cells():
    # 3x1x1: one cell besides start and goal, but round(1.5) + round(1.2) = 3 voxels requested
    _raises("no free cells", random_world, np.random.default_rng(0), (3, 1, 1), 0.5, 0.4)


def test_random_world_unreachable_after_max_draws():
    msg = _raises("no world with the goal reachable in 3 moves", random_world,
                  np.random.default_rng(0), (5, 5, 5), 0.1, 0.05, max_moves=3, max_draws=5)
    assert "5 draws" in msg


@pytest.mark.parametrize("which", ["start", "goal"])
def test_random_world_endpoint_outside_grid(which):
    """An endpoint outside the grid is bad planner input like any other: a PlannerInputError
    naming the endpoint, not numpy's bare ValueError from index arithmetic."""
    kw = {which: (5, 0, 0)}
    msg = _raises(which, random_world, np.random.default_rng(0), (5, 5, 5), 0.1, 0.05, **kw)
    assert "outside" in msg


@pytest.mark.parametrize("er", [-0.1, 1.1, math.nan, math.inf])
def test_prior_mask_bad_exploration_rate(er):
    _raises("exploration rate ER must be in", prior_mask, np.random.default_rng(0), 10, er)


def test_prior_mask_boundaries():
    rng = np.random.default_rng(0)
    assert prior_mask(rng, 10, 0.0).sum() == 0
    assert prior_mask(rng, 10, 1.0).sum() == 10
    assert prior_mask(rng, 10, 0.3).sum() == 3


# "SCMP" was refused here before the planner registry: it is the alias scmp in capitals, which
# every command accepts since (issue 23: one name set for planners in every command)
@pytest.mark.parametrize("name", ["", "SC_MP", "astar", "EXACT_NOCAM", "sc mp"])
def test_unknown_planner_name(name):
    msg = _raises("unknown planner", make_planner, name)
    assert repr(name) in msg
    for known in ("SC-MP", "PP", "SC", "EXACT", "EXACT-NOCAM"):
        assert known in msg
