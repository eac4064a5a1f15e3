"""Sweep tasks (scmp_sim.experiments.sweep.Task) for the experiments: building them and running them.

``grid-world`` tasks fly every planner under every condition of one (lambda_o, lambda_p, T_b,
delta, shape) group on one seeded random world (:func:`scmp_sim.experiments.grid.run_world`: one
world draw is shared by its conditions and planners, the paired comparison the tables rely on).
``sim-episode`` tasks fly one ``--sim`` mission beside its grid episode
(:func:`scmp_sim.experiments.simulated.sim_task`). ``city-pair`` tasks fly every planner on one
start/goal pair and prior map of a real city (:func:`scmp_sim.experiments.city.run_city_pair`),
``city-sim`` tasks one SIL mission of such a pair beside its grid episode
(:func:`scmp_sim.experiments.simulated.city_sim_task`). Episode ids say everything that makes the
episode: ``grid/<group>/w<index>/R<r>/ER<er>/<planner>@<seed>[/<choices>]`` (``<choices>`` the non-paper
choices, ``planner.choices.Choices.key``),
``sim/<world>/R<r>/ER<er>/<planner>/<perception>/<coupled|nominal>/s<seed>/<grid|sim>``,
``city/<world>/<risk model>[+<sensing>]/p<pair>[L<layer>]/<planner>@<seed>`` and
``city-sim/<world>/<risk model>[+<sensing>]/p<pair>[L<layer>]/<planner>/<perception>@<seed>/<grid|sim>``
(``+<sensing>``: the grid sensing model the world sensed with)
(``L<layer>`` where --layer chose the flight layer).

The runners (``run_grid_task``, ``run_sim_task``, ``run_city_task``, ``run_city_sim_task``) are
what ``scmp_sim.experiments.sweep.RUNNERS`` names: they take a task's JSON params on any worker
and return its records, episode ids first.

Imports: :mod:`scmp_sim.experiments` (sweep, conditions, grid, city; workers inside the city
runner, simulated and workers inside the sim runners).
"""

from __future__ import annotations

from dataclasses import asdict

from planner.choices import Choices
from scmp_sim.experiments.city import Pair, city_episode_id, city_sim_episode_id, run_city_pair
from scmp_sim.experiments.conditions import Condition
from scmp_sim.experiments.grid import run_world
from scmp_sim.experiments.sweep import Task


def _num(x: float) -> str:
    return f"{float(x):g}"


def grid_episode_id(seed: int, group: tuple, index: int, cond: dict, planner: str, choices: str = "") -> str:
    """``choices``: :meth:`planner.choices.Choices.key` ('' for the paper's, whose ids stay as
    they were), appended as ``/<key>``."""
    lo, lp, tb, de, shape = group
    g = f"lo{_num(lo)}-lp{_num(lp)}-tb{_num(tb)}-d{_num(de)}-{'x'.join(str(int(s)) for s in shape)}"
    return (f"grid/{g}/w{index}/R{_num(cond['view_radius'])}/ER{_num(cond['exploration_rate'])}/{planner}@{seed}"
            + (f"/{choices}" if choices else ""))


def grid_tasks(conditions, runs: int, seed: int, planners: tuple[str, ...],
               choices: Choices | None = None) -> list[Task]:
    """One task per world group and world index, in a stable order; ``choices``: the
    evaluation's (``planner.choices``; default the paper's)."""
    ch = choices or Choices()
    key = ch.key()
    groups: dict[tuple, list] = {}
    for c in conditions:
        groups.setdefault(c.group, []).append(c)
    tasks = []
    for g, cs in groups.items():
        conds = [asdict(c) for c in cs]
        for i in range(runs):
            eps = tuple(grid_episode_id(seed, g, i, c, p, key) for c in conds for p in planners)
            params = {"seed": int(seed), "group": [g[0], g[1], g[2], g[3], list(g[4])],
                      "index": i, "conditions": conds, "planners": list(planners)}
            if key:
                params["choices"] = ch.changed()
            tasks.append(Task("grid-world", params, eps))
    return tasks


def run_grid_task(params: dict) -> list[dict]:
    """The ``grid-world`` runner: one world's rows, each keyed by its episode id."""
    g = params["group"]
    group = (g[0], g[1], g[2], g[3], tuple(g[4]))
    conds = [Condition(**{**c, "shape": tuple(c["shape"])}) for c in params["conditions"]]
    ch = Choices().with_settings(params.get("choices", {}))
    rows = run_world(params["seed"], group, params["index"], conds, tuple(params["planners"]), ch)
    ids = [grid_episode_id(params["seed"], group, params["index"], asdict(c), p, ch.key())
           for c in conds for p in params["planners"]]
    if len(rows) != len(ids):
        raise RuntimeError(f"run_world gave {len(rows)} rows for {len(ids)} episodes")
    return [{"episode": e, **r} for e, r in zip(ids, rows)]


#: The parameters of a sim-episode task: :func:`sim_task`'s arguments, in order (the last,
#: ``risk_model`` and ``sensing``, may be left out: the world file's models).
SIM_ARGS = ("world", "data_dir", "cache_dir", "run_seed", "view_radius", "er", "planner", "perception", "coupled",
            "control_hz", "risk_model", "sensing")


def sim_episode_id(a: dict) -> str:
    """The id; ``/<risk model>`` and ``/sensing-<model>`` are appended only where --risk-model or
    --sensing chose one (so results of the world files' own models keep their ids)."""
    rm, se = a.get("risk_model"), a.get("sensing")
    return (f"sim/{a['world']}/R{_num(a['view_radius'])}/ER{_num(a['er'])}/{a['planner']}/{a['perception']}/"
            f"{'coupled' if a['coupled'] else 'nominal'}/s{a['run_seed']}" + (f"/{rm}" if rm else "")
            + (f"/sensing-{se}" if se else ""))


def sim_tasks(arg_tuples) -> list[Task]:
    """One task per SIL mission (two records: its grid episode and the mission)."""
    tasks = []
    for t in arg_tuples:
        a = dict(zip(SIM_ARGS, t))
        a.setdefault("risk_model", None)
        a.setdefault("sensing", None)
        a["coupled"] = bool(a["coupled"])
        eid = sim_episode_id(a)
        tasks.append(Task("sim-episode", a, (eid + "/grid", eid + "/sim")))
    return tasks


def run_sim_task(params: dict) -> list[dict]:
    """The ``sim-episode`` runner: the grid row and the mission row (with this worker's LOADS)."""
    # pybullet + trimesh (through scmp_sim.assembly): heavy, only for sim-episode tasks, so a
    # worker that runs grid tasks only never loads them
    from scmp_sim.experiments.simulated import sim_task
    from scmp_sim.experiments.workers import LOADS

    rows = sim_task(*(params.get(k) for k in SIM_ARGS))
    eid = sim_episode_id(params)
    by_mode = {r["mode"]: r for r in rows}
    return [{"episode": eid + "/grid", **by_mode["grid"]}, {"episode": eid + "/sim", **by_mode["sim"],
                                                            "worker_loads": dict(LOADS)}]


def city_tasks(worlds: dict[str, list[Pair]], data_dir: str | None, risk_model: str, seed: int,
               planners: tuple[str, ...], layer: int | None = None, sensing: str | None = None,
               sensed_with: dict[str, str] | None = None, noise: dict | None = None) -> list[Task]:
    """One task per (world, pair): every planner on the pair and its prior map. ``worlds`` maps a
    world name (as --worlds gives it) to its drawn pairs; ``layer``: --layer (None: the worlds' own);
    ``sensing``: --sensing (None: each world's); ``sensed_with``: per world, the sensing model it
    resolved to, named in the episode ids (a result sensed otherwise is never taken for it);
    ``noise``: the noise settings (:func:`scmp_sim.experiments.workers.cached_world`)."""
    tasks = []
    for w, pairs in worlds.items():
        sw = (sensed_with or {}).get(w)
        for pr in pairs:
            eps = tuple(city_episode_id(w, risk_model, pr.index, p, seed, layer, sw) for p in planners)
            tasks.append(Task("city-pair", {"world": w, "data_dir": data_dir, "risk_model": risk_model,
                                            "seed": int(seed), "pair": pr.as_json(), "planners": list(planners),
                                            "layer": layer, "sensing": sensing, "sensed_with": sw,
                                            "noise": dict(noise or {})}, eps))
    return tasks


def run_city_task(params: dict) -> list[dict]:
    """The ``city-pair`` runner: the world (this worker's cached scenario, truth and level field)
    and one pair's rows, each keyed by its episode id."""
    # scmp_sim.world.mesh (trimesh) through the worker caches: only for city tasks
    from scmp_sim.experiments.workers import cached_levels, cached_truth, cached_world

    sc = cached_world(params["world"], params["data_dir"], params["risk_model"], params.get("sensing"),
                      params.get("noise"))
    pair = Pair.from_json(params["pair"])
    rows = run_city_pair(sc, cached_truth(sc), cached_levels(sc), params["risk_model"], pair, params["seed"],
                         tuple(params["planners"]))
    ids = [city_episode_id(params["world"], params["risk_model"], pair.index, p, params["seed"], params.get("layer"),
                           params.get("sensed_with")) for p in params["planners"]]
    return [{"episode": e, **r} for e, r in zip(ids, rows)]


def city_sim_tasks(worlds: dict[str, list[Pair]], data_dir: str | None, cache_dir: str | None, risk_model: str,
                   seed: int, planners: tuple[str, ...], perception: str, control_hz: int,
                   layer: int | None = None, sensing: str | None = None,
                   sensed_with: dict[str, str] | None = None, noise: dict | None = None) -> list[Task]:
    """One task per (world, pair, planner) SIL mission (two records: its grid episode and the
    mission); ``sensing``, ``sensed_with``, ``noise`` as in :func:`city_tasks`."""
    tasks = []
    for w, pairs in worlds.items():
        sw = (sensed_with or {}).get(w)
        for pr in pairs:
            for p in planners:
                eid = city_sim_episode_id(w, risk_model, pr.index, p, perception, seed, layer, sw)
                tasks.append(Task("city-sim", {"world": w, "data_dir": data_dir, "cache_dir": cache_dir,
                                               "risk_model": risk_model, "seed": int(seed), "pair": pr.as_json(),
                                               "planner": p, "perception": perception, "control_hz": control_hz,
                                               "layer": layer, "sensing": sensing, "sensed_with": sw,
                                               "noise": dict(noise or {})},
                                  (eid + "/grid", eid + "/sim")))
    return tasks


def run_city_sim_task(params: dict) -> list[dict]:
    """The ``city-sim`` runner: the pair's grid row and its SIL mission row."""
    # pybullet + trimesh (through scmp_sim.assembly): heavy, only for city-sim tasks
    from scmp_sim.experiments.simulated import city_sim_task
    from scmp_sim.experiments.workers import LOADS

    rows = city_sim_task(params["world"], params["data_dir"], params["cache_dir"], params["risk_model"],
                         Pair.from_json(params["pair"]), params["seed"], params["planner"], params["perception"],
                         params["control_hz"], params.get("sensing"), noise=params.get("noise"))
    eid = city_sim_episode_id(params["world"], params["risk_model"], params["pair"]["index"], params["planner"],
                              params["perception"], params["seed"], params.get("layer"), params.get("sensed_with"))
    by_mode = {r["mode"]: r for r in rows}
    return [{"episode": eid + "/grid", **by_mode["grid-paired"]},
            {"episode": eid + "/sim", **by_mode["sim"], "worker_loads": dict(LOADS)}]
