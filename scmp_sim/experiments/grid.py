"""The grid experiment's episodes and their statistics (pure numpy, no files).

:func:`run_world` draws world ``index`` of a condition group from ``SeedSequence([seed,
group_id, index])`` and flies every planner under every condition of the group on it (the paired
comparison the tables rely on); the prior map (ER) of the world comes from ``SeedSequence([seed,
group_id, index, ER*1000])``, so any episode is reproducible from its seed alone.
:func:`summarise` gives per (condition, planner) the mean of each metric with a 95% confidence
interval, normal approximation mean +- 1.96 s / sqrt(n) (:func:`ci95`).

Imports: numpy, :mod:`planner`, :mod:`scmp_sim.experiments.conditions`.
"""

from __future__ import annotations

import math
from dataclasses import asdict

import numpy as np

from planner.episode import GroundTruth, run_episode
from planner.exact import phi
from planner.generate import prior_mask, random_world
from planner.model import TimeBudget
from planner.online import Mission, make_planner
from scmp_sim.experiments.conditions import METRICS, Condition, group_id


def run_world(seed: int, group: tuple, index: int, conditions: list[Condition],
              planners: tuple[str, ...]) -> list[dict]:
    """Fly every planner under every condition of one group on world ``index``; one row per
    (condition, planner), in that order. One sweep task."""
    lo, lp, tb, de, shape = group
    budget = TimeBudget(tb, de)
    rng = np.random.default_rng(np.random.SeedSequence([seed, group_id(group), index]))
    draw = random_world(rng, shape, lo, lp, max_moves=int(math.floor(budget.t_plan + 1e-9)))
    mission = Mission(draw.world, budget)
    truth = GroundTruth(mission)
    rows = []
    for c in conditions:
        prng = np.random.default_rng(
            np.random.SeedSequence([seed, group_id(group), index, int(round(c.exploration_rate * 1000))]))
        prior = prior_mask(prng, draw.world.n_regions, c.exploration_rate)
        for name in planners:
            r = run_episode(mission, make_planner(name), prior, c.view_radius, truth)
            row = {**{k: v for k, v in asdict(c).items() if k != "shape"}, "world": index,
                   "rejected_draws": draw.rejected, **r.metrics()}
            row["objective"] = (phi(r.steps, budget.t_b, budget.t_plan, budget.eta) * r.risk
                                if r.reached else math.nan)
            for s in ("reached", "infeasible", "collision", "timeout"):
                row[s] = float(r.status == s)
            rows.append(row)
    return rows


def ci95(values: np.ndarray) -> tuple[float, float, int]:
    """(mean, 95% CI half-width, n) of the finite values; the half-width is NaN for n < 2."""
    v = values[np.isfinite(values)]
    n = len(v)
    if n == 0:
        return math.nan, math.nan, 0
    m = float(v.mean())
    half = 1.96 * float(v.std(ddof=1)) / math.sqrt(n) if n > 1 else math.nan
    return m, half, n


def summarise(rows: list[dict]) -> list[dict]:
    """Per (condition, planner): mean, 95% CI half-width and n of every metric."""
    keys = ("lambda_o", "lambda_p", "t_b", "delta", "view_radius", "exploration_rate", "planner")
    groups: dict[tuple, list[dict]] = {}
    for r in rows:
        groups.setdefault(tuple(r[k] for k in keys), []).append(r)
    out = []
    for k, rs in groups.items():
        s = dict(zip(keys, k))
        s["worlds"] = len(rs)
        for m in METRICS:
            mean, half, n = ci95(np.array([float(r[m]) for r in rs], dtype=np.float64))
            s[m] = mean
            s[m + "_ci95"] = half
            s[m + "_n"] = n
        out.append(s)
    return out
