"""Seeded random grid worlds for the paper's Section V.B evaluation.

Densities, exactly (this follows the authors' public code, which places single voxels):

* ``obstacle_density`` lambda_o: the fraction of all X*Y*Z cells that are obstacle voxels,
  round(lambda_o * X*Y*Z) of them, drawn uniformly without replacement among the cells other
  than start and goal.
* ``private_density`` lambda_p: the fraction of all cells that are private-region voxels,
  round(lambda_p * X*Y*Z) of them, drawn uniformly among the cells left. Each is the centre c_m
  of one region whose class is drawn uniformly from the class table. A private voxel is a
  building: it is impassable (part of O, known before flight like every obstacle); whether it is
  *private*, and so its risk, is what the UAV learns by prior map (ER) or sensing (R).

A draw whose goal cannot be reached from the start within T_plan moves (through free cells) is
rejected and redrawn from the same seeded stream; :class:`WorldDraw` reports how many were.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .exact import shortest_free_distance
from .model import DEFAULT_RISK_CLASSES, Cell, GridWorld, PlannerInputError, RiskClass


@dataclass(frozen=True, eq=False)
class WorldDraw:
    world: GridWorld
    rejected: int  # draws rejected because the goal was unreachable within the budget


def random_world(rng: np.random.Generator, shape: tuple[int, int, int] = (10, 10, 10),
                 obstacle_density: float = 0.3, private_density: float = 0.1,
                 start: Cell = (0, 0, 0), goal: Cell | None = None,
                 risk_classes: tuple[RiskClass, ...] = DEFAULT_RISK_CLASSES,
                 max_moves: int | None = None, max_draws: int = 1000) -> WorldDraw:
    """Draw a world (see module docstring). ``max_moves``: reject draws needing more moves."""
    for name, v in (("obstacle density", obstacle_density), ("private density", private_density)):
        if not (0.0 <= v <= 1.0) or v != v:
            raise PlannerInputError(f"{name} must be in [0, 1], got {v}")
    if obstacle_density + private_density >= 1.0:
        raise PlannerInputError("obstacle density + private density must be < 1")
    goal = tuple(k - 1 for k in shape) if goal is None else tuple(goal)
    for name, c in (("start", start), ("goal", goal)):
        if len(c) != 3 or not all(0 <= int(c[i]) < shape[i] for i in range(3)):
            raise PlannerInputError(f"{name} {tuple(c)} lies outside the grid {tuple(shape)}")
    if tuple(start) == goal:
        raise PlannerInputError(f"start and goal are the same cell {goal}")
    total = int(np.prod(shape))
    n_obs = int(round(obstacle_density * total))
    n_prv = int(round(private_density * total))
    s_flat = np.ravel_multi_index(start, shape)
    g_flat = np.ravel_multi_index(goal, shape)
    others = np.setdiff1d(np.arange(total), [s_flat, g_flat])
    if n_obs + n_prv > len(others):
        raise PlannerInputError("densities leave no free cells")
    for attempt in range(max_draws):
        picks = rng.permutation(others)[: n_obs + n_prv]
        obstacles = np.zeros(total, dtype=bool)
        obstacles[picks] = True
        obstacles = obstacles.reshape(shape)
        centres = np.stack(np.unravel_index(picks[n_obs:], shape), axis=1)
        classes = rng.integers(0, len(risk_classes), size=n_prv)
        if max_moves is not None:
            cost = np.where(obstacles, np.inf, 0.0)
            sd = shortest_free_distance(cost, start, goal)
            if sd is None or sd > max_moves:
                continue
        world = GridWorld(obstacles, centres, classes, start, goal, risk_classes)
        return WorldDraw(world, attempt)
    raise PlannerInputError(
        f"no world with the goal reachable in {max_moves} moves after {max_draws} draws "
        f"(obstacle density {obstacle_density}, private density {private_density})")


def prior_mask(rng: np.random.Generator, n_regions: int, exploration_rate: float) -> np.ndarray:
    """The regions known before flight: round(ER * N) of them, uniformly at random."""
    if not (0.0 <= exploration_rate <= 1.0):
        raise PlannerInputError(f"exploration rate ER must be in [0, 1], got {exploration_rate}")
    mask = np.zeros(n_regions, dtype=bool)
    k = int(round(exploration_rate * n_regions))
    mask[rng.permutation(n_regions)[:k]] = True
    return mask
