"""Grid model of the paper's Section III: cells, obstacles, private regions, camera modes.

Units: every distance here is in grid cells (one cell is 10 m x 10 m x 10 m in the paper's
Portland worlds); time is in steps, the UAV moving one cell per step (v = 1), so a path of
n moves takes tau = n steps.

Everything is a frozen dataclass validated on construction, so a malformed world fails with a
:class:`PlannerInputError` naming the bad field instead of a traceback deep in a solver.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Mapping, Sequence

import numpy as np

Cell = tuple[int, int, int]

#: The six moves of Section III.A.2 (up, down, right, left, forward, backward).
MOVES: np.ndarray = np.array(
    [[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], dtype=np.int64
)


class PlannerInputError(ValueError):
    """Bad input to the planner (malformed world, impossible parameters). One-line message."""


@dataclass(frozen=True)
class RiskClass:
    """A class of private region (Section III.B).

    h: harmful impact h_m (NIST semi-quantified: 8 high, 5 moderate, 2 low).
    r_low: radius (cells) inside which presence is denied (risk = inf).
    r_high: radius (cells) beyond which the risk is ignored (risk = 0).
    """

    name: str
    h: float
    r_low: float
    r_high: float

    def __post_init__(self) -> None:
        for attr in ("h", "r_low", "r_high"):
            v = getattr(self, attr)
            if not isinstance(v, (int, float)) or not math.isfinite(v):
                raise PlannerInputError(f"risk class {self.name!r}: {attr} must be a finite number, got {v!r}")
        if self.h < 0:
            raise PlannerInputError(f"risk class {self.name!r}: impact h must be >= 0, got {self.h}")
        if self.r_low < 0 or self.r_high < 0:
            raise PlannerInputError(
                f"risk class {self.name!r}: radii must be >= 0, got r_low={self.r_low}, r_high={self.r_high}"
            )
        if self.r_high < self.r_low:
            raise PlannerInputError(
                f"risk class {self.name!r}: r_high ({self.r_high}) must be >= r_low ({self.r_low})"
            )


#: The paper's class table (Section III.B and V.A); r_low = 0.5 for all.
DEFAULT_RISK_CLASSES: tuple[RiskClass, ...] = (
    RiskClass("sparse", h=8.0, r_low=0.5, r_high=2.0),
    RiskClass("medium", h=5.0, r_low=0.5, r_high=1.5),
    RiskClass("dense", h=2.0, r_low=0.5, r_high=1.0),
)


@dataclass(frozen=True)
class CameraMode:
    """One discrete camera configuration; ws is the normalised ||ws|| in (0, 1] of eq (1).

    A larger ws makes the risk fall off faster with distance: a more protective configuration
    (e.g. gimbal pitched away, lower resolution). Later layers map a mode to gimbal pitch and
    resolution; the planner only needs ws.
    """

    name: str
    ws: float

    def __post_init__(self) -> None:
        if not isinstance(self.ws, (int, float)) or not math.isfinite(self.ws) or not (0.0 < self.ws <= 1.0):
            raise PlannerInputError(f"camera mode {self.name!r}: ws must be in (0, 1], got {self.ws!r}")


@dataclass(frozen=True)
class CameraConfig:
    """The discrete set of camera modes; ``nominal`` indexes ws_0, the initial configuration.

    Eq (8) only admits modes with ws_k >= ws_0 (:attr:`allowed`).
    """

    modes: tuple[CameraMode, ...] = (CameraMode("nominal", 0.5), CameraMode("privacy", 1.0))
    nominal: int = 0

    def __post_init__(self) -> None:
        if len(self.modes) == 0:
            raise PlannerInputError("camera config: at least one camera mode is needed")
        if not (0 <= self.nominal < len(self.modes)):
            raise PlannerInputError(f"camera config: nominal index {self.nominal} out of range")
        names = [m.name for m in self.modes]
        if len(set(names)) != len(names):
            raise PlannerInputError(f"camera config: duplicate mode names {names}")

    @property
    def ws(self) -> np.ndarray:
        return np.array([m.ws for m in self.modes], dtype=np.float64)

    @property
    def ws0(self) -> float:
        return self.modes[self.nominal].ws

    @property
    def allowed(self) -> tuple[int, ...]:
        """Indices of modes satisfying ws_k >= ws_0, the constraint of eq (8)."""
        return tuple(k for k, m in enumerate(self.modes) if m.ws >= self.ws0)

    @property
    def privacy(self) -> int:
        """The most protective allowed mode (largest ws), used by the SC baseline."""
        return max(self.allowed, key=lambda k: (self.modes[k].ws, -k))


@dataclass(frozen=True)
class TimeBudget:
    """The time budget of eq (3): T_plan = (1 + delta) * T_b, penalty eta >= 1 beyond T_opt = T_b."""

    t_b: float
    delta: float = 0.125
    eta: float = 1.0

    def __post_init__(self) -> None:
        for attr in ("t_b", "delta", "eta"):
            v = getattr(self, attr)
            if not isinstance(v, (int, float)) or not math.isfinite(v):
                raise PlannerInputError(f"time budget: {attr} must be a finite number, got {v!r}")
        if self.t_b < 0:
            raise PlannerInputError(f"time budget: T_b must be >= 0, got {self.t_b}")
        if self.delta < 0:
            raise PlannerInputError(f"time budget: slack delta must be >= 0, got {self.delta}")
        if self.eta < 1:
            raise PlannerInputError(f"time budget: penalty eta must be >= 1 (paper, eq 3), got {self.eta}")

    @property
    def t_plan(self) -> float:
        return (1.0 + self.delta) * self.t_b


def _as_cell(value: Sequence[int], what: str) -> Cell:
    try:
        arr = np.asarray(value)
        if arr.shape != (3,) or not np.all(np.isfinite(arr.astype(float))) or np.any(arr != np.round(arr)):
            raise ValueError
        return (int(arr[0]), int(arr[1]), int(arr[2]))
    except (ValueError, TypeError):
        raise PlannerInputError(f"{what} must be three integers (x, y, z), got {value!r}") from None


@dataclass(frozen=True, eq=False)
class GridWorld:
    """A 3D grid world: obstacles O, private-region centres C with their classes, p_s and p_e.

    obstacles: bool array of shape (X, Y, Z), True where a cell is in O.
    region_centres: int array (N, 3), the cell of each private region's centre c_m.
    region_classes: int array (N,), index into ``risk_classes`` for each region.
    """

    obstacles: np.ndarray
    region_centres: np.ndarray
    region_classes: np.ndarray
    start: Cell
    goal: Cell
    risk_classes: tuple[RiskClass, ...] = DEFAULT_RISK_CLASSES

    def __post_init__(self) -> None:
        obs = np.asarray(self.obstacles)
        if obs.ndim != 3 or min(obs.shape) < 1:
            raise PlannerInputError(f"world: obstacles must be a 3D grid, got shape {obs.shape}")
        object.__setattr__(self, "obstacles", obs.astype(bool))
        centres = np.asarray(self.region_centres, dtype=np.float64).reshape(-1, 3)
        if not np.all(np.isfinite(centres)) or np.any(centres != np.round(centres)):
            raise PlannerInputError("world: region centres must be integer cells")
        centres = centres.astype(np.int64)
        classes = np.asarray(self.region_classes, dtype=np.int64).reshape(-1)
        if len(classes) != len(centres):
            raise PlannerInputError(
                f"world: {len(centres)} region centres but {len(classes)} region classes"
            )
        if len(self.risk_classes) == 0 and len(classes):
            raise PlannerInputError("world: regions given but no risk classes")
        if len(classes) and (classes.min() < 0 or classes.max() >= len(self.risk_classes)):
            raise PlannerInputError("world: a region class index is outside the risk class table")
        shape = np.array(obs.shape)
        if len(centres) and (np.any(centres < 0) or np.any(centres >= shape)):
            bad = centres[np.any((centres < 0) | (centres >= shape), axis=1)][0]
            raise PlannerInputError(f"world: region centre {tuple(bad)} lies outside the grid {obs.shape}")
        object.__setattr__(self, "region_centres", centres)
        object.__setattr__(self, "region_classes", classes)
        start = _as_cell(self.start, "start")
        goal = _as_cell(self.goal, "goal")
        for name, c in (("start", start), ("goal", goal)):
            if not self.in_bounds(c):
                raise PlannerInputError(f"world: {name} {c} lies outside the grid {obs.shape}")
        object.__setattr__(self, "start", start)
        object.__setattr__(self, "goal", goal)
        object.__setattr__(self, "risk_classes", tuple(self.risk_classes))

    @property
    def shape(self) -> tuple[int, int, int]:
        return tuple(self.obstacles.shape)  # type: ignore[return-value]

    @property
    def n_regions(self) -> int:
        return len(self.region_centres)

    def in_bounds(self, c: Sequence[int]) -> bool:
        return all(0 <= int(c[i]) < self.obstacles.shape[i] for i in range(3))

    def check_endpoints(self) -> None:
        """Raise PlannerInputError if start or goal is inside an obstacle."""
        for name, c in (("start", self.start), ("goal", self.goal)):
            if self.obstacles[c]:
                raise PlannerInputError(f"world: {name} {c} is inside an obstacle")

    def with_regions(self, mask: np.ndarray) -> "GridWorld":
        """The same world keeping only the regions where ``mask`` is True (e.g. the prior map)."""
        mask = np.asarray(mask, dtype=bool)
        return GridWorld(
            self.obstacles, self.region_centres[mask], self.region_classes[mask],
            self.start, self.goal, self.risk_classes,
        )


def manhattan(a: Sequence[int], b: Sequence[int]) -> int:
    """l_{i,j} = ||p_i - p_j||_1, the travel time between two cells at v = 1 (Section III.A.2)."""
    return int(abs(int(a[0]) - int(b[0])) + abs(int(a[1]) - int(b[1])) + abs(int(a[2]) - int(b[2])))


def risk_classes_from_mapping(table: Mapping[str, Mapping[str, float]]) -> tuple[RiskClass, ...]:
    """Build a class table from {name: {h, r_low, r_high}} (e.g. parsed from a world file)."""
    out = []
    for name, row in table.items():
        try:
            h, r_low, r_high = float(row["h"]), float(row["r_low"]), float(row["r_high"])
        except KeyError as e:
            raise PlannerInputError(f"risk class {name!r}: missing field {e.args[0]!r}") from None
        except (TypeError, ValueError):
            raise PlannerInputError(f"risk class {name!r}: h, r_low, r_high must be numbers") from None
        out.append(RiskClass(name, h, r_low, r_high))
    return tuple(out)
