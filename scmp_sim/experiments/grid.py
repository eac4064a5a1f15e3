"""The grid experiment's episodes and their statistics (pure numpy, no files).

:func:`run_world` draws world ``index`` of a condition group from ``SeedSequence([seed,
group_id, index])`` and flies every planner under every condition of the group on it (the paired
comparison the tables rely on); the prior map (ER) of the world comes from ``SeedSequence([seed,
group_id, index, ER*1000])``, so any episode is reproducible from its seed alone.
:func:`summarise` gives per (condition, planner) the mean of each metric with a 95% confidence
interval, normal approximation mean +- 1.96 s / sqrt(n) (:func:`ci95`), and the pooled
intrusion rate (all intrusions over all moves, ``intrusion_pooled``) with a delta-method CI
(:func:`ratio_ci95`). :func:`grouped` and :func:`put_ci95` are the group-by and the mean +- CI
columns of every experiment's summary (this one, ``--sim``'s and the city's).

``choices`` (:class:`planner.choices.Choices`, default the paper's) switch the world generator
(h, r_low), the budget, the planners' choices, the loop's and the metric's; ``fixed_map=k``
draws world k of the group for every index, only the prior maps changing with the index.

Imports: numpy, :mod:`planner`, :mod:`scmp_sim.experiments.conditions`.
"""

from __future__ import annotations

import math
from dataclasses import asdict
from typing import Any

import numpy as np

from planner.choices import Choices
from planner.episode import GroundTruth, run_episode
from planner.exact import phi
from planner.generate import prior_mask, random_world
from planner.model import manhattan
from planner.online import Mission, make_planner
from scmp_sim.experiments.conditions import METRICS, Condition, group_id


def run_world(seed: int, group: tuple, index: int, conditions: list[Condition],
              planners: tuple[str, ...], choices: Choices | None = None) -> list[dict]:
    """Fly every planner under every condition of one group on world ``index``; one row per
    (condition, planner), in that order. One sweep task."""
    ch = choices or Choices()
    lo, lp, tb, de, shape = group
    start, goal = (0, 0, 0), tuple(int(k) - 1 for k in shape)
    budget = ch.time_budget(tb, de, manhattan(start, goal))
    world_index = index if ch.fixed_map is None else ch.fixed_map
    rng = np.random.default_rng(np.random.SeedSequence([seed, group_id(group), world_index]))
    draw = random_world(rng, shape, lo, lp, start, goal, risk_classes=ch.risk_classes(),
                        max_moves=int(math.floor(budget.t_plan + 1e-9)))
    mission = Mission(draw.world, budget)
    truth = GroundTruth(mission)
    key = ch.key()
    rows = []
    for c in conditions:
        prng = np.random.default_rng(
            np.random.SeedSequence([seed, group_id(group), index, int(round(c.exploration_rate * 1000))]))
        prior = prior_mask(prng, draw.world.n_regions, c.exploration_rate)
        for name in planners:
            r = run_episode(mission, make_planner(name, ch), prior, c.view_radius, truth, choices=ch)
            row = {**{k: v for k, v in asdict(c).items() if k != "shape"}, "world": index,
                   "rejected_draws": draw.rejected, **r.metrics()}
            if key:
                row.update(choices=key, world_drawn=world_index, t_opt=budget.t_b, t_plan=budget.t_plan)
            # the paper's objective of the flight, whichever objective the planners minimised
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


def ratio_ci95(num: np.ndarray, den: np.ndarray) -> tuple[float, float, int]:
    """(sum(num) / sum(den), 95% CI half-width, n): the pooled ratio of n episodes, its CI by the
    delta method (the ratio estimator's variance var(num - r den) / (n mean(den)^2))."""
    ok = np.isfinite(num) & np.isfinite(den)
    num, den = num[ok], den[ok]
    n = len(num)
    if n == 0 or den.sum() <= 0:
        return math.nan, math.nan, n
    r = float(num.sum() / den.sum())
    if n < 2:
        return r, math.nan, n
    resid = num - r * den
    half = 1.96 * float(resid.std(ddof=1)) / (math.sqrt(n) * float(den.mean()))
    return r, half, n


#: ``grouped``'s default for a key every row must have.
_REQUIRED = object()


def grouped(rows: list[dict], keys: tuple[str, ...], default: Any = _REQUIRED) -> list[tuple[dict, list[dict]]]:
    """The rows in groups of equal values of ``keys``, in the order each group first appears: per
    group a new summary dict holding those values (key -> value, to be filled in) and the group's
    rows. ``default``: the value of a key a row lacks (unset: every row must have every key, a
    KeyError otherwise). The grouping of every experiment's summary (grid, ``--sim``, city)."""
    groups: dict[tuple, list[dict]] = {}
    for r in rows:
        groups.setdefault(tuple(r[k] if default is _REQUIRED else r.get(k, default) for k in keys), []).append(r)
    return [(dict(zip(keys, k)), rs) for k, rs in groups.items()]


def put_ci95(summary: dict, metric: str, values, ci: str = "_ci95", n: str | None = "_n") -> None:
    """Write :func:`ci95` of ``values`` (numbers; the non-finite left out) into ``summary``: the
    mean as ``metric``, the 95% CI half-width as ``metric + ci`` and, unless ``n`` is None, the
    count as ``metric + n``. An empty ``values`` gives NaN, NaN, 0."""
    mean, half, count = ci95(np.array(values, dtype=np.float64))
    summary[metric] = mean
    summary[metric + ci] = half
    if n is not None:
        summary[metric + n] = count


def summarise(rows: list[dict]) -> list[dict]:
    """Per (condition, planner): mean, 95% CI half-width and n of every metric."""
    keys = ("lambda_o", "lambda_p", "t_b", "delta", "view_radius", "exploration_rate", "planner")
    out = []
    for s, rs in grouped(rows, keys):
        s["worlds"] = len(rs)
        for m in METRICS:
            put_ci95(s, m, [float(r.get(m, math.nan)) for r in rs])
        if all("intrusions" in r for r in rs):
            mean, half, n = ratio_ci95(np.array([float(r["intrusions"]) for r in rs]),
                                       np.array([float(r["steps"]) for r in rs]))
            s["intrusion_pooled"], s["intrusion_pooled_ci95"], s["intrusion_pooled_n"] = mean, half, n
        out.append(s)
    return out
