"""``scmp-sim experiment city``: real cities under the camera risk model, measured in DORI seconds.

A hand-made 16x16x3 town (five boxes: four houses and a tall obstacle, flown on layer 1) keeps the
command fast; the seconds-at-level rule is checked on a hand-made level field against a hand
count; the paper's table1 must not move (its figures are pinned below, from before the city
experiment existed)."""

from __future__ import annotations

import csv
import json
import math
import subprocess
from pathlib import Path

import numpy as np
import pytest

from cli_helpers import run as run_cli
from planner.model import manhattan
from scmp_sim.experiments.city import blocked_mask, draw_pairs, r_low_cells, seconds_at_levels
from scmp_sim.experiments.conditions import table1_conditions
from scmp_sim.experiments.tasks import grid_tasks, run_grid_task
from scmp_sim.world.scenario import load_scenario

PLANNERS = ("SC", "PP", "SC-MP", "EXACT")
LEVELS = ("detect", "observe", "recognise", "identify")

TOWN = """
name = "tiny-town"
description = "a 16x16x3 hand-made town for the city experiment's tests"
[source]
kind = "boxes"
[[source.boxes]]
min = [30.0, 30.0]
max = [45.0, 42.0]
height = 8.0
class = "sparse"
[[source.boxes]]
min = [90.0, 60.0]
max = [104.0, 75.0]
height = 7.0
class = "medium"
[[source.boxes]]
min = [60.0, 110.0]
max = [72.0, 124.0]
height = 9.0
class = "sparse"
[[source.boxes]]
min = [120.0, 120.0]
max = [135.0, 134.0]
height = 12.0
class = "dense"
[[source.boxes]]
min = [70.0, 20.0]
max = [90.0, 40.0]
height = 25.0
class = "obstacle"
[grid]
cell_size = 10.0
shape = [16, 16, 3]
origin = [0.0, 0.0]
start = [0, 0, 1]
goal = [15, 15, 1]
[mission]
view_radius = 3
exploration_rate = 0.5
"""


def run(*args: str) -> subprocess.CompletedProcess:
    return run_cli(*args, timeout=300)


@pytest.fixture(scope="module")
def town(tmp_path_factory) -> Path:
    p = tmp_path_factory.mktemp("town") / "tiny-town.toml"
    p.write_text(TOWN)
    return p


@pytest.fixture(scope="module")
def city_runs(town, tmp_path_factory):
    """The command under both risk models, 3 runs each: (camera out, sphere out, camera stdout)."""
    base = tmp_path_factory.mktemp("city")
    outs = {}
    for rm in ("camera", "sphere"):
        out = base / rm
        r = run("experiment", "city", "--worlds", str(town), "--runs", "3", "--jobs", "1", "--no-progress",
                "--risk-model", rm, "--out", str(out))
        assert r.returncode == 0, r.stderr
        outs[rm] = (out, r.stdout)
    return outs


def test_seconds_at_levels_on_a_hand_made_path():
    # 2 modes on a 3x2x1 grid; L = 4 levels (-1: nothing seen)
    levels = np.full((2, 3, 2, 1), -1, dtype=np.int8)
    levels[0, 0, 0, 0] = 3      # the start cell: not a flown step, must not count
    levels[0, 1, 0, 0] = 1
    levels[0, 1, 1, 0] = 0
    levels[1, 1, 1, 0] = 3      # the same cell in mode 1
    levels[0, 2, 1, 0] = 2
    cells = np.array([(0, 0, 0), (1, 0, 0), (1, 1, 0), (2, 1, 0), (2, 0, 0)])
    modes = np.array([0, 0, 1, 0, 0])
    # flown: (1,0) m0 -> 1, (1,1) m1 -> 3, (2,1) m0 -> 2, (2,0) m0 -> -1
    # counts at >= level: L0 3, L1 3, L2 2, L3 1; 2 s a step
    got = seconds_at_levels(levels, cells, modes, 2.0, 4)
    assert got.tolist() == [6.0, 6.0, 4.0, 2.0]
    # the mode matters: the same cells all in mode 0 see (1,1) at level 0 only
    got0 = seconds_at_levels(levels, cells, np.zeros(5, dtype=int), 2.0, 4)
    assert got0.tolist() == [6.0, 4.0, 2.0, 0.0]
    assert seconds_at_levels(levels, cells[:1], modes[:1], 2.0, 4).tolist() == [0.0] * 4


def test_pairs_are_free_far_apart_on_the_flight_layer_and_seeded(town):
    sc = load_scenario(town, risk_model="camera")
    pairs = draw_pairs(sc, 0, 6)
    w = sc.mission.world
    assert (pairs[0].start, pairs[0].goal) == (w.start, w.goal)
    assert pairs[0].t_b == pytest.approx(sc.mission.budget.t_b)
    blocked = blocked_mask(w, r_low_cells(sc))
    min_d = math.ceil(0.5 * math.hypot(15, 15))
    for p in pairs[1:]:
        assert p.start[2] == p.goal[2] == 1
        assert not blocked[p.start] and not blocked[p.goal]
        assert manhattan(p.start, p.goal) >= min_d
        # the world's slack kept: T_b scales with the pair's Manhattan distance
        assert p.t_b == pytest.approx(sc.mission.budget.t_b * manhattan(p.start, p.goal) / manhattan(w.start, w.goal))
    assert len({(p.start, p.goal) for p in pairs}) >= 4
    assert draw_pairs(sc, 0, 6) == pairs                  # seeded
    assert draw_pairs(sc, 0, 3) == pairs[:3]              # pair i depends on i, not on --runs
    assert draw_pairs(sc, 1, 6)[1:] != pairs[1:]
    # the sphere model draws the very same pairs (both models fly the same missions)
    assert draw_pairs(load_scenario(town, risk_model="sphere"), 0, 6) == pairs
    # --layer: the world's own columns and every drawn pair on that layer
    up = draw_pairs(sc, 0, 4, layer=2)
    assert (up[0].start, up[0].goal) == ((0, 0, 2), (15, 15, 2))
    assert all(p.start[2] == p.goal[2] == 2 for p in up)


def test_sim_flies_a_pair_with_yolo_and_measures_its_frames(town, tmp_path):
    out = tmp_path / "sim"
    r = run("experiment", "city", "--worlds", str(town), "--runs", "1", "--sim", "1", "--planners", "SC",
            "--jobs", "1", "--no-progress", "--out", str(out))
    assert r.returncode == 0, r.stderr
    assert "SIL path, modelled" in r.stdout and "measured" in r.stdout
    recs = [json.loads(x) for x in (out / "results.jsonl").read_text().splitlines()]
    sims = [x for x in recs if x.get("mode") == "sim"]
    assert {x["planner"] for x in sims} == {"SC-MP", "PP"} and all(x["perception"] == "yolo" for x in sims)
    for x in sims:
        assert x["steps"] > 0 and x["exposure_frames"] >= x["steps"]
        model = [x[f"seconds_model_{lv}"] for lv in LEVELS]
        measured = [x[f"seconds_measured_{lv}"] for lv in LEVELS]
        assert all(math.isfinite(v) for v in model + measured)
        assert all(a >= b for a, b in zip(measured, measured[1:]))
        # on the same flown path the frames see a private area about as long as the model says (a
        # SIL cell takes longer than the model's step, a frame counts until the next one)
        assert (model[0] > 0) == (measured[0] > 0)
        assert 0.5 * model[0] <= measured[0] <= 2.0 * model[0] + 2.0 * x["step_seconds"]


def test_city_command_end_to_end(city_runs):
    out, stdout = city_runs["camera"]
    assert "tiny-town, camera model" in stdout
    header = next(line for line in stdout.splitlines() if line.startswith("planner"))
    for lv in LEVELS:
        assert f"{lv} s" in header
    for p in PLANNERS:
        assert any(line.split()[0] == p for line in stdout.splitlines() if line.strip())
    rows = list(csv.DictReader(open(out / "episodes.csv")))
    assert len(rows) == 3 * len(PLANNERS) and {r["planner"] for r in rows} == set(PLANNERS)
    assert {r["pair"] for r in rows} == {"0", "1", "2"}
    for r in rows:
        s = [float(r[f"seconds_{lv}"]) for lv in LEVELS]
        assert all(a >= b for a, b in zip(s, s[1:]))                     # cumulative: finer levels are rarer
        assert s[0] <= float(r["completion_s"]) + 1e-9
        assert float(r["completion_s"]) == pytest.approx(int(r["steps"]) * float(r["step_seconds"]))
    summary = json.loads((out / "summary.json").read_text())
    assert summary["meta"]["risk_model"] == "camera" and summary["meta"]["runs"] == 3
    for s in summary["summary"]:
        assert s["levels"] == list(LEVELS) and s["n"] == 3
        for lv in LEVELS:
            assert math.isfinite(s[f"seconds_{lv}"])
    # PP keeps the camera nominal; SC-MP and SC reconfigure somewhere on these pairs
    by = {s["planner"]: s for s in summary["summary"]}
    assert by["PP"]["reconfiguration_rate"] == 0.0
    assert by["SC"]["reconfiguration_rate"] > 0.0
    # resuming: a rerun runs nothing and prints the same table
    r = run("experiment", "city", "--worlds", summary["meta"]["worlds"][0]["world"], "--runs", "3", "--jobs", "1",
            "--no-progress", "--out", str(out))
    assert r.returncode == 0 and "0 of 3 tasks run now" in r.stdout
    assert r.stdout.split("\n\n")[1] == stdout.split("\n\n")[1]


def test_sphere_and_camera_models_differ_on_the_same_pairs(city_runs):
    cam = list(csv.DictReader(open(city_runs["camera"][0] / "episodes.csv")))
    sph = list(csv.DictReader(open(city_runs["sphere"][0] / "episodes.csv")))
    assert [(r["pair"], r["start"], r["goal"], r["planner"]) for r in cam] == \
        [(r["pair"], r["start"], r["goal"], r["planner"]) for r in sph]
    assert {r["risk_model"] for r in cam} == {"camera"} and {r["risk_model"] for r in sph} == {"sphere"}
    assert [r["risk"] for r in cam] != [r["risk"] for r in sph]
    assert [r["seconds_detect"] for r in cam] != [r["seconds_detect"] for r in sph]
    assert "tiny-town, sphere model" in city_runs["sphere"][1]


def test_table1_is_unchanged_and_refuses_the_camera_model(tmp_path):
    # the paper's Table I episodes (3 worlds per group, seed 0, all four planners): the figures of
    # the sphere model as they were before the city experiment and --risk-model existed
    tasks = grid_tasks(table1_conditions(), 3, 0, PLANNERS)
    rows = [r for t in tasks for r in run_grid_task(t.params)]
    assert len(rows) == 72
    assert sum(r["risk"] for r in rows) == pytest.approx(6641.473924, abs=1e-5)
    assert sum(r["intrusion_rate"] for r in rows) == pytest.approx(46.514079, abs=1e-5)
    assert sum(r["steps"] for r in rows) == 2272
    r = run("experiment", "table1", "--risk-model", "camera", "--runs", "1", "--out", str(tmp_path))
    assert r.returncode == 2 and "needs a city" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    r = run("experiment", "table1", "--sim", "2", "--out", str(tmp_path))
    assert r.returncode == 2 and "--sim K is for experiment city" in r.stderr
    r = run("experiment", "city", "--worlds", "grid_detour", "--out", str(tmp_path), "--risk-model", "sphere")
    assert r.returncode == 2 and "no city" in r.stderr and len(r.stderr.strip().splitlines()) == 1
