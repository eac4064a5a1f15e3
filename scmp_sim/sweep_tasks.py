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
