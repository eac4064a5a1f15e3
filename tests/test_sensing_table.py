"""The detector's sensing table (scmp_sim/world/detector_table.py, scmp_sim/datagen/sensing_table.py)
and the ``camera-detector`` grid sensing model's draws (planner/sensing.py)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from planner.model import GridWorld, PlannerInputError, RegionViews
from planner.sensing import SENSING_MODELS, DetectorSensor, make_sensor
from scmp_sim.resources import DEFAULT_WEIGHTS
from scmp_sim.world.camera_sensing import views_from_triples
from scmp_sim.world.detector_table import (REGENERATE, SensingTable, SensingTableError, file_sha256, load_table,
                                           read_table, table_path, write_table)


def _table(sha: str = "0" * 64) -> SensingTable:
    nt = np.array([[0, 4, 10], [3, 20, 0]])
    nd = np.array([[0, 1, 7], [3, 15, 0]])
    return SensingTable(sha, (0.0, 10.0, math.inf), (0.0, 30.0, 60.0, 180.0), nt, nd,
                        {"nominal": 10, "privacy": 5}, {"nominal": 3, "privacy": 0}, 0.04, 0.5,
                        "scmp-sim perception sensing-table --frames 15", 1.5, {"nominal": 7, "privacy": 2},
                        ("a note",))


def test_table_round_trip(tmp_path):
    t = _table()
    p = write_table(t, tmp_path / "w.sensing.json")
    back = read_table(p)
    assert back.to_json() == t.to_json()
    assert np.array_equal(back.n_truth, t.n_truth) and np.array_equal(back.n_detected, t.n_detected)
    assert back.extent_bins_px[-1] == math.inf and back.unmatched == t.unmatched
    p_det = back.p_detect
    assert np.isnan(p_det[0, 0]) and p_det[0, 2] == pytest.approx(0.7) and p_det[1, 0] == 1.0
    assert back.false_alarm_rate("nominal") == pytest.approx(0.3) and back.false_alarm_rate("reduced") == 0.0
    # lookup: the bin's share, an empty bin its row's pooled share, outside the bins the nearest
    assert back.lookup(5.0, 45.0) == pytest.approx(0.25) and back.lookup(5.0, 70.0) == pytest.approx(0.7)
    assert back.lookup(5.0, 10.0) == pytest.approx(8 / 14)
    assert back.lookup(500.0, 120.0) == pytest.approx(18 / 23)
    assert back.lookup(-1.0, -5.0) == pytest.approx(8 / 14)


def test_table_hash_check(tmp_path):
    w = tmp_path / "other.pt"
    w.write_bytes(b"not the shipped weights")
    write_table(_table(), table_path(w))
    with pytest.raises(SensingTableError) as e:
        load_table(w)
    msg = str(e.value)
    assert "\n" not in msg and REGENERATE in msg and "other weights" in msg
    write_table(_table(file_sha256(w)), table_path(w))
    assert load_table(w).weights_sha256 == file_sha256(w)
    # no table, or a foreign file: one line naming the command
    with pytest.raises(SensingTableError) as e:
        load_table(w, tmp_path / "missing.json")
    assert "\n" not in str(e.value) and REGENERATE in str(e.value)
    (tmp_path / "bad.json").write_text(json.dumps({"format": "x"}))
    with pytest.raises(SensingTableError):
        read_table(tmp_path / "bad.json")


def test_shipped_table_matches_the_shipped_weights():
    t = load_table(DEFAULT_WEIGHTS)
    assert t.n_truth.sum() > 0 and set(t.frames) >= {"nominal", "reduced", "privacy"}
    assert t.false_alarm_rate("privacy") == 0.0   # no ground in view: the perception drops every box


def test_tiny_calibration_run(tmp_path):
    from scmp_sim.datagen.sensing_table import measure   # pybullet, torch: heavy

    t = measure("synthetic-50", 3, progress=False)
    assert t.weights_sha256 == file_sha256(DEFAULT_WEIGHTS)
    assert sum(t.frames.values()) == 3 and len(t.frames) == 3
    assert np.all(t.n_detected <= t.n_truth)
    back = read_table(write_table(t, tmp_path / "t.json"))
    assert back.to_json() == t.to_json()


# --- the draws --------------------------------------------------------------------------------

def _world(p: float, fa: float) -> GridWorld:
    """A 6 x 6 x 2 world: two regions (in building cells) found from cell (2, 2, 1) in mode 0 with
    probability p; mode 1 finds nothing; false alarms at ``fa`` per frame in mode 0."""
    obs = np.zeros((6, 6, 2), dtype=bool)
    obs[1, 1, 0] = obs[3, 3, 0] = obs[2, 3, 0] = True
    centres = np.array([[1, 1, 0], [3, 3, 0]])
    flat = int(np.ravel_multi_index((2, 2, 1), obs.shape))
    v = views_from_triples(("nominal", "privacy"), obs.shape, 2, np.array([[0, flat, 0], [0, flat, 1]]))
    v = v.with_rates(np.full(len(v.regions), p), [fa, 0.0])
    return GridWorld(obs, centres, np.zeros(2, dtype=np.int64), (0, 0, 1), (5, 5, 1), views=v)


def test_draws_are_seeded():
    w = _world(0.5, 0.7)
    a, b, c = DetectorSensor(w, 3.0, seed=4), DetectorSensor(w, 3.0, seed=4), DetectorSensor(w, 3.0, seed=5)
    ra = [a.sense((2, 2, 1), 0).tolist() for _ in range(200)]
    assert ra == [b.sense((2, 2, 1), 0).tolist() for _ in range(200)]
    assert ra != [c.sense((2, 2, 1), 0).tolist() for _ in range(200)]
    assert make_sensor(w, 3.0, "camera-detector", seed=4).sense((2, 2, 1), 0).tolist() == ra[0]


def test_detection_frequency_matches_the_probability():
    p, n = 0.3, 4000
    s = DetectorSensor(_world(p, 0.0), 3.0, seed=1)
    hits = np.zeros(2)
    for _ in range(n):
        got = s.sense((2, 2, 1), 0)
        hits[got] += 1
        assert len(s.last_false_alarms) == 0
    bound = 5 * math.sqrt(p * (1 - p) / n)                 # 5 sigma of the binomial share
    assert np.all(np.abs(hits / n - p) < bound)
    assert s.sense((2, 2, 1), 1).size == 0                 # mode 1 lists nothing
    assert DetectorSensor(_world(1.0, 0.0), 3.0).sense((2, 2, 1), 0).tolist() == [0, 1]
    assert DetectorSensor(_world(0.0, 0.0), 3.0).sense((2, 2, 1), 0).size == 0


def test_false_alarms_at_the_table_rate():
    lam, n = 0.4, 4000
    s = DetectorSensor(_world(0.5, lam), 3.0, seed=2)
    frames_with = 0
    for _ in range(n):
        s.sense((2, 2, 1), 0)
        if len(s.last_false_alarms):
            frames_with += 1
            # snapped to the nearest building cell below that holds no true region
            assert s.last_false_alarms.tolist() == [[2, 3, 0]]
    rate = s.false_alarm_count / n
    assert abs(rate - lam) < 5 * math.sqrt(lam / n)        # Poisson: variance lam per frame
    q = 1 - math.exp(-lam)
    assert abs(frames_with / n - q) < 5 * math.sqrt(q * (1 - q) / n)
    for _ in range(50):                                    # mode 1's rate is 0
        s.sense((2, 2, 1), 1)
        assert len(s.last_false_alarms) == 0


def test_episode_adds_false_alarms_as_believed_regions():
    from planner.episode import GroundTruth, run_episode
    from planner.model import CameraConfig, CameraMode, TimeBudget
    from planner.online import PLANNERS, Mission

    w = _world(1.0, 5.0)
    cam = CameraConfig((CameraMode("nominal", 0.5), CameraMode("privacy", 1.0)))
    mission = Mission(w, TimeBudget(40.0, 0.125, 1.0), cam, sensing="camera-detector")
    truth = GroundTruth(mission)
    prior = np.zeros(2, dtype=bool)
    r1 = run_episode(mission, PLANNERS["PP"](), prior, 3.0, truth, record=True, seed=3)
    r2 = run_episode(mission, PLANNERS["PP"](), prior, 3.0, truth, record=True, seed=3)
    assert r1.status == r2.status and np.array_equal(r1.path, r2.path) and r1.false_alarms == r2.false_alarms
    # the risk is scored on the truth only: the same as an episode that senses alike without false alarms
    assert r1.regions_known <= 2


def test_needs_rates():
    w = _world(0.5, 0.1)
    bare = GridWorld(w.obstacles, w.region_centres, w.region_classes, w.start, w.goal,
                     views=RegionViews(w.views.modes, w.views.shape, 2, w.views.ptr, w.views.regions))
    with pytest.raises(PlannerInputError) as e:
        DetectorSensor(bare, 3.0)
    assert "\n" not in str(e.value)
    traits = SENSING_MODELS["camera-detector"].capabilities
    assert traits.draws and traits.false_alarms and traits.needs_views and traits.uses_camera_mode
    with pytest.raises(PlannerInputError):
        w.views.with_rates(np.full(len(w.views.regions), 1.5), [0.0, 0.0])
    sub = w.views.subset(np.array([False, True]))
    assert sub.prob is not None and len(sub.prob) == len(sub.regions) == 1 and sub.false_alarms is not None


def test_sensing_table_command_bad_input_is_one_line(tmp_path):
    from cli_helpers import run

    r = run("perception", "sensing-table", "--frames", "0")
    assert r.returncode == 2 and "--frames must be >= 1" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    r = run("perception", "sensing-table", "--weights", str(tmp_path / "none.pt"))
    assert r.returncode == 2 and "no such file" in r.stderr and len(r.stderr.strip().splitlines()) == 1


def test_the_shipped_table_is_refused_for_changed_weights(tmp_path):
    """The shipped table beside weights one byte longer than the shipped file: one line naming
    the regenerating command (the loader the scenario uses for camera-detector)."""
    w = tmp_path / "buildings.pt"
    w.write_bytes(DEFAULT_WEIGHTS.read_bytes() + b"\0")
    table = read_table(table_path(DEFAULT_WEIGHTS))
    write_table(table, table_path(w))
    with pytest.raises(SensingTableError) as e:
        load_table(w)
    assert "\n" not in str(e.value) and REGENERATE in str(e.value)
