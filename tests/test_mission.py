"""The SIL mission loop (scmp_sim/mission/loop.py) with real components: the PyBullet SimVehicle, the
shipped YOLO detector with localisation and fusion, the oracle, the planners."""

from __future__ import annotations

import json

import numpy as np
import pytest

from perception.api import RegionUpdate
from planner.episode import GroundTruth, run_episode
from planner.online import make_planner

from scmp_sim.mission.belief import Belief
from scmp_sim.mission.config import MissionConfig, MissionError
from scmp_sim.mission.events import EventBus
from scmp_sim.mission.loop import run_mission
from scmp_sim.outputs.flightlog import FlightLog, read_log
from scmp_sim.outputs.report import write_summary
from scmp_sim.sensing.factory import make_perception
from scmp_sim.sensing.oracle import OraclePerception
from scmp_sim.sim.vehicle import sim_vehicle_for
from scmp_sim.world.defaults import load_world
from scmp_sim.world.scenario import load_scenario


def fly(sc, perception, planner, tmp_path, cache, **kw):
    bus = EventBus()
    log = FlightLog(tmp_path / "flight_log.jsonl")
    bus.subscribe(log)
    v = sim_vehicle_for(sc, cache_dir=cache)
    try:
        res = run_mission(sc, v, perception, planner, bus, perception_name=kw.pop("name", ""), **kw)
    finally:
        bus.close()
        v.close()
    write_summary(tmp_path, res.summary)
    return res, read_log(tmp_path / "flight_log.jsonl")


def check_summary_matches_log(res, log, sc):
    """Everything summary.json says that the log can say too, recomputed from the log."""
    assert log.bad_lines == 0
    recs = log.records
    assert recs[0]["kind"] == "run_started" and recs[-1]["kind"] == "run_ended"
    s = json.loads(json.dumps(res.summary))
    assert recs[-1]["summary"] == s
    steps = log.of_kind("step")
    assert s["steps"] == len(steps) == len(res.cells) - 1
    assert [tuple(r["cell"]) for r in steps] == [tuple(c) for c in res.cells[1:]]
    assert s["pr"] == pytest.approx(sum(r["risk_step"] for r in steps))
    assert s["pr"] == pytest.approx(steps[-1]["risk_total"])
    truth = GroundTruth(sc.mission)
    fc = np.array([r["cell"] for r in steps])
    fm = np.array([r["mode_index"] for r in steps])
    assert s["pr"] == pytest.approx(float(truth.fields[fm, fc[:, 0], fc[:, 1], fc[:, 2]].sum()))
    inside = truth.inside[fc[:, 0], fc[:, 1], fc[:, 2]]
    assert [r["inside"] for r in steps] == inside.tolist()
    assert s["intrusion_rate"] == pytest.approx(inside.mean())
    assert s["exposure_rate"] == pytest.approx((inside & (fm == 0)).mean())
    assert s["reconfiguration_rate"] == pytest.approx((fm != 0).mean())
    assert s["reconfigurations"] == len(log.of_kind("camera_mode"))
    assert s["frames"] == len(log.of_kind("frame"))
    assert s["detections"] == sum(len(r["detections"]) for r in log.of_kind("frame"))
    plans = log.of_kind("plan")
    assert plans[0]["phase"] == "reference"
    assert s["replans"] <= len(plans) - 1
    assert s["crashed"] == any(r["event"] == "crash" for r in log.of_kind("vehicle"))
    assert steps[-1]["t"] - s["completion_time_s"] > 0
    poses = log.of_kind("pose")
    assert len(poses) >= 0.9 * s["sim_time_s"] * 5.0
    detected = {i for r in log.of_kind("map_update") for i in r["known_regions"] if i < s["regions"]}
    assert s["regions_detected_in_flight"] == len(detected)


def check_reached(res, sc):
    s = res.summary
    assert res.status == "goal", s["detail"]
    assert not s["crashed"]
    assert tuple(res.cells[-1]) == tuple(sc.mission.world.goal)
    assert s["steps"] <= sc.mission.budget.t_plan
    assert s["within_budget"]
    assert s["completion_time_s"] <= s["time_budget_s"] + s["time_allowance_s"]
    # consecutive cells are grid neighbours and none is a building
    d = np.abs(np.diff(res.cells, axis=0)).sum(axis=1)
    assert np.all(d == 1)
    obs = sc.mission.world.obstacles
    assert not obs[res.cells[:, 0], res.cells[:, 1], res.cells[:, 2]].any()


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return tmp_path_factory.mktemp("meshes")


@pytest.fixture(scope="module")
def random10():
    return load_scenario("random-10")


def test_yolo_sil_mission_on_random10_reaches_the_goal(random10, tmp_path, cache):
    sc = random10
    res, log = fly(sc, make_perception("yolo", sc), "scmp", tmp_path, cache, name="yolo")
    check_reached(res, sc)
    check_summary_matches_log(res, log, sc)
    assert res.summary["frames"] == res.summary["steps"]
    assert res.summary["detections"] > 0          # the detector sees the voxel city


def test_oracle_sil_mission_flies_the_grid_episode_exactly(random10, tmp_path, cache):
    """The oracle senses as the grid model does: the physical flight must fly the same cells with
    the same camera modes and accrue the same PR as planner.episode.run_episode."""
    sc = random10
    res, log = fly(sc, OraclePerception(sc), "scmp", tmp_path, cache, name="oracle")
    check_reached(res, sc)
    check_summary_matches_log(res, log, sc)
    grid = run_episode(sc.mission, make_planner("SC-MP"), sc.prior, sc.view_radius, record=True)
    assert grid.status == "reached"
    np.testing.assert_array_equal(res.cells, grid.path)
    np.testing.assert_array_equal(res.modes[1:], grid.modes[1:])
    assert res.summary["pr"] == pytest.approx(grid.risk)
    assert res.summary["intrusion_rate"] == pytest.approx(grid.intrusion_rate)
    assert res.summary["exposure_rate"] == pytest.approx(grid.exposure_rate)
    assert res.summary["reconfigurations"] > 0    # SC-MP reconfigures the camera on random-10 ...
    modes = log.of_kind("camera_mode")
    assert {m["mode"] for m in modes} == {"privacy", "nominal"}
    # ... physically: the gimbal pitch in the pose samples reaches both set-points
    pitches = np.degrees([p["gimbal_pitch"] for p in log.of_kind("pose")])
    assert pitches.min() < -89.0 and pitches.max() > 29.0
    phases = {p["phase"] for p in log.of_kind("plan")}
    assert "reference" in phases and phases & {"phase1", "phase2"}


@pytest.mark.slow
def test_yolo_sil_mission_on_a_synthetic_city(tmp_path, cache):
    sc = load_world(None, None)          # the embedded default of `scmp-sim run`
    res, log = fly(sc, make_perception("yolo", sc), "scmp", tmp_path, cache, name="yolo")
    check_reached(res, sc)
    check_summary_matches_log(res, log, sc)
    assert res.summary["regions_detected_in_flight"] > 0


def test_infeasible_reference_never_takes_off(tmp_path, cache):
    import tomllib

    from scmp_sim.world.scenario import resolve_world, scenario_from_dict

    doc = tomllib.loads(resolve_world("random-10").read_text())
    doc["mission"]["t_b"] = 10          # Manhattan distance 27: no path within T_plan
    sc = scenario_from_dict(doc, "random-10-tight", "test", None)
    res, log = fly(sc, OraclePerception(sc), "scmp", tmp_path, cache)
    assert res.status == "infeasible" and "no reference path" in res.detail
    assert res.summary["steps"] == 0 and not res.summary["crashed"]
    assert not log.of_kind("vehicle")    # no take-off event
    assert log.records[-1]["status"] == "infeasible"


def test_unknown_planner_is_one_line(random10, cache):
    v = sim_vehicle_for(random10, cache_dir=cache)
    try:
        with pytest.raises(MissionError, match="unknown planner 'astar'"):
            run_mission(random10, v, OraclePerception(random10), "astar")
        with pytest.raises(MissionError, match="exploration rate"):
            run_mission(random10, v, OraclePerception(random10), "pp", exploration_rate=1.5)
    finally:
        v.close()


def _update(cls, cell, cells, kind="private"):
    return RegionUpdate(1, cls, np.zeros(3), cell, cells, 0, 0.0, 0.9, kind)


def test_belief_maps_detections_onto_building_cells(random10):
    w = random10.mission.world
    prior = np.zeros(w.n_regions, dtype=bool)
    b = Belief(w, random10.mission.camera, prior)
    c0 = tuple(int(v) for v in w.region_centres[0])
    name0 = w.risk_classes[int(w.region_classes[0])].name
    # a detection covering a true region's cell, right class: that region becomes known
    new, extras, dropped, _ = b.apply([_update(name0, c0, (c0,))])
    assert new == [0] and extras == [] and dropped == 0
    assert b.knowledge.known[0]
    # the same cell seen as another class: an extra region of the belief, the truth untouched
    other = next(rc.name for rc in w.risk_classes if rc.name != name0)
    new, extras, dropped, _ = b.apply([_update(other, c0, (c0,))])
    assert len(extras) == 1 and extras[0][1] == c0 and extras[0][2] == other
    assert b.knowledge.world.n_regions == w.n_regions + 1 and b.knowledge.known[w.n_regions]
    assert b.knowledge.known[0]          # what was known stays known
    # a private detection on free cells far from any building is dropped (never forbids free cells)
    free = np.argwhere(~w.obstacles)
    far = None
    for c in free:
        i, j, k = (int(v) for v in c)
        box = w.obstacles[max(i - 1, 0):i + 2, max(j - 1, 0):j + 2, k]
        if not box.any():
            far = (i, j, k)
            break
    if far is not None:
        new, extras, dropped, _ = b.apply([_update("sparse", far, (far,))])
        assert dropped == 1 and new == [] and extras == []
    # obstacle-kind detections are logged, never applied
    cost_before = b.knowledge.cost_nominal().copy()
    f = tuple(int(v) for v in free[0])
    _, _, _, obst = b.apply([_update("commercial", f, (f,), kind="obstacle")])
    assert obst == [f]
    np.testing.assert_array_equal(b.knowledge.cost_nominal(), cost_before)


def test_decoupled_camera_keeps_the_gimbal_nominal(random10, tmp_path, cache):
    res, log = fly(random10, OraclePerception(random10), "sc", tmp_path, cache,
                   config=MissionConfig(couple_camera=False))
    assert res.status == "goal"
    assert res.summary["reconfigurations"] > 0 and not res.summary["camera_coupled"]
    # after the first second (the gimbal starts level and turns nominal during take-off)
    pitches = np.degrees([p["gimbal_pitch"] for p in log.of_kind("pose") if p["t"] > 1.0])
    assert np.all(np.abs(pitches + 90.0) < 1.0)
