"""Exact solver for the budgeted min-risk path problems (4), (7) and (8), and the penalty phi.

Problem: from ``start`` to ``goal`` on the 6-connected grid, one move per step, never entering a
cell of infinite cost (obstacles O and r_low zones), with tau <= T_plan, minimise
phi(tau) * PR, PR being the sum of the cost of every cell entered after the start (eq 2; the
current cell is excluded, the end cell included).

Method: a time-layered dynamic program. C_t[c] is the least PR of a walk of exactly t moves
from start to c; C_{t+1}[c] = cost[c] + min over the 6 neighbours n of C_t[n]. Because phi
depends on tau only, min over paths of phi(tau) PR = min over t <= T_plan of phi(t) C_t[goal],
so scanning the layers is exact. Each layer is a handful of vectorised numpy passes over the
cells that can still matter: those with d(start, c) <= t and d(c, goal) <= T_plan - t (both
Manhattan). Cells outside the box grown from the endpoints by floor((T_plan - d)/2) can never be
on a feasible path, so the DP runs on that crop only. The argmin neighbour per layer is kept
(int8) to rebuild the path.

Ties: among equal objectives the fewest steps wins (the scan is in increasing t and only a
strictly better objective replaces the incumbent); a zero objective stops the scan, since phi is
non-decreasing (eta >= 1) and PR >= 0, so nothing later can be better or shorter.

Walks may revisit cells, but an optimal walk with the fewest steps never does: cutting a loop
keeps PR no larger (costs are >= 0), phi no larger and the walk strictly shorter.

Objectives ``per-step`` and ``per-step-free`` (:class:`Window` ``objective``; the authors' code,
``planner.choices``): the time penalty is charged per step instead of multiplying the whole PR:
entering cell c at step t costs cost[c] while t <= T_opt, and afterwards step_penalty(t) *
cost[c] if cost[c] > 0, else 1 (``per-step``) or 0 (``per-step-free``). The objective is the
sum over the steps (plus ``incurred``). The cost of a step depends on (c, t) only, so the same
layered DP is exact for it (the layers are exactly the step index); the code's A* over cells is
not, and is not reproduced. ``Plan.risk`` is still the PR along the path.

Eq (8) adds a per-step camera mode. The modes have no switching cost, so the best mode of each
cell is independent of the rest of the path and (8) is (7) on the per-cell minimum over the
allowed modes; :func:`solve` takes that minimum as its cost and the argmin mode as ``modes``.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

import numpy as np

from .model import MOVES, Cell, manhattan


def phi(tau: float, t_opt: float, t_plan: float, eta: float = 1.0) -> float:
    """Penalty of eq (3) / (6): 1 up to T_opt, eta*exp((tau-T_opt)/(T_plan-T_opt)) up to T_plan.

    Beyond T_plan the flight is infeasible: returns inf.
    """
    if tau > t_plan + 1e-9:
        return math.inf
    if tau <= t_opt + 1e-9:
        return 1.0
    return eta * math.exp((tau - t_opt) / (t_plan - t_opt))


def step_penalty(t: float, t_opt: float, t_plan: float, eta: float = 1.0) -> float:
    """Objective ``per-step``: the factor on a risky cell entered at step t > T_opt (the eq (3)
    penalty at that step)."""
    return phi(t, t_opt, t_plan, eta)


class InfeasibleReason(enum.Enum):
    START_BLOCKED = "start blocked"
    GOAL_BLOCKED = "goal blocked"
    GOAL_UNREACHABLE = "goal unreachable"
    BUDGET_TOO_SMALL = "budget too small"


@dataclass(frozen=True)
class Infeasible:
    """No path satisfies the hard constraints; ``reason`` says which one and ``detail`` why."""

    reason: InfeasibleReason
    detail: str

    feasible = False

    def __str__(self) -> str:
        return f"infeasible ({self.reason.value}): {self.detail}"


@dataclass(frozen=True, eq=False)
class Plan:
    """An optimal path: ``path`` (n+1, 3) cells from start to goal, ``modes`` (n,) the camera
    mode index used in each entered cell path[1:], ``risk`` the PR of eq (2) along it, ``phi``
    the penalty at tau = n, ``objective`` = phi * risk."""

    path: np.ndarray
    modes: np.ndarray
    risk: float
    phi: float
    objective: float

    feasible = True

    @property
    def steps(self) -> int:
        return len(self.path) - 1


@dataclass(frozen=True)
class Window:
    """Time window of a (sub)problem: eq (3) with (T_opt, T_plan), or eq (6) with (T'_opt, T'_plan)."""

    t_opt: float
    t_plan: float
    eta: float = 1.0
    #: "product" (phi(tau) * PR), "per-step" or "per-step-free" (module docstring)
    objective: str = "product"

    @property
    def max_steps(self) -> int:
        return int(math.floor(self.t_plan + 1e-9)) if self.t_plan >= 0 else -1


def shortest_free_distance(cost: np.ndarray, start: Cell, goal: Cell) -> int | None:
    """Fewest moves from start to goal through finite-cost cells (budget ignored); None if none."""
    free = np.isfinite(cost)
    reached = np.zeros(cost.shape, dtype=bool)
    reached[start] = True
    frontier = reached.copy()
    steps = 0
    while True:
        if reached[goal]:
            return steps
        grown = np.zeros_like(reached)
        grown[1:] |= frontier[:-1]
        grown[:-1] |= frontier[1:]
        grown[:, 1:] |= frontier[:, :-1]
        grown[:, :-1] |= frontier[:, 1:]
        grown[:, :, 1:] |= frontier[:, :, :-1]
        grown[:, :, :-1] |= frontier[:, :, 1:]
        frontier = grown & free & ~reached
        if not frontier.any():
            return None
        reached |= frontier
        steps += 1


def no_path_reason(cost: np.ndarray, start: Cell, goal: Cell, max_steps: int) -> Infeasible:
    """Why no path of <= max_steps moves exists: start boxed in, walled off, or too little time."""
    free_moves = [tuple(int(v) for v in np.add(start, m)) for m in MOVES
                  if all(0 <= start[i] + m[i] < cost.shape[i] for i in range(3))]
    if not any(math.isfinite(cost[c]) for c in free_moves):
        return Infeasible(InfeasibleReason.START_BLOCKED, f"every cell next to the start {start} is blocked")
    sd = shortest_free_distance(cost, start, goal)
    if sd is None:
        return Infeasible(InfeasibleReason.GOAL_UNREACHABLE, f"no obstacle-free path from {start} to {goal}")
    return Infeasible(InfeasibleReason.BUDGET_TOO_SMALL,
                      f"the shortest obstacle-free path takes {sd} moves but the budget allows {max_steps}")


def prepare_solve(cost: np.ndarray, start: Cell, goal: Cell, window: Window,
                  incurred: float = 0.0) -> tuple[np.ndarray, Cell, Cell, Plan | Infeasible | None]:
    """Every solver's start (:func:`solve` and :func:`planner.labelsetting.solve`): ``cost`` as
    float64, ``start`` and ``goal`` as int tuples, and the answer where no search is needed, else
    None: start == goal with a budget of >= 0 moves (the path of no moves; its phi is eq (3)'s
    value at tau = 0, > 1 when T_opt < 0, its objective phi * ``incurred``), a goal of infinite
    cost, or a goal more moves away (Manhattan) than the window allows."""
    cost = np.asarray(cost, dtype=np.float64)
    start = tuple(int(v) for v in start)
    goal = tuple(int(v) for v in goal)
    T = window.max_steps
    d = manhattan(start, goal)
    if start == goal and T >= 0:
        ph0 = phi(0, window.t_opt, window.t_plan, window.eta)
        return cost, start, goal, Plan(np.array([start], dtype=np.int64), np.zeros(0, dtype=np.int8), 0.0, ph0,
                                       ph0 * incurred)
    if not math.isfinite(cost[goal]):
        return cost, start, goal, Infeasible(InfeasibleReason.GOAL_BLOCKED,
                                             f"goal {goal} is in an obstacle or r_low zone")
    if d > T:
        return cost, start, goal, Infeasible(InfeasibleReason.BUDGET_TOO_SMALL,
                                             f"goal is {d} moves away but the budget allows {max(T, 0)}")
    return cost, start, goal, None


def solve(cost: np.ndarray, start: Cell, goal: Cell, window: Window,
          modes: np.ndarray | None = None, incurred: float = 0.0) -> Plan | Infeasible:
    """Minimise phi(tau) * (incurred + PR) from start to goal within ``window`` (module docstring).

    cost: float (X, Y, Z), >= 0, inf where the cell may not be entered.
    modes: optional int array (X, Y, Z), the camera mode used in each cell (eq 8); default 0.
    incurred: risk already accumulated before ``start`` (default 0, as in eq 4/7/8). A
      full-flight objective phi(tau_total) * PR_total is minimised from mid-flight by passing
      the risk flown so far; the scan over layers stays exact since it is still a function of
      t and C_t[goal] only.
    Returns a Plan whose ``risk`` is the PR of the new path alone and ``objective`` includes
    ``incurred``.
    """
    cost, start, goal, early = prepare_solve(cost, start, goal, window, incurred)
    if early is not None:
        return early
    shape, T, d = cost.shape, window.max_steps, manhattan(start, goal)

    # Crop to the cells that can lie on a walk of <= T moves.
    slack = (T - d) // 2
    lo = np.maximum(np.minimum(start, goal) - slack, 0)
    hi = np.minimum(np.maximum(start, goal) + slack + 1, shape)
    sub = cost[lo[0]:hi[0], lo[1]:hi[1], lo[2]:hi[2]]
    n = sub.shape
    s_loc = np.array(start) - lo
    g_loc = np.array(goal) - lo

    # Manhattan distances from the start (ds) and to the goal (dg) of every cropped cell.
    ix, iy, iz = (np.arange(k) for k in n)
    ds = (np.abs(ix - s_loc[0])[:, None, None] + np.abs(iy - s_loc[1])[None, :, None]
          + np.abs(iz - s_loc[2])[None, None, :])
    dg = (np.abs(ix - g_loc[0])[:, None, None] + np.abs(iy - g_loc[1])[None, :, None]
          + np.abs(iz - g_loc[2])[None, None, :])
    cand = np.isfinite(sub) & (ds + dg <= T)
    # Candidates in padded flat indices, ordered by (parity of ds, ds): a walk of t moves ends
    # on a cell with ds <= t and ds = t (mod 2), and can still reach the goal only if
    # ds >= t - (T - d). So layer t is one contiguous slice of this order.
    pn = (n[0] + 2, n[1] + 2, n[2] + 2)
    cx, cy, cz = np.nonzero(cand)
    cds = ds[cx, cy, cz]
    order = np.argsort((cds & 1) * (T + 2) + cds, kind="stable")
    cx, cy, cz, cds = cx[order], cy[order], cz[order], cds[order]
    flat = np.ravel_multi_index((cx + 1, cy + 1, cz + 1), pn)
    ccost = sub[cx, cy, cz]
    strides = np.array([pn[1] * pn[2], pn[2], 1], dtype=np.int64)
    move_off = MOVES @ strides  # flat offset of each move
    pred = flat[None, :] - move_off[:, None]  # (6, Ncand): predecessor of c via move k
    # first[par][v]: index in the order of the first candidate with ds = v and parity par.
    key = (cds & 1) * (T + 2) + cds
    bounds = np.searchsorted(key, np.arange(2 * (T + 2) + 1))

    cur = np.full(pn[0] * pn[1] * pn[2], np.inf)
    s_flat = int(np.ravel_multi_index(tuple(s_loc + 1), pn))
    g_flat = int(np.ravel_multi_index(tuple(g_loc + 1), pn))
    cur[s_flat] = 0.0
    rank = np.full(cur.shape, -1, dtype=np.int64)
    rank[flat] = np.arange(len(flat))
    g_rank = int(rank[g_flat])
    spans: list[tuple[int, int]] = [(0, 0)]
    vals: list[np.ndarray] = [np.zeros(0)]
    best_obj, best_t, best_risk = math.inf, -1, math.inf
    per_step = window.objective != "product"
    free_late = 1.0 if window.objective == "per-step" else 0.0
    S = T - d
    for t in range(1, T + 1):
        par = t & 1
        a = int(bounds[par * (T + 2) + max(0, t - S)])
        b = int(bounds[par * (T + 2) + t + 1])
        spans.append((a, b))
        if b > a:
            p = pred[:, a:b]
            if b - a < 4096:  # small layers: fewest numpy calls
                m = cur[p].min(axis=0)
            else:  # large layers: six cache-friendly passes
                m = cur[p[0]]
                for k in range(1, 6):
                    np.minimum(m, cur[p[k]], out=m)
            if per_step and t > window.t_opt + 1e-9:
                layer = ccost[a:b]
                m += np.where(layer == 0.0, free_late, step_penalty(t, window.t_opt, window.t_plan, window.eta) * layer)
            else:
                m += ccost[a:b]
            cur[flat[a:b]] = m
            vals.append(m)
        else:
            vals.append(np.zeros(0))
        if t == 1 and rank[s_flat] < 0:
            cur[s_flat] = np.inf  # the start is not re-enterable; drop its layer-0 value
        if a <= g_rank < b:
            cg = float(vals[t][g_rank - a])
            if math.isfinite(cg):
                obj = ((incurred + cg) if per_step
                       else phi(t, window.t_opt, window.t_plan, window.eta) * (incurred + cg))
                if best_t < 0 or obj < best_obj - 1e-12 * max(1.0, abs(best_obj)):
                    best_obj, best_t, best_risk = obj, t, cg
                if cg == 0.0:
                    break

    if best_t < 0:
        return no_path_reason(cost, start, goal, T)

    # Walk back: at each layer take the predecessor holding the least value (the one the
    # forward minimum used; the first in MOVES order on ties).
    path_flat = [g_flat]
    c = g_flat
    for t in range(best_t, 1, -1):
        a, b = spans[t - 1]
        best_v, best_p = math.inf, -1
        for off in move_off:
            q = c - int(off)
            r = int(rank[q])
            if a <= r < b and vals[t - 1][r - a] < best_v:
                best_v, best_p = float(vals[t - 1][r - a]), q
        c = best_p
        path_flat.append(c)
    path_flat.append(s_flat)
    path = np.array(np.unravel_index(np.array(path_flat[::-1]), pn), dtype=np.int64).T + (lo - 1)
    step_modes = (np.zeros(best_t, dtype=np.int8) if modes is None
                  else np.asarray(modes)[path[1:, 0], path[1:, 1], path[1:, 2]].astype(np.int8))
    ph = phi(best_t, window.t_opt, window.t_plan, window.eta)
    if per_step:  # the objective is not the PR: sum the path's cells
        best_risk = float(np.sum(cost[path[1:, 0], path[1:, 1], path[1:, 2]]))
    return Plan(path, step_modes, best_risk, ph, best_obj)
