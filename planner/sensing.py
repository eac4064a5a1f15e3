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

``camera-detector``: the same view table with the shipped detector's measured rates on it
(``RegionViews.prob``, ``RegionViews.false_alarms``, computed in the world layer from the
detector's sensing table): each region the table lists is detected with its entry's probability,
and false alarms appear at the mode's measured rate per frame, all drawn from one generator
seeded per sensor (an episode's seed: the same seed gives the same draws). A sensor whose traits
say ``false_alarms`` extends the protocol by one attribute: after each ``sense``,
``last_false_alarms`` holds the cells (k, 3) of the believed regions that do not exist which that
frame reported; the grid episode appends them to its knowledge as regions of the world's
(:meth:`planner.model.GridWorld.with_extra_regions`, as the SIL's belief does with a YOLO box the
map lacks), never to the truth it scores with.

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
    #: what it senses is a random draw: built with a ``seed`` (``factory(world, view_radius,
    #: seed=...)``) and from a view table carrying the detector's rates (``RegionViews.prob``)
    draws: bool = False
    #: it reports believed regions that do not exist (``last_false_alarms`` after each ``sense``)
    false_alarms: bool = False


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

    def _cell(self, position) -> tuple[np.ndarray, int]:
        """The grid cell nearest ``position`` (rounded, clipped to the grid) and its flat index."""
        c = np.clip(np.rint(np.asarray(position, dtype=np.float64)).astype(np.int64), 0, self.hi)
        return c, int(np.ravel_multi_index(tuple(c), self.views.shape))

    def sense(self, position, mode: int | None = None) -> np.ndarray:
        _, flat = self._cell(position)
        if mode is None:
            found = [self.views.found(k, flat) for k in range(len(self.views.modes))]
            return np.unique(np.concatenate(found)).astype(np.int64)
        return self.views.found(int(mode), flat).astype(np.int64, copy=True)


class DetectorSensor(ViewsSensor):
    """Calibrated draws on the camera's view table (module docstring): from the cell nearest
    ``position`` in mode ``mode`` (None: every mode), each listed region is detected when a
    uniform draw falls under its entry's probability, and Poisson(rate of the mode) false alarms
    are drawn. A false alarm is placed as the SIL's belief places a box (``scmp_sim.mission.belief``:
    snapped to a building cell): at the obstacle cell of layer 0 nearest the cell below the UAV
    within its 3 x 3 neighbourhood (ties: the first in x, then y order); none there, it is dropped,
    as the SIL drops a box on open ground, and a cell that holds a true region's centre maps onto
    that region (no believed region that does not exist). Several in one frame are one believed
    region. ``seed``: the draws' seed; frame n (the n-th ``sense``) draws from
    ``default_rng([seed, n, flat cell, mode, 0xDE7EC7])``, so the same seed and the same calls give
    the same detections."""

    def __init__(self, world: GridWorld, view_radius: float, seed: int = 0):
        views = world.views
        if not isinstance(views, RegionViews) or views.prob is None or views.false_alarms is None:
            raise PlannerInputError("the camera-detector sensing model needs the detector's measured rates on the "
                                    "world's view table (RegionViews.prob and .false_alarms, from the detector's "
                                    "sensing table); this world has none")
        self.views = views
        self.hi = np.array(views.shape, dtype=np.int64) - 1
        self.obstacles = world.obstacles
        self.region_cells = {tuple(int(v) for v in c) for c in world.region_centres}
        self.seed = int(seed) % (1 << 63)       # numpy seeds are >= 0; a negative seed is a seed too
        #: the cells of the false alarms the last ``sense`` reported, (k, 3)
        self.last_false_alarms = np.zeros((0, 3), dtype=np.int64)
        #: false alarms drawn so far (before cells collapse), and frames sensed
        self.false_alarm_count = 0
        self.frames = 0

    def sense(self, position, mode: int | None = None) -> np.ndarray:
        c, flat = self._cell(position)
        modes = range(len(self.views.modes)) if mode is None else (int(mode),)
        found, n_fa = [], 0
        for k in modes:
            # one generator per (seed, frame, cell, mode): a frame's draws in a mode do not depend
            # on which other modes were asked (mode None is the union of the modes' draws)
            rng = np.random.default_rng([self.seed, self.frames, flat, k, 0xDE7EC7])
            regs = self.views.found(k, flat)
            hit = rng.random(len(regs)) < self.views.found_prob(k, flat)
            found.append(regs[hit])
            n_fa += int(rng.poisson(self.views.false_alarms[k]))
        self.frames += 1
        self.false_alarm_count += n_fa
        cell = self._snap(int(c[0]), int(c[1])) if n_fa else None
        self.last_false_alarms = (np.array([cell], dtype=np.int64) if cell is not None
                                  else np.zeros((0, 3), dtype=np.int64))
        return np.unique(np.concatenate(found)).astype(np.int64)

    def _snap(self, i0: int, j0: int) -> tuple[int, int, int] | None:
        """The building cell a false alarm below (i0, j0) lands on (class docstring), or None."""
        X, Y = self.obstacles.shape[:2]
        best, bd = None, 3
        for di in (-1, 0, 1):
            for dj in (-1, 0, 1):
                i, j = i0 + di, j0 + dj
                if 0 <= i < X and 0 <= j < Y and self.obstacles[i, j, 0] and di * di + dj * dj < bd:
                    best, bd = (i, j, 0), di * di + dj * dj
        return None if best is None or best in self.region_cells else best


#: The grid sensing models: factory(world, view_radius) -> GridSensor.
SENSING_MODELS: Registry[SensingTraits] = Registry("sensing model", PlannerInputError, "--sensing",
                                                    capabilities=SensingTraits)
SENSING_MODELS.register("radius", RadiusSensor, "every region whose centre is within the view radius R, in every "
                        "mode (the paper's grid model)", aliases=("disc",),
                        capabilities=SensingTraits(uses_camera_mode=False))
SENSING_MODELS.register("camera", ViewsSensor, "the regions whose building the mode's frame holds enough of, "
                        "unoccluded and N px across in the detector's input (a city world's view table)",
                        capabilities=SensingTraits(uses_camera_mode=True, needs_views=True))
SENSING_MODELS.register("camera-detector", DetectorSensor, "the camera model's detectable regions, each found with "
                        "the shipped detector's measured probability, and false alarms at its measured rate "
                        "(seeded draws; the detector's sensing table)",
                        capabilities=SensingTraits(uses_camera_mode=True, needs_views=True, draws=True,
                                                   false_alarms=True))

#: The model a mission senses with unless it names another (the paper's; the world layer picks
#: ``camera`` for the camera risk model, see ``scmp_sim.world.risk_model``).
DEFAULT_SENSING = "radius"


def make_sensor(world: GridWorld, view_radius: float, model: str = DEFAULT_SENSING, seed: int = 0) -> GridSensor:
    """A sensor of sensing model ``model`` (:data:`SENSING_MODELS`) on ``world``; ``seed``: its
    draws' seed (only a model whose traits say ``draws`` takes one)."""
    if SENSING_MODELS.capabilities(model).draws:
        return SENSING_MODELS.create(model, world, view_radius, seed=seed)
    return SENSING_MODELS.create(model, world, view_radius)
