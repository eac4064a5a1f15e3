"""The grid sensing registry: which private regions the UAV learns of at a step.

The paper's grid simulation (Section V.B) senses every private region whose centre lies within
the view radius R (Euclidean, in cells) of the UAV, whatever the camera does: the ``disc`` model.
A sensing model is a class built as ``factory(world, view_radius) -> GridSensor`` whose
``sense(position, mode)`` returns the indices of the regions sensed from ``position`` (grid
cells, continuous: cell centres at integers) with the camera in planner mode ``mode`` (an index
into the mission's camera modes; None: not known, e.g. a pose-only frame). The grid episode
(:func:`planner.episode.run_episode`), the grid replay of ``scmp_sim.mission.replay`` and the
SIL oracle (``scmp_sim.sensing.oracle``) all sense through it, so they sense alike.

Other models (what the camera's frustum holds in each mode) reach the planner as data a model
is built from, never as geometry code here.

Imports: numpy, :mod:`.model`, :mod:`.registry`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from .model import GridWorld, PlannerInputError
from .registry import Registry


class GridSensor(Protocol):
    def sense(self, position, mode: int | None = None) -> np.ndarray: ...


@dataclass(frozen=True)
class SensingTraits:
    """uses_camera_mode: what is sensed depends on the camera mode flown (False: the same in
    every mode; ``planner.choices.Choices.sense_in_privacy`` can still switch sensing off in a
    non-nominal mode)."""

    uses_camera_mode: bool


class DiscSensor:
    """View-radius sensing: regions whose centre is within ``view_radius`` cells (Euclidean) of
    the position, in every camera mode."""

    def __init__(self, world: GridWorld, view_radius: float):
        if not (view_radius >= 0):
            raise PlannerInputError(f"view radius must be >= 0 cells, got {view_radius!r}")
        self.centres = world.region_centres.astype(np.float64)
        self.r2 = float(view_radius) ** 2

    def sense(self, position, mode: int | None = None) -> np.ndarray:
        if len(self.centres) == 0:
            return np.zeros(0, dtype=np.int64)
        d2 = np.sum((self.centres - np.asarray(position, dtype=np.float64)) ** 2, axis=1)
        return np.flatnonzero(d2 <= self.r2)


#: The grid sensing models: factory(world, view_radius) -> GridSensor.
SENSING_MODELS: Registry[SensingTraits] = Registry("sensing model", PlannerInputError, capabilities=SensingTraits)
SENSING_MODELS.register("disc", DiscSensor, "every region whose centre is within the view radius R, in every mode "
                        "(the paper's grid model)", capabilities=SensingTraits(uses_camera_mode=False))

#: The model every mission senses with unless it names another.
DEFAULT_SENSING = "disc"


def make_sensor(world: GridWorld, view_radius: float, model: str = DEFAULT_SENSING) -> GridSensor:
    """A sensor of sensing model ``model`` (:data:`SENSING_MODELS`) on ``world``."""
    return SENSING_MODELS.create(model, world, view_radius)
