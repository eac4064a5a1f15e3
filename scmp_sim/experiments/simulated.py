"""``--sim`` episodes: one full-simulation mission beside its grid episode, and their summary.

Each episode draws the prior map of a listed world from ``default_rng(run_seed)`` with a share
ER of the true regions, flies the grid model on it (:func:`planner.episode.run_episode`), then
flies the same mission (same world, same prior map, same seed) in the simulator (physics +
camera + perception) through :mod:`scmp_sim.assembly`, reusing this worker's scenario, meshes
and detector (:mod:`scmp_sim.experiments.workers`). The two rows share every key but ``mode``
(``grid`` / ``sim``), so the grid model's figures can be checked against the flight.

Imports: numpy, :mod:`planner`, :mod:`scmp_sim.assembly`, :mod:`scmp_sim.mission.config`,
:mod:`scmp_sim.experiments` (conditions, grid, workers).
"""

from __future__ import annotations

import math

import numpy as np

from planner.episode import run_episode
from planner.generate import prior_mask
from planner.online import make_planner
from scmp_sim.assembly import RunSpec, assemble_run, check_flyable
from scmp_sim.experiments.conditions import SIM_METRICS
from scmp_sim.experiments.grid import ci95
from scmp_sim.experiments.workers import cached_meshes, cached_perception, cached_world
from scmp_sim.mission.config import MissionConfig


def sim_task(world: str, data_dir: str | None, cache_dir: str | None, run_seed: int, view_radius: float,
             er: float, planner: str, perception: str, coupled: bool, control_hz: int) -> list[dict]:
    """One SIL mission and, on the same world and prior map, its grid episode (two rows).

    view_radius: cells (the oracle's and the grid model's); er: exploration rate in [0, 1];
    coupled: the gimbal really moves (False: perception through the nominal camera);
    control_hz: the flight controller's rate, a divisor of the 240 Hz physics."""
    sc = cached_world(world, data_dir)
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
    groups: dict[tuple, list[dict]] = {}
    for r in rows:
        groups.setdefault(tuple(r[k] for k in keys), []).append(r)
    out = []
    for k, rs in groups.items():
        d = dict(zip(keys, k))
        d["n"] = len(rs)
        for m in SIM_METRICS:
            vals = np.array([r[m] for r in rs if r["reached"] or m == "reached"], dtype=float)
            mean, half, _ = ci95(vals) if len(vals) else (math.nan, math.nan, 0)
            d[m] = mean
            d[m + "_ci"] = half
        rt = [r["realtime_factor"] for r in rs if r["mode"] == "sim"]
        d["realtime_factor"] = float(np.mean(rt)) if rt else math.nan
        out.append(d)
    return out
