"""The noise model (issue 25 point 2): the level against hand-computed values, the limit by time
of day, the stencils against a brute force over cells, the planner's combined objective (every
mode's field is risk + cost; the exact solver against a brute force over all paths), and the
outputs' per-house numbers."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import shapely
from shapely.geometry import box

from planner.exact import Window, phi, solve
from planner.model import MOVES, CameraConfig, CameraMode, GridWorld, RegionStencils, TimeBudget
from planner.online import Knowledge, full_window
from planner.risk import RiskMap, add_stencils, cost_field, true_fields

from scmp_sim import command_defaults
from scmp_sim.cli import main
from scmp_sim.vehicle.acoustics import NoiseParamError, NoiseParams, load_noise, noise_params_from
from scmp_sim.world.city import WorldDataError
from scmp_sim.world.noise import (NOISE_MODELS, default_noise_model, house_noise, level_at_nearest_yard, level_dba,
                                  noise_stencils, sight_factor)
from scmp_sim.world.private_areas import PrivateAreas
from scmp_sim.world.risk_model import RISK_MODELS
from scmp_sim.world.scenario import scenario_from_dict

#: The issue's and the notes' figures: L_WA 92 dB, free-field spherical spreading.
P92 = NoiseParams(source_lwa_db=92.0)

#: Two houses and a block of flats on 10 m cells (boxes, no data directory).
CITY = {
    "name": "noise-city",
    "source": {"kind": "boxes", "boxes": [
        {"min": [30.0, 30.0], "max": [42.0, 42.0], "height": 7.0, "class": "sparse"},
        {"min": [80.0, 25.0], "max": [92.0, 37.0], "height": 7.0, "class": "sparse"},
        {"min": [60.0, 80.0], "max": [78.0, 96.0], "height": 14.0, "class": "obstacle"}]},
    "grid": {"cell_size": 10.0, "shape": [12, 12, 6], "origin": [0.0, 0.0], "start": [0, 0, 1],
             "goal": [11, 11, 1]},
    "mission": {"view_radius": 3, "exploration_rate": 0.5, "seed": 1},
}


def _city(doc=None, **kw):
    return scenario_from_dict(doc or CITY, "noise-city", "<noise test city>", None, **kw)


# ----------------------------------------------------------------------------- the physics

def test_level_against_hand_computed_values():
    # 92 - 11 - 20 lg d: 67.0 at 5 m, 55.0 at 20 m, 50.1 at 35 m (the figures)
    assert level_dba(5.0, P92) == pytest.approx(67.02, abs=0.01)
    assert level_dba(20.0, P92) == pytest.approx(54.98, abs=0.01)
    assert level_dba(35.0, P92) == pytest.approx(50.12, abs=0.01)
    assert level_dba(1.0, P92) == pytest.approx(81.0)
    # each doubling of the distance takes 6.02 dB; the floor holds below min_distance_m
    assert level_dba(10.0, P92) - level_dba(20.0, P92) == pytest.approx(20 * math.log10(2))
    assert level_dba(0.0, P92) == level_dba(P92.min_distance_m, P92)
    # a hard ground adds its term
    assert level_dba(20.0, dataclasses.replace(P92, ground_reflection_db=3.0)) == pytest.approx(57.98, abs=0.01)
    # the shipped cap: 81 + 18.5 lg(3.6 kg / 0.9 kg) = 92.1 dB (EU 2019/945 class C2)
    assert load_noise().source_lwa_db == pytest.approx(81 + 18.5 * math.log10(3600 / 900), abs=0.05)


def test_limit_by_time_of_day():
    p = load_noise()
    assert p.limit_dba("day") == 55.0 and p.limit_dba("night") == 50.0        # Portland City Code 18.10.010
    assert p.rated_limit_dba("day") == 50.0 and p.rated_limit_dba("NIGHT") == 45.0   # 5 dB less for tonal sound
    # free beyond 10^((92 - 11 - 50) / 20) = 35.5 m by day, 63.1 m at night (92 dB)
    assert P92.free_distance_m("day") == pytest.approx(35.48, abs=0.01)
    assert P92.free_distance_m("night") == pytest.approx(63.10, abs=0.01)
    with pytest.raises(NoiseParamError, match="time_of_day 'dusk' is not one of day, night"):
        p.limit_dba("dusk")
    # the world's [mission] time_of_day picks it; --time-of-day overrides it
    night = {**CITY, "mission": {**CITY["mission"], "time_of_day": "night"}}
    assert _city(night, noise_model="spherical").noise_build.limit_dba == 50.0
    assert _city(night, noise_model="spherical", time_of_day="day").noise_build.limit_dba == 55.0
    assert _city(noise_model="spherical").time_of_day == "day"
    with pytest.raises(WorldDataError, match="mission.time_of_day 'noon' is not one of day, night"):
        _city({**CITY, "mission": {"time_of_day": "noon"}})


def test_sight_weight_falls_with_height():
    assert sight_factor(np.array([0.0, 25.0, 50.0, 75.0, 90.0]), P92).tolist() == [1.0, 1.0, 0.5, 0.0, 0.0]


def test_bad_noise_values_name_the_value_and_the_rule():
    with pytest.raises(NoiseParamError) as e:
        noise_params_from({"sight_full_m": 80.0}, "p.toml")
    assert str(e.value) == "p.toml: [noise] sight_full_m = 80 breaks the rule: must be below sight_zero_m (75 m)"
    with pytest.raises(NoiseParamError, match=r"\[noise\] receiver_height_m = -1 breaks the rule: must be >= 0"):
        noise_params_from({"receiver_height_m": -1.0}, "p.toml")


# ----------------------------------------------------------------------------- the stencils

def _slant(gmap, poly, rh):
    """Per cell (X, Y, Z): the slant distance (m) from its centre to ``poly`` at height ``rh``."""
    X, Y, Z = gmap.shape
    cs = gmap.spec.cell_size
    e0, n0 = gmap.spec.origin
    ii, jj = np.meshgrid(np.arange(X), np.arange(Y), indexing="ij")
    dh = shapely.distance(poly, shapely.points(e0 + (ii.ravel() + 0.5) * cs, n0 + (jj.ravel() + 0.5) * cs))
    dh = dh.reshape(X, Y)
    z = (np.arange(Z) + 0.5) * cs
    return np.sqrt(dh[:, :, None] ** 2 + (z[None, None, :] - rh) ** 2), dh


def test_stencils_match_a_brute_force_and_cells_beyond_the_free_distance_cost_nothing():
    sc = _city(risk_model="sphere", noise_model="none")
    w, gmap, areas = sc.mission.world, sc.grid, sc.private_areas()
    assert sc.noise_build is None and w.cost_stencils is None
    p = dataclasses.replace(P92, sight_weight=0.0)
    h = np.array([rc.h for rc in w.risk_classes])
    nb = noise_stencils(gmap, w.region_centres, w.region_classes, h, areas, p, "day", weight=2.0, step_s=3.0)
    world = GridWorld(w.obstacles, w.region_centres, w.region_classes, w.start, w.goal, w.risk_classes, None,
                      nb.stencils)
    got = cost_field(world)
    want = np.zeros(w.shape)
    near = np.zeros(w.shape, dtype=bool)
    for r, poly in enumerate(areas.polygons):
        if poly.is_empty:
            continue
        d, _ = _slant(gmap, poly, p.receiver_height_m)
        lev = p.source_lwa_db - 11.0 - 20 * np.log10(d)
        want += 2.0 * 3.0 * h[w.region_classes[r]] * np.maximum(0.0, lev + 5.0 - 55.0) / 10.0
        near |= d < p.free_distance_m("day")
    assert np.any(areas.area_m2 > 0) and got.max() > 0
    np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-12)
    assert np.all(got[~near] == 0) and np.all(got[near] > 0)
    # the level field: the loudest yard, above the rated limit exactly where the cost is
    assert np.array_equal(nb.levels > nb.rated_limit_dba, got > 0)
    # the terms alone: per second, unweighted
    np.testing.assert_allclose(nb.parts.values[0] * 2.0 * 3.0, nb.stencils.values[0])
    assert nb.parts.values[1].max() > 0          # the sight term is kept, unweighted, though its weight is 0
    # at night the free distance grows: more cells cost
    night = noise_stencils(gmap, w.region_centres, w.region_classes, h, areas, p, "night", 2.0, 3.0)
    assert len(night.stencils.offsets) > len(nb.stencils.offsets)


def test_the_sight_term_is_within_its_radius_below_its_height():
    sc = _city(risk_model="sphere", noise_model="none")
    w, gmap, areas = sc.mission.world, sc.grid, sc.private_areas()
    p = dataclasses.replace(P92, source_lwa_db=40.0, sight_weight=0.5)     # inaudible: the sight term only
    h = np.array([rc.h for rc in w.risk_classes])
    nb = noise_stencils(gmap, w.region_centres, w.region_classes, h, areas, p, "day", weight=1.0, step_s=2.0)
    world = GridWorld(w.obstacles, w.region_centres, w.region_classes, w.start, w.goal, w.risk_classes, None,
                      nb.stencils)
    got = cost_field(world)
    want = np.zeros(w.shape)
    for r, poly in enumerate(areas.polygons):
        if poly.is_empty:
            continue
        _, dh = _slant(gmap, poly, p.receiver_height_m)
        z = (np.arange(w.shape[2]) + 0.5) * 10.0
        want += 0.5 * 2.0 * h[w.region_classes[r]] * (dh[:, :, None] <= 30.0) * sight_factor(z, p)[None, None, :]
    np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-12)
    # a column's yards are in sight at every height: the layers differ by s(z) only (5, 15, 25 m: 1; 55 m: 0.4)
    assert got[:, :, 0].max() > 0
    np.testing.assert_allclose(got[:, :, 2], got[:, :, 0])
    np.testing.assert_allclose(got[:, :, 5], 0.4 * got[:, :, 0])


def test_the_scenario_plans_against_risk_plus_noise_in_every_mode_and_keeps_them_apart():
    sc = _city(risk_model="camera")                        # the camera model: noise on by default
    assert sc.noise_model == "spherical" and sc.noise_build is not None
    w, cam = sc.mission.world, sc.mission.camera
    alone = GridWorld(w.obstacles, w.region_centres, w.region_classes, w.start, w.goal, w.risk_classes, w.stencils)
    both, risk, cost = true_fields(w, cam, costs=True), true_fields(alone, cam), cost_field(w)
    assert cost.max() > 0
    for k in range(len(cam.modes)):
        np.testing.assert_allclose(both[k], risk[k] + cost)
    # the metrics' ground truth (PR) is the privacy risk alone: noise is reported on its own
    np.testing.assert_array_equal(true_fields(w, cam), risk)
    # step seconds: cell / cruise speed (10 m at 5 m/s); weight: params.toml's
    assert sc.noise_build.step_s == 2.0 and sc.noise_build.weight == load_noise().weight
    assert _city(risk_model="camera", noise_weight=0.5).noise_build.weight == 0.5
    # a prior map (with_regions) and extra detections (with_extra_regions) carry the cost stencils
    sub = w.with_regions(sc.prior)
    assert sub.cost_stencils.n_regions == int(sc.prior.sum())
    ext = w.with_extra_regions([[5, 5, 0]], [0])
    assert ext.cost_stencils.n_regions == w.n_regions + 1
    assert len(ext.cost_stencils.select([w.n_regions])[0]) > 0
    # the map adds a region's cost with its risk
    rm = RiskMap(w, cam)
    rm.add([0])
    one = np.zeros(w.shape)
    add_stencils(one, w.cost_stencils, 0, w.region_centres, [0])
    assert np.all(rm.fields >= one[None] - 1e-12)
    box_ = rm.box_of(np.array([0]))
    outside = np.ones(w.shape, dtype=bool)
    outside[box_] = False
    assert np.all(rm.fields[:, outside] == 0)
    # under the paper's sphere model the default is no noise, as in the grid experiments
    assert _city(risk_model="sphere").noise_build is None
    assert default_noise_model(RISK_MODELS["sphere"].capabilities.needs_city) == "none"
    assert default_noise_model(RISK_MODELS["camera"].capabilities.needs_city) == "spherical"
    assert command_defaults.GRID_EXPERIMENT.noise_model == "none" == command_defaults.ABLATION.noise_model
    assert NOISE_MODELS[command_defaults.CITY_EXPERIMENT.noise_model].capabilities.prices_presence


def test_negative_weight_and_unknown_model_are_one_line():
    with pytest.raises(WorldDataError) as e:
        _city(risk_model="camera", noise_weight=-1.0)
    assert str(e.value) == "--noise-weight must be a finite number >= 0, got -1"
    with pytest.raises(WorldDataError) as e:
        _city(noise_model="sphericl")
    assert "\n" not in str(e.value) and "unknown noise model 'sphericl'" in str(e.value) and "did you mean spherical" \
        in str(e.value)


# ----------------------------------------------------------------------------- the exact solver

def _brute(cost: np.ndarray, start, goal, window: Window) -> float:
    """min over every simple path start -> goal of at most T_plan moves of phi(tau) * PR."""
    best = math.inf
    shape = cost.shape
    stack = [(tuple(start), 0, 0.0, {tuple(start)})]
    while stack:
        c, t, pr, seen = stack.pop()
        if c == tuple(goal):
            best = min(best, phi(t, window.t_opt, window.t_plan, window.eta) * pr)
        if t >= window.max_steps:
            continue
        for m in MOVES:
            n = (c[0] + int(m[0]), c[1] + int(m[1]), c[2] + int(m[2]))
            if all(0 <= n[i] < shape[i] for i in range(3)) and n not in seen and np.isfinite(cost[n]):
                stack.append((n, t + 1, pr + float(cost[n]), seen | {n}))
    return best


@pytest.mark.parametrize("seed", range(4))
def test_the_exact_solver_on_the_combined_objective_matches_a_brute_force(seed):
    """A tiny city world under the camera-free sphere model plus the real noise stencils (and,
    for seeds 2-3, random extra presence costs): solve() on Knowledge's (8) cost equals the
    brute force over every path, and the cost it minimises is risk + noise."""
    rng = np.random.default_rng(seed)
    doc = {**CITY, "source": {"kind": "boxes", "boxes": [
        {"min": [12.0, 12.0], "max": [18.0, 18.0], "height": 6.0, "class": "sparse"},
        {"min": [32.0, 2.0], "max": [38.0, 8.0], "height": 6.0, "class": "sparse"}]},
        "grid": {"cell_size": 10.0, "shape": [4, 3, 2], "origin": [0.0, 0.0], "start": [0, 0, 0],
                 "goal": [3, 2, 1]}}
    sc = _city(doc, risk_model="sphere", noise_model="spherical")
    w = sc.mission.world
    cst = w.cost_stencils
    if seed >= 2:   # perturbed presence costs: the solver must not depend on the model's shape
        cst = RegionStencils(cst.modes, cst.ptr, cst.offsets, cst.values * rng.uniform(0.2, 3.0, cst.values.shape),
                             cst.class_default)
    world = GridWorld(w.obstacles, w.region_centres, w.region_classes, w.start, w.goal, w.risk_classes, None, cst)
    cam = CameraConfig((CameraMode("nominal", 1.0), CameraMode("reduced", 0.5 + 0.4 * rng.random())), 0)
    know = Knowledge(world, cam, np.ones(world.n_regions, dtype=bool))
    cost, modes = know.cost_best()
    sphere_only = Knowledge(GridWorld(w.obstacles, w.region_centres, w.region_classes, w.start, w.goal,
                                      w.risk_classes), cam, np.ones(world.n_regions, dtype=bool))
    np.testing.assert_allclose(np.where(np.isfinite(cost), cost, 0),
                               np.where(np.isfinite(cost), np.min(sphere_only.risk.fields[list(cam.allowed)], axis=0)
                                        + cost_field(world), 0))
    assert cost_field(world).max() > 0
    t_b = 5 + seed % 2 * 2                                   # the Manhattan distance, then 2 steps to spare
    window = full_window(TimeBudget(t_b, 0.25), 0)
    plan = solve(cost, world.start, world.goal, window, modes)
    want = _brute(cost, world.start, world.goal, window)
    assert hasattr(plan, "objective") and math.isfinite(want)
    assert plan.objective == pytest.approx(want, rel=1e-12, abs=1e-12)
    got_pr = float(np.sum(cost[tuple(plan.path[1:].T)]))
    assert plan.risk == pytest.approx(got_pr)


# ----------------------------------------------------------------------------- for the outputs

def test_house_noise_and_the_level_at_the_nearest_yard():
    yard = box(0.0, 0.0, 10.0, 10.0)
    far = box(200.0, 0.0, 210.0, 10.0)
    areas = PrivateAreas((yard, shapely.Polygon(), far), np.array([0, 1, 2]), 10.0)
    p = dataclasses.replace(P92, receiver_height_m=0.0)
    # hovering 5 m over the yard for 3 samples of 0.5 s, then 20 m east of its edge at 0 m, then far away
    pos = np.array([[5.0, 5.0, 5.0]] * 3 + [[30.0, 5.0, 0.0], [600.0, 0.0, 30.0]])
    rows = house_noise(pos, 0.5, areas, p, "day")
    assert [r["region"] for r in rows] == [0, 1, 2]
    assert rows[0]["noise_max_dba"] == pytest.approx(67.02, abs=0.01)
    # 67.0 and 55.0 are both above the rated 50 (55 less 5 for tonal): 4 samples of 0.5 s
    assert rows[0]["noise_seconds_above_limit"] == 2.0
    assert rows[0]["limit_dba"] == 55.0 and rows[0]["rated_limit_dba"] == 50.0
    assert rows[1]["noise_max_dba"] is None and rows[1]["noise_seconds_above_limit"] == 0.0
    # the far yard: 170 m from (30, 5) and beyond HOUSE_REACH_M from the others
    assert rows[2]["noise_max_dba"] is None
    night = house_noise(pos, 0.5, areas, p, "night")
    assert night[0]["limit_dba"] == 50.0 and night[0]["noise_seconds_above_limit"] == 2.0
    lev, r = level_at_nearest_yard((30.0, 5.0, 0.0), areas, p)
    assert r == 0 and lev == pytest.approx(54.98, abs=0.01)
    lev, r = level_at_nearest_yard((205.0, 30.0, 20.0), areas, p)
    assert r == 2 and lev == pytest.approx(92 - 11 - 20 * math.log10(math.hypot(20.0, 20.0)))


# ----------------------------------------------------------------------------- the command line

def test_plan_reports_the_noise_and_the_altitude_profile(tmp_path, capsys, monkeypatch):
    import json

    monkeypatch.chdir(tmp_path)
    boxes = "".join(f'[[source.boxes]]\nmin = {b["min"]}\nmax = {b["max"]}\nheight = {b["height"]}\n'
                    f'class = "{b["class"]}"\n' for b in CITY["source"]["boxes"])
    g = CITY["grid"]
    (tmp_path / "w.toml").write_text(
        f'name = "noise-city"\n[source]\nkind = "boxes"\n{boxes}[grid]\ncell_size = 10.0\nshape = {g["shape"]}\n'
        f'origin = [0.0, 0.0]\nstart = {g["start"]}\ngoal = {g["goal"]}\n[mission]\nview_radius = 3\n'
        f'exploration_rate = 0.5\nseed = 1\n')
    out = {}
    for nm in ("spherical", "none"):
        rc = main(["plan", "w.toml", "--risk-model", "sphere", "--noise-model", nm, "--planner", "SC-MP",
                   "--json", f"{nm}.json"])
        assert rc == 0
        out[nm] = json.loads((tmp_path / f"{nm}.json").read_text())["results"][0]
    text = capsys.readouterr().out
    assert "noise (spherical, limit 55 dBA day, 50 rated):" in text and "not planned with" in text
    on, off = out["spherical"], out["none"]
    for r in (on, off):
        assert sum(r["altitude_profile"]) == pytest.approx(1.0) and r["limit_dba"] == 55.0
        assert r["noise_seconds_above_limit"] >= 0
    assert on["noise_weight"] == load_noise().weight and off["noise_weight"] is None
    # the objective is risk + noise: the risk alone and the noise cost add up to the episode's PR
    # PR is the privacy risk alone; the noise is reported beside it, not folded in
    assert on["risk"] == pytest.approx(on["risk_alone"]) and on["noise_cost"] > 0
    assert off["noise_cost"] == 0.0 and off["risk"] == pytest.approx(off["risk_alone"])


def test_experiment_city_plans_a_pair_with_the_noise_and_reports_it():
    from planner.episode import GroundTruth

    from scmp_sim.experiments.city import Pair, format_city, pair_mission, run_city_pair, summarise_city
    from scmp_sim.experiments.workers import cached_levels

    for nm in ("spherical", "none"):
        sc = _city(risk_model="camera", noise_model=nm)
        pair = Pair(1, (0, 11, 1), (11, 0, 1), 30.0)
        m = pair_mission(sc, pair)
        assert m.world.start == (0, 11, 1) and (m.world.cost_stencils is None) == (nm == "none")
        rows = run_city_pair(sc, GroundTruth(sc.mission), cached_levels(sc), "camera", pair, 0, ("SC-MP",))
        r = rows[0]
        assert r["noise_model"] == nm and r["noise_seconds_above_limit"] >= 0
        assert sum(r[f"layer_share_{k}"] for k in range(6)) == pytest.approx(1.0)
        if nm == "none":
            assert r["noise_cost"] == 0.0
        else:   # the cost of the cells flown, reported beside PR (the privacy risk alone)
            assert r["risk"] >= 0.0 and r["noise_cost"] > 0.0
        text = format_city(summarise_city(rows), ("SC-MP",))
        assert f"noise {nm} (day)" in text and "noise s" in text and "height m" in text
