"""The run's event stream: what a mission publishes and what viewers, logs and recorders read.

Data flows one way: the mission loop (``scmp_sim.mission.loop``) publishes events on an
:class:`EventBus`; subscribers (the JSON-lines flight log, the meshcat view, the static HTML
recorder, the video recorder, the privacy report) receive every event in order and never call
back into the mission. A subscriber that raises is detached and the error is kept in
``EventBus.errors`` (a broken viewer must not crash a flight).

Units: positions local ENU metres in the world's frame, angles radians unless a name says
``_deg``, ``t`` simulated (or vehicle) seconds since the run started, ``step`` the planner's
time step (one grid move per step). Cells are (i, j, k) grid indices.

Every event has ``kind`` (a short name) and ``record()``: a JSON-ready dict (numpy arrays become
lists, camera images are left out: a :class:`FrameCaptured` record keeps the frame's pose and
detections, not its pixels; a :class:`FrameExposed` record the regions a frame saw, their max
px/m and DORI level index, not the visible fractions).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np


def _jsonable(x: Any) -> Any:
    if isinstance(x, np.ndarray):
        return _jsonable(x.tolist())
    if isinstance(x, (np.floating, float)):
        v = float(x)
        return v if math.isfinite(v) else None
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, (np.bool_,)):
        return bool(x)
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if dataclasses.is_dataclass(x) and not isinstance(x, type):
        return {f.name: _jsonable(getattr(x, f.name)) for f in dataclasses.fields(x)}
    return x


def _value(x: Any) -> Any:
    """A property's value, or a method's result where it is one (FrameExposure.level_index)."""
    return x() if callable(x) else x


@dataclass(frozen=True)
class BuildingInfo:
    """A building of the world as viewers draw it: footprint polygon (ENU m, (n, 2)), base and
    roof heights (m), class name ('sparse', 'medium', 'dense', 'commercial', 'obstacle', ...)."""

    index: int
    cls: str
    footprint: np.ndarray
    base_m: float
    height_m: float


@dataclass(frozen=True)
class RegionInfo:
    """A true private region (ground truth, one grid cell as the planner sees it): its index in
    the planner's world, class name, cell, centre (ENU m) and the risk radii r_low / r_high (m)."""

    index: int
    cls: str
    cell: tuple[int, int, int]
    centre: np.ndarray
    r_low_m: float
    r_high_m: float
    known_before_flight: bool
    h: float = float("nan")       # harmful impact h_m of its class (eq 1), for per-region risk


@dataclass(frozen=True)
class RunStarted:
    """First event of a run: what is flown where.

    grid: shape (nx, ny, nz), cell size (m), origin (ENU m of cell (0, 0, 0)'s corner);
    reference: (n+1, 3) reference path cells; budget_steps: T_plan; camera_modes: the planner's
    mode names by index (0 = nominal)."""

    t: float
    world: str
    planner: str
    perception: str
    seed: int
    grid_shape: tuple[int, int, int]
    cell_size_m: float
    grid_origin: np.ndarray
    start_cell: tuple[int, int, int]
    goal_cell: tuple[int, int, int]
    budget_steps: int
    cruise_speed_m_s: float
    camera_modes: tuple[str, ...]
    reference: np.ndarray
    buildings: tuple[BuildingInfo, ...] = ()
    regions: tuple[RegionInfo, ...] = ()
    camera_ws: tuple[float, ...] = ()     # the planner's ||ws|| per camera mode (eq 1), same order
    step_seconds: float = float("nan")    # cell size / cruise speed: one planning step's nominal time
    settings: dict = field(default_factory=dict)   # the mission loop's settings (mission.MissionConfig)
    #: the risk model the planner planned with: "sphere" (eq 1) or "camera" (Scenario.risk_model);
    #: "" where the publisher does not say (the grid replay)
    risk_model: str = ""
    kind: str = "run_started"


@dataclass(frozen=True)
class PoseSample:
    """The vehicle's state, sampled at the loop's pose rate (and at every planning step)."""

    t: float
    position: np.ndarray
    velocity: np.ndarray
    attitude: np.ndarray          # quaternion x, y, z, w
    gimbal_pitch: float
    gimbal_yaw: float
    camera_mode: str
    risk: float                   # risk accrued so far (eq 3 sum, true regions, actual camera modes)
    phase: str                    # planner phase of the segment being flown: reference|phase1|phase2|full|hold
    kind: str = "pose"


@dataclass(frozen=True, eq=False)
class FrameCaptured:
    """A camera frame went through perception. ``frame`` (a scmp_sim.vehicle.CameraFrame) is for
    live subscribers (video, meshcat) and is not in ``record()``; detections are BoxDetection."""

    t: float
    step: int
    frame: Any
    detections: tuple = ()
    kind: str = "frame"

    def record(self) -> dict:
        f = self.frame
        return {"kind": self.kind, "t": _jsonable(self.t), "step": self.step,
                "camera_position": _jsonable(getattr(f, "position", None)),
                "camera_rotation": _jsonable(getattr(f, "rotation", None)),
                "size": None if f is None or getattr(f, "rgb", None) is None else list(f.rgb.shape[1::-1]),
                "detections": _jsonable(list(self.detections))}


@dataclass(frozen=True, eq=False)
class FrameExposed:
    """The measured privacy exposure of a frame with pixels (published right after its
    :class:`FrameCaptured`): ``exposure`` is a
    :class:`scmp_sim.sensing.exposure_meter.FrameExposure` (which private areas the frame saw,
    their pixel density in px/m at the recorded resolution of the camera mode flown, and the
    highest DORI level each reached). Its ``record()`` is compact, one short line per frame in
    the flight log: the mode, the level names, and per region seen its id (the planner's region
    index), its max px/m (2 decimals) and its highest level index (-1: seen, below the first
    level). The areas' visible fractions stay on the live event."""

    t: float
    step: int
    exposure: Any
    kind: str = "exposure"

    def record(self) -> dict:
        x = self.exposure
        return {"kind": self.kind, "t": _jsonable(self.t), "step": self.step, "mode": str(x.mode),
                "levels": [str(v) for v in x.levels],
                "regions": [int(r) for r in np.asarray(x.regions)],
                "max_px_per_m": [None if not math.isfinite(v) else round(float(v), 2)
                                 for v in np.asarray(x.max_px_per_m, dtype=np.float64)],
                "level": [int(v) for v in np.asarray(_value(x.level_index))]}


@dataclass(frozen=True)
class MapUpdate:
    """The known map changed: region updates from perception (perception.api.RegionUpdate)
    and the planner-region indices that became known (``known_regions``) and the cells that
    became obstacles (``obstacle_cells``)."""

    t: float
    step: int
    updates: tuple = ()
    known_regions: tuple[int, ...] = ()
    obstacle_cells: tuple[tuple[int, int, int], ...] = ()
    #: known_regions that match no true region (a detection of another class, or of a building
    #: that is not private): (planner index, cell, class name) each. Indices >= the number of true
    #: regions belong to the planner's belief only.
    extra_regions: tuple = ()
    #: private detections that fell on no building cell of the map and were dropped
    dropped: int = 0
    kind: str = "map_update"


@dataclass(frozen=True)
class PlanChanged:
    """The trajectory still to fly changed. phase: 'reference' (the first plan), 'phase1'
    (a risky segment replaced by a risk-free detour, eq 7), 'phase2' (camera reconfigured on a
    segment, eq 8), 'full' (a full-horizon re-solve), 'sc' (camera-only change), 'abort'.
    cells: (n+1, 3) from the current cell to the goal; modes: (n+1,) camera mode index per cell."""

    t: float
    step: int
    phase: str
    cells: np.ndarray
    modes: np.ndarray
    detail: str = ""
    kind: str = "plan"


@dataclass(frozen=True)
class CameraModeChanged:
    t: float
    step: int
    mode: str
    previous: str
    kind: str = "camera_mode"


@dataclass(frozen=True)
class StepArrived:
    """The vehicle reached a grid cell (one planning step). risk_step: risk accrued on this step
    (true regions, the camera mode flown); risk_total: so far."""

    t: float
    step: int
    cell: tuple[int, int, int]
    position: np.ndarray
    camera_mode: str
    risk_step: float
    risk_total: float
    mode_index: int = 0          # planner camera-mode index flown into this cell (0 = nominal)
    inside: bool = False         # within some true region's r_high sphere (intrusion)
    #: stencil (camera-model) worlds: the per-region split of risk_step, ((region, risk), ...)
    region_risk: tuple = ()
    kind: str = "step"


@dataclass(frozen=True)
class VehicleNote:
    """A vehicle event (scmp_sim.vehicle.VehicleEvent: crash, takeoff, landed, limit, failsafe...)."""

    t: float
    event: str
    detail: str
    position: np.ndarray = field(default_factory=lambda: np.zeros(3))
    kind: str = "vehicle"


@dataclass(frozen=True)
class RunEnded:
    """Last event: status in {'goal', 'collision', 'timeout', 'infeasible', 'aborted', 'error'}
    and the run summary (the dict written to summary.json)."""

    t: float
    status: str
    detail: str
    summary: dict
    kind: str = "run_ended"


Event = Any  # one of the dataclasses above


def record(event: Event) -> dict:
    """The JSON-ready record of an event (``kind`` first)."""
    own = getattr(event, "record", None)
    if callable(own):
        return own()
    d = _jsonable(event)
    return {"kind": d.pop("kind"), **d}


class EventBus:
    """Publish events to subscribers, in order. A subscriber is a callable taking one event (or
    an object with ``on_event(event)``; ``close()`` is called by :meth:`close` when it has one)."""

    def __init__(self) -> None:
        self._subs: list[Any] = []
        self.errors: list[str] = []

    def subscribe(self, sub: Callable[[Event], None] | Any) -> None:
        self._subs.append(sub)

    def publish(self, event: Event) -> None:
        for sub in list(self._subs):
            fn = sub if callable(sub) and not hasattr(sub, "on_event") else sub.on_event
            try:
                fn(event)
            except Exception as e:  # a viewer's bug must not crash the flight
                self._subs.remove(sub)
                self.errors.append(f"{type(sub).__name__} detached after {type(e).__name__}: {e}")

    def close(self) -> None:
        for sub in self._subs:
            c = getattr(sub, "close", None)
            if callable(c):
                try:
                    c()
                except Exception as e:
                    self.errors.append(f"{type(sub).__name__}.close failed: {type(e).__name__}: {e}")
        self._subs = []

