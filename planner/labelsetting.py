"""A plain label-setting search for the budgeted min-risk path problems (4), (7) and (8).

This is the reference baseline that :mod:`scmp_sim.bench` times against :func:`planner.exact.solve`.
It solves the same problem with a textbook method, in pure Python with a binary heap (heapq):

* A label is a walk prefix ending in cell c after t moves, keyed by the state (c, t), valued by
  its PR (the cost of every cell entered after the start, eq 2). Labels leave the heap in
  increasing (PR, t) order; the first label of a state to leave it is that state's least PR
  (Dijkstra on the time-expanded graph: all costs are >= 0) and the state is settled.
* A move enters one of the 6 neighbours, never a cell of infinite cost (obstacles, r_low zones),
  and is kept only if the goal can still be reached in time: t + 1 + d(c', goal) <= T_plan.
* Each settled goal state gives a candidate phi(t) * PR (eq 3/6). Since phi >= min(1, eta), no
  label leaving the heap later can beat the incumbent once PR * min(1, eta) exceeds it, and the
  search stops; a zero objective stops it at once.
* Ties follow :func:`planner.exact.solve`: among equal objectives the fewest steps wins.

``dominance=True`` adds the usual resource-constrained-shortest-path pruning: a label (c, t, PR)
is dropped when c already has a settled label with fewer or as many moves (its PR is no larger,
labels leaving in PR order), since any continuation of it is also a continuation of that label
with a phi no larger. Sound only for a non-decreasing phi (eta >= 1); it is ignored otherwise.

``time_cap`` (seconds of wall time) bounds the search; when it is hit the result is a
:class:`Capped` carrying the best objective found so far (an upper bound, or inf).
"""

from __future__ import annotations

import heapq
import math
import time
from dataclasses import dataclass

import numpy as np

from .exact import Infeasible, Plan, Window, no_path_reason, phi, prepare_solve
from .model import Cell


@dataclass(frozen=True)
class Capped:
    """The wall-time cap was hit before the search finished."""

    elapsed_s: float
    labels_settled: int
    incumbent: float  # best objective found before the cap (inf if none): an upper bound

    feasible = False
    capped = True

    def __str__(self) -> str:
        return (f"capped after {self.elapsed_s:.1f} s ({self.labels_settled} labels settled, "
                f"incumbent {self.incumbent:.6g})")


@dataclass(frozen=True)
class SearchStats:
    """Counters of the last search, for the benchmark report."""

    labels_pushed: int
    labels_settled: int
    elapsed_s: float


def solve(cost: np.ndarray, start: Cell, goal: Cell, window: Window,
          modes: np.ndarray | None = None, time_cap: float | None = None,
          dominance: bool = False, stats: list | None = None) -> Plan | Infeasible | Capped:
    """Minimise phi(tau) * PR from start to goal within ``window`` by label setting.

    Same arguments and result as :func:`planner.exact.solve`, plus ``time_cap`` (seconds; None
    for no cap), ``dominance`` (see module docstring) and ``stats`` (a list to which one
    :class:`SearchStats` is appended).
    """
    t_begin = time.perf_counter()
    cost, start, goal, early = prepare_solve(cost, start, goal, window)
    if early is not None:
        return early
    shape, T = cost.shape, window.max_steps

    # Padded flat grid: a border of inf cells replaces bounds checks.
    pn = (shape[0] + 2, shape[1] + 2, shape[2] + 2)
    padded = np.full(pn, np.inf)
    padded[1:-1, 1:-1, 1:-1] = cost
    ix, iy, iz = (np.arange(k) - 1 for k in pn)
    dgoal = (np.abs(ix - goal[0])[:, None, None] + np.abs(iy - goal[1])[None, :, None]
             + np.abs(iz - goal[2])[None, None, :])
    cost_l = padded.reshape(-1).tolist()
    dg_l = dgoal.reshape(-1).tolist()
    offs = (pn[1] * pn[2], -pn[1] * pn[2], pn[2], -pn[2], 1, -1)  # MOVES order
    s_flat = ((start[0] + 1) * pn[1] + start[1] + 1) * pn[2] + start[2] + 1
    g_flat = ((goal[0] + 1) * pn[1] + goal[1] + 1) * pn[2] + goal[2] + 1
    n_cells = pn[0] * pn[1] * pn[2]
    t_opt, t_plan, eta = window.t_opt, window.t_plan, window.eta
    lb = min(1.0, eta) if eta > 0 else 0.0
    use_dom = dominance and eta >= 1.0
    min_t = {}  # cell -> fewest moves of a settled label there (dominance)
    isinf = math.isinf
    push, pop = heapq.heappush, heapq.heappop

    # State id = t * n_cells + cell. best: least PR pushed so far; parent: predecessor state.
    # A state is settled when its entry holding best[state] leaves the heap (pushes are strict
    # improvements, so that entry is unique).
    s0 = s_flat
    best = {s0: 0.0}
    parent = {s0: -1}
    heap = [(0.0, 0, s_flat)]
    pushed, n_settled = 1, 0
    inc_obj, inc_t, inc_pr, inc_state = math.inf, -1, math.inf, -1
    tol = 1e-12
    deadline = None if time_cap is None else t_begin + float(time_cap)
    check = 0
    capped = False
    while heap:
        pr_, t, c = pop(heap)
        sid = t * n_cells + c
        if pr_ > best[sid]:
            continue  # a stale entry: the state was pushed again with a smaller PR
        if inc_t >= 0 and pr_ * lb > inc_obj + tol * max(1.0, abs(inc_obj)):
            break
        if use_dom:
            mt = min_t.get(c)
            if mt is not None and mt <= t:
                continue
            min_t[c] = t
        n_settled += 1
        check += 1
        if deadline is not None and check >= 2048:
            check = 0
            if time.perf_counter() > deadline:
                capped = True
                break
        if c == g_flat:
            obj = phi(t, t_opt, t_plan, eta) * pr_
            if inc_t < 0 or obj < inc_obj - tol * max(1.0, abs(inc_obj)):
                inc_obj, inc_t, inc_pr, inc_state = obj, t, pr_, sid
            if obj == 0.0:
                break
            continue  # a walk through the goal and back is never better than stopping there
        t1 = t + 1
        rem = T - t1
        base = t1 * n_cells
        for off in offs:
            nc = c + off
            cc = cost_l[nc]
            if isinf(cc) or dg_l[nc] > rem:
                continue
            nsid = base + nc
            npr = pr_ + cc
            old = best.get(nsid)
            if old is None or npr < old:
                best[nsid] = npr
                parent[nsid] = sid
                push(heap, (npr, t1, nc))
                pushed += 1

    elapsed = time.perf_counter() - t_begin
    if stats is not None:
        stats.append(SearchStats(pushed, n_settled, elapsed))
    if capped:
        return Capped(elapsed, n_settled, inc_obj)
    if inc_t < 0:
        return no_path_reason(cost, start, goal, T)

    flat_path = []
    sid = inc_state
    while sid >= 0:
        flat_path.append(sid % n_cells)
        sid = parent[sid]
    px, py, pz = np.unravel_index(np.array(flat_path[::-1]), pn)
    path = np.stack([px - 1, py - 1, pz - 1], axis=1).astype(np.int64)
    step_modes = (np.zeros(inc_t, dtype=np.int8) if modes is None
                  else np.asarray(modes)[path[1:, 0], path[1:, 1], path[1:, 2]].astype(np.int8))
    return Plan(path, step_modes, inc_pr, phi(inc_t, t_opt, t_plan, eta), inc_obj)
