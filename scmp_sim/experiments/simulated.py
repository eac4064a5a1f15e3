"""``--sim`` episodes: one full-simulation mission beside its grid episode, and their summary.

Each episode draws the prior map of a listed world from ``default_rng(run_seed)`` with a share
ER of the true regions, flies the grid model on it (:func:`planner.episode.run_episode`), then
flies the same mission (same world, same prior map, same seed) in the simulator (physics +
camera + perception) through :mod:`scmp_sim.assembly`, reusing this worker's scenario, meshes
and detector (:mod:`scmp_sim.experiments.workers`). The two rows share every key but ``mode``
(``grid`` / ``sim``), so the grid model's figures can be checked against the flight.

:func:`city_sim_task` is ``experiment city --sim``'s mission: a start/goal pair of a real city
(:mod:`scmp_sim.experiments.city`), its grid episode (``mode`` ``grid-paired``) and the same pair
and prior flown in the SIL loop (``sim``), with the seconds at each DORI level twice: *modelled*
(``seconds_model_<level>``: the camera model's level field on the cells and modes the mission
really flew) and *measured* (``seconds_measured_<level>``: the rendered frames, segmentation and
depth, through the run's exposure meter and privacy report,
``totals.seconds_any_region_at_level``).

Imports: numpy, :mod:`planner`, :mod:`scmp_sim.assembly`, :mod:`scmp_sim.mission.config`,
:mod:`scmp_sim.outputs.report` (the privacy report's measured exposure), :mod:`scmp_sim.experiments`
(conditions, grid, city, workers).
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from planner.episode import run_episode
from planner.generate import prior_mask
from planner.online import make_planner
from scmp_sim.assembly import RunSpec, assemble_run, check_flyable
from scmp_sim.experiments.city import Pair, exploration_rate, pair_mission, prior_seed, run_city_pair, seconds_at_levels
from scmp_sim.experiments.conditions import SIM_METRICS
from scmp_sim.experiments.grid import grouped, put_ci95
from scmp_sim.experiments.workers import (cached_levels, cached_meshes, cached_perception, cached_truth,
                                          cached_world)
from scmp_sim.mission.config import MissionConfig
from scmp_sim.outputs.report import ReportCollector, privacy_report


def sim_task(world: str, data_dir: str | None, cache_dir: str | None, run_seed: int, view_radius: float,
             er: float, planner: str, perception: str, coupled: bool, control_hz: int,
             risk_model: str | None = None, sensing: str | None = None) -> list[dict]:
    """One SIL mission and, on the same world and prior map, its grid episode (two rows).

    view_radius: cells (the oracle's and the grid model's); er: exploration rate in [0, 1];
    coupled: the gimbal really moves (False: perception through the nominal camera);
    control_hz: the flight controller's rate, a divisor of the 240 Hz physics; risk_model:
    sphere | camera (None: the world file's); sensing: the grid sensing model (None: the world's)."""
    sc = cached_world(world, data_dir, risk_model, sensing)
    n = sc.mission.world.n_regions
    prior = prior_mask(np.random.default_rng(run_seed), n, er)
    base = {"world": sc.name, "run_seed": run_seed, "view_radius": view_radius, "exploration_rate": er,
            "planner": make_planner(planner).name, "perception": perception, "camera_coupled": coupled}
    g = run_episode(sc.mission, make_planner(planner), prior, view_radius)
    rows = [{**base, "mode": "grid", "status": g.status, "risk": g.risk, "steps": g.steps,
             "intrusion_rate": g.intrusion_rate, "exposure_rate": g.exposure_rate,
             "reconfiguration_rate": g.reconfiguration_rate, "replanning_rate": g.replanning_rate,
             "reached": float(g.reached), "realtime_factor": math.nan, "regions_detected_in_flight": math.nan}]
    spec = RunSpec(planner=planner, perception=perception, link="sim", cache_dir=cache_dir, control_hz=control_hz,
                   view_radius=view_radius, seed=run_seed, exploration_rate=er,
                   config=MissionConfig(couple_camera=coupled))
    check_flyable(sc)                           # before building meshes of a city it does not have
    per = cached_perception(spec.perception, sc, view_radius)
    meshes = cached_meshes(sc, world, data_dir, cache_dir)
    with assemble_run(sc, spec, perception=per, mesh_set=meshes) as run:
        res = run.fly()
    s = res.summary
    rows.append({**base, "mode": "sim", "status": "reached" if res.reached else s["status"], "risk": s["pr"],
                 "steps": s["steps"], "intrusion_rate": s["intrusion_rate"], "exposure_rate": s["exposure_rate"],
                 "reconfiguration_rate": s["reconfiguration_rate"], "replanning_rate": s["replanning_rate"],
                 "reached": float(res.reached), "realtime_factor": s["realtime_factor"],
                 "regions_detected_in_flight": s["regions_detected_in_flight"]})
    return rows


def summarise_sim(rows: list[dict]) -> list[dict]:
    """Per (world, R, ER, planner, perception, camera, mode): n, the mean and 95% CI half-width
    (``<metric>_ci``) of each :data:`SIM_METRICS` over reached runs (``reached`` over all), and
    the missions' mean real-time factor."""
    keys = ("world", "view_radius", "exploration_rate", "planner", "perception", "camera_coupled", "mode")
    out = []
    for d, rs in grouped(rows, keys):
        d["n"] = len(rs)
        for m in SIM_METRICS:
            put_ci95(d, m, [r[m] for r in rs if r["reached"] or m == "reached"], ci="_ci", n=None)
        rt = [r["realtime_factor"] for r in rs if r["mode"] == "sim"]
        d["realtime_factor"] = float(np.mean(rt)) if rt else math.nan
        out.append(d)
    return out


def city_sim_task(world: str, data_dir: str | None, cache_dir: str | None, risk_model: str, pair: Pair, seed: int,
                  planner: str, perception: str, control_hz: int, sensing: str | None = None,
                  noise: dict | None = None) -> list[dict]:
    """One SIL mission of a city pair (see the module docstring) and its grid episode: two rows,
    ``mode`` ``grid-paired`` and ``sim``. The mission flies the pair's start/goal and budget, the
    prior map of the grid episode (``run_mission(seed=prior_seed)`` with the world's ER); ``noise``:
    the noise settings (:func:`~scmp_sim.experiments.workers.cached_world`)."""
    sc = cached_world(world, data_dir, risk_model, sensing, noise)
    levels = cached_levels(sc)
    g = run_city_pair(sc, cached_truth(sc), levels, risk_model, pair, seed, (planner,))[0]
    g["mode"] = "grid-paired"
    names = tuple(sc.camera_risk.privacy.levels)
    check_flyable(sc)
    flown = replace(sc, mission=pair_mission(sc, pair))
    pseed = prior_seed(seed, pair.index)
    spec = RunSpec(planner=planner, perception=perception, link="sim", cache_dir=cache_dir, control_hz=control_hz,
                   view_radius=sc.view_radius, seed=pseed, exploration_rate=exploration_rate(sc))
    per = cached_perception(spec.perception, flown, sc.view_radius)
    meshes = cached_meshes(sc, world, data_dir, cache_dir)
    collect = ReportCollector()
    with assemble_run(flown, spec, perception=per, mesh_set=meshes, subscribers=(collect,)) as run:
        res = run.fly()
    s = res.summary
    rep = privacy_report(collect.records)
    measured = rep["totals"].get("seconds_any_region_at_level") or {}
    row = {k: g[k] for k in ("world", "risk_model", "pair", "start", "goal", "distance", "t_b", "prior_seed",
                             "exploration_rate", "view_radius", "step_seconds", "levels")}
    row.update({"planner": g["planner"], "mode": "sim", "perception": perception,
                "status": "reached" if res.reached else s["status"], "detail": res.detail,
                "reached": float(res.reached),
                "risk": s["pr"], "steps": s["steps"], "completion_s": s.get("sim_time_s", math.nan),
                "reconfiguration_rate": s["reconfiguration_rate"], "replanning_rate": s["replanning_rate"],
                "intrusion_rate": s["intrusion_rate"], "exposure_rate": s["exposure_rate"],
                "realtime_factor": s["realtime_factor"], "regions_detected_in_flight": s["regions_detected_in_flight"],
                "exposure_frames": rep["totals"].get("exposure_frames", 0)})
    model = seconds_at_levels(levels, res.cells, res.modes, float(sc.step_seconds), len(names))
    for lv, v in zip(names, model):
        row[f"seconds_model_{lv}"] = float(v)
        row[f"seconds_measured_{lv}"] = float(measured[lv]) if lv in measured else math.nan
    return [g, row]
