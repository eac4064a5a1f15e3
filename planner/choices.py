"""Named evaluation choices: where the paper is silent, or where the authors' code does otherwise.

The paper's Section V.B can be implemented as the paper states it (the defaults of
:class:`Choices`, the ``paper`` profile, what ``planner/`` has always done) or as the authors'
public simulation code does it (the ``paper-code`` profile, ``scmp_sim/data/profiles.toml``,
where each value names the script it was read from). Each difference is one field here, so that
any of them can be switched alone (``scmp-sim experiment table1 --set objective=per-step``):

world generator (:mod:`planner.generate`, applied by the experiment)
  ``h``            impact h_m of the classes (sparse, medium, dense): "8/5/2" (paper) or e.g. "3/2/1".
  ``r_low``        the denied radius of every class: 0.5 (paper) or 0 (no denied zone beyond the
                   private voxel itself).
  ``fixed_map``    off: a new seeded world per run; a number k (on = 0): world k of the setting
                   for every run, only the prior map redrawn (the authors' one stored map).
time budget
  ``budget``       "caption": T_b and delta of the table caption; "code": T_opt and T_plan as
                   multiples of the start-goal distance d (:data:`CODE_BUDGETS`: 36 and 45 steps
                   for Table I's 10x10x10 grid, d = 27), T_plan a hard cap.
planning objective (:mod:`planner.exact`)
  ``objective``    "product": phi(tau) * PR (eq 3/4/6-8); "per-step": the penalty charged step by
                   step, a step t after T_opt costing phi(t) * risk on a risky cell and 1 on a
                   risk-free one; "per-step-free": the same but a risk-free step always costs 0.
                   Solved exactly (:mod:`planner.exact`), also for the reference path (4).
sensing (:mod:`planner.episode`)
  ``sense_in_privacy``  on: regions are sensed every step; off: not while the camera is in a
                   non-nominal mode (the code's privacy mode switches the camera off).
replanning (:class:`planner.online.SCMP`)
  ``trigger``      "ahead": every risky run of the trajectory is replanned each step (our reading
                   of Algorithm 1); "next": only when a region is in view and the next cell is
                   risky, one segment from the current cell to the first risk-free cell after it.
  ``segment_map``  "known": segments are searched on what the UAV knows; "true": on the true
                   map (every region, detected or not: an oracle).
  ``late_detour``  "accept": SC-MP takes a risk-free (7) detour whatever its length; "camera": a
                   detour longer than T'_opt also goes to phase 2 (8).
  ``failed_segment``  PP's segment with no (7) solution: "keep": flown as it was; "skip":
                   dropped, the UAV moved from p_i straight to p_j (a jump, counted as one move).
  ``loop_check``   off; on: where the cells ahead start with a run of known risk that leads
                   straight back to the current cell (the code: a segment that ends on the
                   current cell), the loop is cut out and the UAV flies the rest of that plan
                   without sensing or replanning (the code ends its flight loop there and logs
                   the whole plan as flown).
metric (:mod:`planner.episode`, ``scmp_sim.experiments.grid``)
  ``intrusion_cells``  "flown": every cell entered counts (the goal included); "interior": the
                   start and the goal are excluded from the count (the denominator stays the moves).
  ``intrusion_mean``   "episodes": the mean of each episode's rate; "pooled": all episodes'
                   intrusions over all their moves (a ratio of means).
  ``replanning``   Table II's replanning rate: "changed": share of steps at which the planned
                   trajectory changed; "attempts": share of steps that searched a segment.

Where the authors' choice is a defect (an inexact search, an oracle map, a path that jumps), the
option implements the behaviour, exactly and on purpose, not the defect's mechanism: e.g.
``objective=per-step`` is solved by the exact DP, not by the code's A*.

Imports: numpy only (pure data and parsing; files are read in ``scmp_sim``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace

from .model import DEFAULT_RISK_CLASSES, PlannerInputError, RiskClass, TimeBudget

#: budget=code: (T_opt, T_plan) as multiples of the start-goal Manhattan distance d, rounded up,
#: keyed by the caption's T_b (the code has no T_b: the caption's numbers appear in no script).
#: Sources in scmp_sim/data/profiles.toml.
CODE_BUDGETS: dict[float, tuple[float, float]] = {32: (4 / 3, 5 / 3), 36: (4 / 3, 5 / 3), 30: (10 / 9, 5 / 3)}

_ENUMS = {
    "budget": ("caption", "code"),
    "objective": ("product", "per-step", "per-step-free"),
    "trigger": ("ahead", "next"),
    "segment_map": ("known", "true"),
    "late_detour": ("accept", "camera"),
    "failed_segment": ("keep", "skip"),
    "intrusion_cells": ("flown", "interior"),
    "intrusion_mean": ("episodes", "pooled"),
    "replanning": ("changed", "attempts"),
}
_BOOLS = ("sense_in_privacy", "loop_check")
_ON = {"on": True, "true": True, "yes": True, "1": True, "off": False, "false": False, "no": False, "0": False}


@dataclass(frozen=True)
class Choices:
    """One value per named choice (module docstring); the defaults are the paper as stated."""

    h: tuple[float, ...] = tuple(rc.h for rc in DEFAULT_RISK_CLASSES)
    r_low: float = DEFAULT_RISK_CLASSES[0].r_low
    fixed_map: int | None = None
    budget: str = "caption"
    objective: str = "product"
    sense_in_privacy: bool = True
    trigger: str = "ahead"
    segment_map: str = "known"
    late_detour: str = "accept"
    failed_segment: str = "keep"
    loop_check: bool = False
    intrusion_cells: str = "flown"
    intrusion_mean: str = "episodes"
    replanning: str = "changed"

    def __post_init__(self) -> None:
        for k, allowed in _ENUMS.items():
            if getattr(self, k) not in allowed:
                raise PlannerInputError(f"choice {k} must be one of {', '.join(allowed)}, got {getattr(self, k)!r}")
        if len(self.h) != len(DEFAULT_RISK_CLASSES) or not all(math.isfinite(v) and v >= 0 for v in self.h):
            raise PlannerInputError(f"choice h must be {len(DEFAULT_RISK_CLASSES)} impacts >= 0 (sparse/medium/dense), "
                                    f"got {'/'.join(f'{v:g}' for v in self.h)}")
        if self.fixed_map is not None and (isinstance(self.fixed_map, bool) or not isinstance(self.fixed_map, int)
                                           or self.fixed_map < 0):
            raise PlannerInputError(f"choice fixed_map is off or a world index >= 0, got {self.fixed_map!r}")
        if not (math.isfinite(self.r_low) and 0 <= self.r_low <= min(rc.r_high for rc in DEFAULT_RISK_CLASSES)):
            raise PlannerInputError(f"choice r_low must be in [0, {min(rc.r_high for rc in DEFAULT_RISK_CLASSES):g}], "
                                    f"got {self.r_low:g}")

    # -- what the choices make ----------------------------------------------------------------
    def risk_classes(self) -> tuple[RiskClass, ...]:
        """The class table: the paper's radii with these impacts and r_low."""
        return tuple(RiskClass(rc.name, float(h), float(self.r_low), rc.r_high)
                     for rc, h in zip(DEFAULT_RISK_CLASSES, self.h))

    def time_budget(self, t_b: float, delta: float, distance: int, eta: float = 1.0) -> TimeBudget:
        """The budget of a setting whose caption says (T_b, delta), for a start-goal distance d."""
        if self.budget == "caption":
            return TimeBudget(t_b, delta, eta, self.objective)
        try:
            k_opt, k_plan = CODE_BUDGETS[float(t_b)]
        except KeyError:
            raise PlannerInputError(f"budget=code knows the captions' T_b {', '.join(f'{k:g}' for k in CODE_BUDGETS)}, "
                                    f"not {t_b:g}") from None
        if distance < 1:
            raise PlannerInputError(f"budget=code scales with the start-goal distance, which is {distance}")
        t_opt = math.ceil(k_opt * distance - 1e-9)
        t_plan = math.ceil(k_plan * distance - 1e-9)
        return TimeBudget(t_opt, t_plan / t_opt - 1.0, eta, self.objective)

    # -- names ---------------------------------------------------------------------------------
    def changed(self) -> dict[str, str]:
        """The choices that differ from the paper's, as ``--set`` would write them."""
        base = Choices()
        return {f.name: format_value(getattr(self, f.name)) for f in fields(self)
                if getattr(self, f.name) != getattr(base, f.name)}

    def key(self) -> str:
        """A stable short name of the non-default choices that change a flight ('' for the
        paper's): part of episode ids. The summary-only choices (:data:`SUMMARY_ONLY`) are left
        out, so runs that differ only in how they are averaged share their episodes."""
        return ",".join(f"{k}={v}" for k, v in sorted(self.changed().items()) if k not in SUMMARY_ONLY)

    def with_settings(self, settings: dict[str, str]) -> "Choices":
        """These choices with ``{name: text}`` applied (one-line PlannerInputError on a bad one)."""
        return replace(self, **{k: parse_value(k, v) for k, v in settings.items()})


NAMES: tuple[str, ...] = tuple(f.name for f in fields(Choices))
#: Choices that change how episodes are summarised, not how they are flown.
SUMMARY_ONLY: tuple[str, ...] = ("intrusion_mean", "replanning")


def format_value(v) -> str:
    if v is None:
        return "off"
    if isinstance(v, bool):
        return "on" if v else "off"
    if isinstance(v, tuple):
        return "/".join(f"{x:g}" for x in v)
    if isinstance(v, float):
        return f"{v:g}"
    return str(v)


def parse_value(name: str, text) -> object:
    """One choice's value from text (or a TOML value); a one-line error names what is wrong."""
    if name not in NAMES:
        raise PlannerInputError(f"unknown choice {name!r}; choose from {', '.join(NAMES)}")
    if name in _BOOLS:
        if isinstance(text, bool):
            return text
        v = _ON.get(str(text).strip().lower())
        if v is None:
            raise PlannerInputError(f"choice {name} is on or off, got {text!r}")
        return v
    if name == "h":
        parts = str(text).split("/") if not isinstance(text, (list, tuple)) else list(text)
        try:
            return tuple(float(p) for p in parts)
        except ValueError:
            raise PlannerInputError(f"choice h is three impacts such as 8/5/2, got {text!r}") from None
    if name == "fixed_map":
        t = str(text).strip().lower()
        if t in ("off", "false", "no"):
            return None
        if t in ("on", "true", "yes"):
            return 0
        try:
            k = int(t)
        except ValueError:
            k = -1
        if k < 0:
            raise PlannerInputError(f"choice fixed_map is off, on or a world index >= 0, got {text!r}")
        return k
    if name == "r_low":
        try:
            return float(text)
        except (TypeError, ValueError):
            raise PlannerInputError(f"choice r_low is a radius in cells, got {text!r}") from None
    return str(text).strip().lower()


def parse_settings(text: str) -> dict[str, str]:
    """``--set`` text: comma-separated name=value pairs (h takes slashes: h=3/2/1)."""
    out: dict[str, str] = {}
    for part in (p.strip() for p in text.split(",")):
        if not part:
            continue
        if "=" not in part:
            raise PlannerInputError(f"expected name=value pairs such as objective=per-step, got {part!r}")
        k, v = (s.strip() for s in part.split("=", 1))
        out[k] = v
    Choices().with_settings(out)  # checks the names and the values (one line on the first bad one)
    return out
