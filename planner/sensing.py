"""The grid sensing registry: which private regions the UAV learns of at a step.

The paper's grid simulation (Section V.B) senses every private region whose centre lies within
the view radius R (Euclidean, in cells) of the UAV, whatever the camera does: the ``radius`` model
(``disc`` is its old name, kept as an alias). ``camera``: the regions whose building the camera's
frame in that mode holds enough of, unoccluded and large enough in the detector's input; the
geometry is ``scmp_sim.world.camera_sensing``'s, handed in as data (``GridWorld.views``, a
:class:`planner.model.RegionViews`), so this model only looks it up. A sensing model is a class built as ``factory(world, view_radius) -> GridSensor`` whose
``sense(position, mode)`` returns the indices of the regions sensed from ``position`` (grid
cells, continuous: cell centres at integers) with the camera in planner mode ``mode`` (an index
into the mission's camera modes; None: not known, e.g. a pose-only frame). The grid episode
(:func:`planner.episode.run_episode`), the grid replay of ``scmp_sim.mission.replay`` and the
SIL oracle (``scmp_sim.sensing.oracle``) all sense through it, so they sense alike.

Other models (what the camera's frustum holds in each mode) reach the planner as data a model
is built from, never as geometry code here: an entry whose traits say ``needs_views`` is built
from ``world.views``, and a world without them is its one-line error.

Imports: numpy, :mod:`.model`, :mod:`.registry`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from .model import GridWorld, PlannerInputError, RegionViews
from .registry import Registry


class GridSensor(Protocol):
    def sense(self, position, mode: int | None = None) -> np.ndarray: ...


@dataclass(frozen=True)
class SensingTraits:
    """uses_camera_mode: what is sensed depends on the camera mode flown (False: the same in
    every mode; ``planner.choices.Choices.sense_in_privacy`` can still switch sensing off in a
    non-nominal mode)."""

    uses_camera_mode: bool
    #: it is built from the world's :class:`~planner.model.RegionViews` (``GridWorld.views``),
    #: computed outside the planner from a city and the physical camera modes
    needs_views: bool = False


class RadiusSensor:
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


#: The paper's model under its former name.
DiscSensor = RadiusSensor


class ViewsSensor:
    """Sensing from a precomputed :class:`~planner.model.RegionViews` table (``world.views``):
    the regions the table lists for the cell nearest ``position`` (rounded, clipped to the grid)
    in camera mode ``mode``; ``mode`` None (not known): those of any mode. ``view_radius`` is
    not used (the geometry decided what is in view); it is taken so every model is built alike."""

    def __init__(self, world: GridWorld, view_radius: float):
        views = world.views
        if not isinstance(views, RegionViews):
            raise PlannerInputError("the camera sensing model needs the world's per-mode view table (GridWorld.views, "
                                    "computed from a city and the physical camera modes); this world has none")
        self.views = views
        self.hi = np.array(views.shape, dtype=np.int64) - 1

    def sense(self, position, mode: int | None = None) -> np.ndarray:
        c = np.clip(np.rint(np.asarray(position, dtype=np.float64)).astype(np.int64), 0, self.hi)
        flat = int(np.ravel_multi_index(tuple(c), self.views.shape))
        if mode is None:
            found = [self.views.found(k, flat) for k in range(len(self.views.modes))]
            return np.unique(np.concatenate(found)).astype(np.int64)
        return self.views.found(int(mode), flat).astype(np.int64, copy=True)


#: The grid sensing models: factory(world, view_radius) -> GridSensor.
SENSING_MODELS: Registry[SensingTraits] = Registry("sensing model", PlannerInputError, "--sensing",
                                                    capabilities=SensingTraits)
SENSING_MODELS.register("radius", RadiusSensor, "every region whose centre is within the view radius R, in every "
                        "mode (the paper's grid model)", aliases=("disc",),
                        capabilities=SensingTraits(uses_camera_mode=False))
SENSING_MODELS.register("camera", ViewsSensor, "the regions whose building the mode's frame holds enough of, "
                        "unoccluded and N px across in the detector's input (a city world's view table)",
                        capabilities=SensingTraits(uses_camera_mode=True, needs_views=True))

#: The model a mission senses with unless it names another (the paper's; the world layer picks
#: ``camera`` for the camera risk model, see ``scmp_sim.world.risk_model``).
DEFAULT_SENSING = "radius"


def make_sensor(world: GridWorld, view_radius: float, model: str = DEFAULT_SENSING) -> GridSensor:
    """A sensor of sensing model ``model`` (:data:`SENSING_MODELS`) on ``world``."""
    return SENSING_MODELS.create(model, world, view_radius)
