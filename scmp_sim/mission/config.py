"""What a mission is asked and what it returns: the planner's name, the loop's settings, the result.

The settings are explained in :mod:`scmp_sim.mission.loop`'s docstring (distances m, times s,
rates Hz). Planner names and aliases are :data:`planner.online.PLANNERS`'s. Imports: numpy,
:mod:`planner.online` (the planner registry), :mod:`scmp_sim.errors`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from planner.online import PLANNERS

from scmp_sim.errors import UserError

STATUSES = ("goal", "collision", "timeout", "infeasible", "aborted", "error")


class MissionError(UserError, ValueError):
    """A mission that cannot be flown as asked (one line)."""


def planner_name(name: str) -> str:
    """The registered planner's canonical name for ``name`` (any case, or an alias: ``scmp`` ->
    ``SC-MP``); an unknown one is a one-line MissionError listing the registry's names."""
    entry = PLANNERS.find(name)
    if entry is None:
        raise MissionError(PLANNERS.unknown_message(name))
    return entry.name


@dataclass(frozen=True)
class MissionConfig:
    """Settings of the loop (distances m, times s, rates Hz); see the module docstring."""

    pose_hz: float = 5.0               # PoseSample rate while flying
    couple_camera: bool = True         # False: the gimbal stays nominal, modes are logical only
    pass_lead_m: float = 0.5           # an intermediate cell of a straight run is reached this far before its centre
    corner_tolerance_m: float = 1.0    # a run's end cell (turn / replan) is reached within this of its centre
    goal_tolerance_m: float = 0.5
    move_timeout_s: float = 30.0       # one cell move failing to arrive in this much vehicle time: timeout
    max_steps: int | None = None       # planning-step cap; default int(4 T_plan) + 10 as planner/episode.py
    turn_allowance_s: float = 1.5      # time check: per change of direction (measured ~1.0 s)
    fixed_allowance_s: float = 2.0     # time check: once
    takeoff_timeout_s: float = 60.0
    land_at_goal: bool = False         # land at the goal (only where its column is free)


@dataclass(frozen=True, eq=False)
class MissionResult:
    status: str
    detail: str
    summary: dict
    cells: np.ndarray                  # (n+1, 3) flown cells, start first
    modes: np.ndarray                  # (n+1,) flown camera-mode index per cell
    reference: np.ndarray              # (m+1, 3)

    @property
    def reached(self) -> bool:
        return self.status == "goal"
