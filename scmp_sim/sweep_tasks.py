"""Sweep tasks (scmp_sim.sweep.Task) for the experiments: building them and running them.

``grid-world`` tasks fly every planner under every condition of one (lambda_o, lambda_p, T_b,
delta, shape) group on one seeded random world (``experiments.run_world``: one world draw is
shared by its conditions and planners, the paired comparison the tables rely on). Episode ids
say everything that makes the episode: ``grid/<group>/w<index>/R<r>/ER<er>/<planner>@<seed>``.
"""

from __future__ import annotations

from dataclasses import asdict

from .sweep import Task


def _num(x: float) -> str:
    return f"{float(x):g}"


def grid_episode_id(seed: int, group: tuple, index: int, cond: dict, planner: str) -> str:
    lo, lp, tb, de, shape = group
    g = f"lo{_num(lo)}-lp{_num(lp)}-tb{_num(tb)}-d{_num(de)}-{'x'.join(str(int(s)) for s in shape)}"
    return f"grid/{g}/w{index}/R{_num(cond['view_radius'])}/ER{_num(cond['exploration_rate'])}/{planner}@{seed}"


def grid_tasks(conditions, runs: int, seed: int, planners: tuple[str, ...]) -> list[Task]:
    """One task per world group and world index, in a stable order."""
    groups: dict[tuple, list] = {}
    for c in conditions:
        groups.setdefault(c.group, []).append(c)
    tasks = []
    for g, cs in groups.items():
        conds = [asdict(c) for c in cs]
        for i in range(runs):
            eps = tuple(grid_episode_id(seed, g, i, c, p) for c in conds for p in planners)
            tasks.append(Task("grid-world", {"seed": int(seed), "group": [g[0], g[1], g[2], g[3], list(g[4])],
                                             "index": i, "conditions": conds, "planners": list(planners)}, eps))
    return tasks


def run_grid_task(params: dict) -> list[dict]:
    from .experiments import Condition, run_world

    g = params["group"]
    group = (g[0], g[1], g[2], g[3], tuple(g[4]))
    conds = [Condition(**{**c, "shape": tuple(c["shape"])}) for c in params["conditions"]]
    rows = run_world(params["seed"], group, params["index"], conds, tuple(params["planners"]))
    ids = [grid_episode_id(params["seed"], group, params["index"], asdict(c), p)
           for c in conds for p in params["planners"]]
    if len(rows) != len(ids):
        raise RuntimeError(f"run_world gave {len(rows)} rows for {len(ids)} episodes")
    return [{"episode": e, **r} for e, r in zip(ids, rows)]


# ------------------------------------------------------------------------------ sim episodes
#
# A worker (a pool process or a Dask worker) keeps what is expensive to make and safe to share
# between episodes: the scenario (world import), the built meshes and the detector's weights.
# Everything with per-flight state (the vehicle, the perception's tracker) is new per episode.

_WORLDS: dict = {}
_MESHES: dict = {}
_DETECTORS: dict = {}
LOADS = {"worlds": 0, "meshes": 0, "detectors": 0}     # what this process loaded (tests check reuse)


def cached_world(world: str, data_dir: str | None):
    key = (world, data_dir)
    if key not in _WORLDS:
        from .run_cmd import load_world

        _WORLDS[key] = load_world(world, data_dir)
        LOADS["worlds"] += 1
    return _WORLDS[key]


def cached_vehicle(scenario, world: str, data_dir: str | None, cache_dir: str | None, control_hz: int | None):
    """A new SimVehicle over the scenario's meshes, built (or read from the disk cache) once."""
    from .cli import UserError
    from .sim.vehicle import SimVehicle
    from .world.mesh import build_meshes

    if scenario.city is None:
        raise UserError(f"world {scenario.name} is a pure grid world with no city to fly in")
    key = (world, data_dir, cache_dir)
    if key not in _MESHES:
        _MESHES[key] = build_meshes(scenario.city, cache_dir)
        LOADS["meshes"] += 1
    return SimVehicle(scenario.city, _MESHES[key], scenario.grid, start_cell=scenario.mission.world.start,
                      cruise_speed=scenario.cruise_speed, control_hz=control_hz)


def cached_perception(kind: str, scenario, world: str, data_dir: str | None, view_radius: float,
                      weights: str | None = None):
    """A fresh Perception per episode; the YOLO detector (weights) is loaded once per process."""
    if kind == "oracle":
        from .perception_oracle import OraclePerception

        return OraclePerception(scenario, view_radius)
    from perception.api import DetectorPerception

    from .run_cmd import make_perception

    if weights not in _DETECTORS:
        _DETECTORS[weights] = make_perception("yolo", scenario, weights).detector
        LOADS["detectors"] += 1
    return DetectorPerception(_DETECTORS[weights], scenario.grid)


SIM_ARGS = ("world", "data_dir", "cache_dir", "run_seed", "view_radius", "er", "planner", "perception", "coupled",
            "control_hz")


def sim_episode_id(a: dict) -> str:
    return (f"sim/{a['world']}/R{_num(a['view_radius'])}/ER{_num(a['er'])}/{a['planner']}/{a['perception']}/"
            f"{'coupled' if a['coupled'] else 'nominal'}/s{a['run_seed']}")


def sim_tasks(arg_tuples) -> list[Task]:
    """One task per SIL mission (two records: its grid episode and the mission)."""
    tasks = []
    for t in arg_tuples:
        a = dict(zip(SIM_ARGS, t))
        a["coupled"] = bool(a["coupled"])
        eid = sim_episode_id(a)
        tasks.append(Task("sim-episode", a, (eid + "/grid", eid + "/sim")))
    return tasks


def run_sim_task(params: dict) -> list[dict]:
    from .experiments import sim_task

    rows = sim_task(*(params[k] for k in SIM_ARGS))
    eid = sim_episode_id(params)
    by_mode = {r["mode"]: r for r in rows}
    return [{"episode": eid + "/grid", **by_mode["grid"]}, {"episode": eid + "/sim", **by_mode["sim"],
                                                            "worker_loads": dict(LOADS)}]
