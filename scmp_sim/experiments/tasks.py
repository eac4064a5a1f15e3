"""Sweep tasks (scmp_sim.experiments.sweep.Task) for the experiments: building them and running them.

``grid-world`` tasks fly every planner under every condition of one (lambda_o, lambda_p, T_b,
delta, shape) group on one seeded random world (:func:`scmp_sim.experiments.grid.run_world`: one
world draw is shared by its conditions and planners, the paired comparison the tables rely on).
``sim-episode`` tasks fly one ``--sim`` mission beside its grid episode
(:func:`scmp_sim.experiments.simulated.sim_task`). Episode ids say everything that makes the
episode: ``grid/<group>/w<index>/R<r>/ER<er>/<planner>@<seed>`` and
``sim/<world>/R<r>/ER<er>/<planner>/<perception>/<coupled|nominal>/s<seed>/<grid|sim>``.

The runners (``run_grid_task``, ``run_sim_task``) are what ``scmp_sim.experiments.sweep.RUNNERS``
names: they take a task's JSON params on any worker and return its records, episode ids first.

Imports: :mod:`scmp_sim.experiments` (sweep, conditions, grid; simulated and workers inside the sim runner).
"""

from __future__ import annotations

from dataclasses import asdict

from scmp_sim.experiments.conditions import Condition
from scmp_sim.experiments.grid import run_world
from scmp_sim.experiments.sweep import Task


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
    """The ``grid-world`` runner: one world's rows, each keyed by its episode id."""
    g = params["group"]
    group = (g[0], g[1], g[2], g[3], tuple(g[4]))
    conds = [Condition(**{**c, "shape": tuple(c["shape"])}) for c in params["conditions"]]
    rows = run_world(params["seed"], group, params["index"], conds, tuple(params["planners"]))
    ids = [grid_episode_id(params["seed"], group, params["index"], asdict(c), p)
           for c in conds for p in params["planners"]]
    if len(rows) != len(ids):
        raise RuntimeError(f"run_world gave {len(rows)} rows for {len(ids)} episodes")
    return [{"episode": e, **r} for e, r in zip(ids, rows)]


#: The parameters of a sim-episode task: :func:`sim_task`'s arguments, in order.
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
    """The ``sim-episode`` runner: the grid row and the mission row (with this worker's LOADS)."""
    # pybullet + trimesh (through scmp_sim.assembly): heavy, only for sim-episode tasks, so a
    # worker that runs grid tasks only never loads them
    from scmp_sim.experiments.simulated import sim_task
    from scmp_sim.experiments.workers import LOADS

    rows = sim_task(*(params[k] for k in SIM_ARGS))
    eid = sim_episode_id(params)
    by_mode = {r["mode"]: r for r in rows}
    return [{"episode": eid + "/grid", **by_mode["grid"]}, {"episode": eid + "/sim", **by_mode["sim"],
                                                            "worker_loads": dict(LOADS)}]
