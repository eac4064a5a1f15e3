"""What the experiments vary: the conditions of Tables I, II and Fig. 3, and the defaults.

A :class:`Condition` is one setting of the paper's Section V.B grid model (obstacle density
lambda_o, privacy density lambda_p, time budget T_b in steps, slack delta, view radius R in
cells, exploration rate ER as a share of the true regions, grid shape in cells). Conditions
that share (lambda_o, lambda_p, T_b, delta, shape) form a *group*: the same random worlds are
drawn for every R and ER of a group (a paired comparison), seeded by :func:`group_id`.

``--sim`` keeps only the experiment's distinct (R, ER) pairs (:func:`sim_conditions`): the
listed worlds bring their own grid, obstacles, regions and budget.

The planners a sweep flies by default are the command family's
(:mod:`scmp_sim.command_defaults`); planner names are :data:`planner.online.PLANNERS`'s.

Imports: numpy.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Worlds per condition of the grid experiment (--runs).
GRID_DEFAULT_RUNS = 200

#: Metrics aggregated per condition and planner (names as in planner.episode.EpisodeResult).
METRICS = ("risk", "objective", "steps", "intrusion_rate", "exposure_rate", "reconfiguration_rate",
           "replanning_rate", "replan_attempt_rate", "plan_time_mean_s",
           "reached", "infeasible", "collision", "timeout", "loops_cut")

#: --sim: the worlds flown and prior-map seeds per world and condition (--worlds, --runs).
SIM_DEFAULT_WORLDS = "random-10"
SIM_DEFAULT_RUNS = 2
#: --sim: the flight controller's rate (Hz), the 240 Hz physics' divisor the missions fly at.
SIM_CONTROL_HZ = 240
#: --sim --coupling: the camera couplings flown (True: the gimbal really moves; False:
#: perception through the nominal camera).
COUPLINGS = {"on": (True,), "off": (False,), "both": (True, False)}
#: --sim: metrics compared between each mission and its grid episode.
SIM_METRICS = ("risk", "steps", "intrusion_rate", "exposure_rate", "reconfiguration_rate", "replanning_rate",
               "reached")


@dataclass(frozen=True)
class Condition:
    """One grid-model setting: densities (share of cells), T_b (steps), delta (share of T_b),
    view radius (cells), exploration rate (share of the true regions in the prior map)."""

    lambda_o: float
    lambda_p: float
    t_b: float
    delta: float
    view_radius: float
    exploration_rate: float
    shape: tuple[int, int, int] = (10, 10, 10)

    @property
    def group(self) -> tuple:
        """What the world draw depends on: (lambda_o, lambda_p, t_b, delta, shape)."""
        return (self.lambda_o, self.lambda_p, self.t_b, self.delta, self.shape)


def group_id(group: tuple) -> int:
    """A stable integer for a world group (seeds must not depend on Python's hash salt)."""
    lo, lp, tb, de, shape = group
    return (int(round(lo * 1000)) * 1_000_003 + int(round(lp * 1000)) * 10_007
            + int(round(tb * 100)) * 101 + int(round(de * 1000)) + 7919 * int(np.prod(shape)))


def table1_conditions() -> list[Condition]:
    return [Condition(0.3, 0.1, 32, 0.125, r, er) for r in (1, 2, 3) for er in (0.3, 0.7)]


def table2_conditions() -> list[Condition]:
    return [Condition(0.2, 0.1, tb, 0.125, 3, 0.5) for tb in (30, 36)]


#: Fig. 3 panels: (lambda_o, lambda_p) settings, as in the authors' public code (4 maps).
FIG3_PANELS = ((0.1, 0.05), (0.1, 0.1), (0.1, 0.15), (0.2, 0.1))
FIG3_R = (1, 2, 3)
FIG3_ER = (0.3, 0.5, 0.7)


def fig3_conditions() -> list[Condition]:
    return [Condition(lo, lp, 32, 0.125, r, er) for lo, lp in FIG3_PANELS for r in FIG3_R for er in FIG3_ER]


EXPERIMENTS = {"table1": table1_conditions, "table2": table2_conditions, "fig3": fig3_conditions}


def sim_conditions(name: str) -> list[tuple[float, float]]:
    """The distinct (R, ER) pairs of an experiment: what --sim varies on each listed world (the
    worlds' own grid, obstacles, regions and time budget replace the random draws)."""
    seen: list[tuple[float, float]] = []
    for c in EXPERIMENTS[name]():
        k = (float(c.view_radius), float(c.exploration_rate))
        if k not in seen:
            seen.append(k)
    return seen
