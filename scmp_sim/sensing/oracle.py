"""Ground-truth perception: :class:`OraclePerception`, the :class:`perception.api.Perception`
interface answered from the scenario instead of from pixels.

It senses as the grid simulation does, through the same grid sensing model
(:data:`planner.sensing.SENSING_MODELS`, ``sensing``; default the mission's, ``camera`` under the
camera risk model: the regions whose building the frame's camera mode can find, and the paper's
``radius`` under the sphere model: every private region whose centre cell lies within
``view_radius_cells``, Euclidean in cells, of the camera). A model that depends on the camera
mode is given the frame's: the planner mode whose gimbal direction (pitch, world yaw) is nearest
the frame's optical axis, and among modes of one direction the one recorded at the frame's width
(``reduced`` and ``nominal`` are both nadir); None where the scenario has no physical modes. The camera position (ENU m) is turned into continuous cell coordinates, cell
centres at integers, so a camera at a cell's centre senses exactly what the model's ``sense`` of
that cell returns. Each region is reported once, when first sensed (``report='new'``), or on
every frame it is within range (``report='visible'``). One region is one grid cell, as in the
planner (a two-layer block is two regions); ``track_id`` is the region's index in
``scenario.mission.world``.

It reads only the frame's position and time, never its pixels (``needs_images = False``): a
pose-only frame (``CameraFrame`` without ``rgb``, from a vehicle's telemetry) will do.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from perception.api import RegionUpdate
from perception.localise import GridFrame
from planner.sensing import SENSING_MODELS, make_sensor


class OraclePerception:
    """The regions the grid sensing model senses from the camera's cell (and, for a model that
    depends on it, the frame's camera mode); ``view_radius_cells``: the ``radius`` model's R
    (default the scenario's view radius)."""

    #: the camera's pose is all it reads (perception.types.needs_images)
    needs_images = False

    def __init__(self, scenario: Any, view_radius_cells: float | None = None, report: str = "new",
                 snap_to_cell: bool = True, sensing: str | None = None) -> None:
        if report not in ("new", "visible"):
            raise ValueError(f"report must be 'new' or 'visible', got {report!r}")
        world = scenario.mission.world
        self.world = world
        self.view_radius = float(scenario.view_radius if view_radius_cells is None else view_radius_cells)
        self.report = report
        # sense from the nearest cell centre, as the grid model does (planner.episode):
        # a camera a few decimetres off the centre (telemetry, braking) must not see a region
        # at the edge of the view radius a step earlier or later
        self.snap_to_cell = bool(snap_to_cell)
        grid = getattr(scenario, "grid", None)
        if grid is not None:
            self.grid = GridFrame.from_spec(grid.spec)
        else:                                     # pure grid worlds: cell (0, 0, 0) at the origin
            self.grid = GridFrame(0.0, 0.0, float(scenario.cell_size), tuple(world.shape))
        self.centres = np.asarray(world.region_centres, dtype=np.int64).reshape(-1, 3)
        name = scenario.mission.sensing if sensing is None else sensing
        self.sensor = make_sensor(world, self.view_radius, name)
        self.by_mode = SENSING_MODELS.capabilities(name).uses_camera_mode
        cr = getattr(scenario, "camera_risk", None)
        modes = tuple(cr.modes) if cr is not None else ()
        #: per planner mode: the optical axis (ENU unit vector) and the recorded width (px)
        self.mode_axes = np.array([[math.cos(math.radians(m.pitch_deg)) * math.cos(math.radians(m.yaw_deg)),
                                    math.cos(math.radians(m.pitch_deg)) * math.sin(math.radians(m.yaw_deg)),
                                    math.sin(math.radians(m.pitch_deg))] for m in modes]).reshape(-1, 3)
        self.mode_widths = np.array([m.resolution[0] for m in modes], dtype=np.int64)
        self.names = [world.risk_classes[int(k)].name for k in world.region_classes]
        self.first_seen: dict[int, tuple[int, float]] = {}
        self.frame_index = 0

    def visible(self, position_enu, mode: int | None = None) -> np.ndarray:
        """Indices of the regions the sensing model senses from an ENU position (from its nearest
        cell centre with ``snap_to_cell``, the default) in planner mode ``mode``."""
        c = self.grid.continuous_cell(np.asarray(position_enu, dtype=np.float64))
        return self.visible_from_cell(np.round(c) if self.snap_to_cell else c, mode)

    def visible_from_cell(self, cell, mode: int | None = None) -> np.ndarray:
        """Indices of the regions the sensing model senses from a (continuous) cell position in
        planner mode ``mode`` (None: not known)."""
        return self.sensor.sense(cell, mode)

    def mode_of(self, frame: Any) -> int | None:
        """The planner mode a frame was taken in (module docstring), None if it cannot be told."""
        rot = getattr(frame, "rotation", None)
        if not self.by_mode or rot is None or not len(self.mode_axes):
            return None
        axis = np.asarray(rot, dtype=np.float64)[:, 2]
        cos = self.mode_axes @ (axis / max(float(np.linalg.norm(axis)), 1e-12))
        near = np.flatnonzero(cos >= cos.max() - 1e-3)
        width = getattr(getattr(frame, "intrinsics", None), "width", None)
        same = [int(k) for k in near if self.mode_widths[k] == width]
        return same[0] if same else int(near[0])

    def _update(self, r: int, new: bool) -> RegionUpdate:
        c = tuple(int(v) for v in self.centres[r])
        f, t = self.first_seen[r]
        return RegionUpdate(int(r), self.names[r], self.grid.cell_centre(np.array(c)), c, (c,), f, t, 1.0,
                            "private", 0.0, 1, new)

    def observe_position(self, position_enu, t: float = 0.0, mode: int | None = None) -> list[RegionUpdate]:
        return self._observe(self.visible(position_enu, mode), t)

    def observe_cell(self, cell, t: float = 0.0, mode: int | None = None) -> list[RegionUpdate]:
        return self._observe(self.visible_from_cell(cell, mode), t)

    def observe(self, frame: Any) -> list[RegionUpdate]:
        """Regions newly (or, with report='visible', currently) sensed from ``frame.position`` in
        the frame's camera mode (:meth:`mode_of`)."""
        return self.observe_position(frame.position, float(getattr(frame, "t", self.frame_index)),
                                     self.mode_of(frame))

    def _observe(self, idx: np.ndarray, t: float) -> list[RegionUpdate]:
        out = []
        for r in idx.tolist():
            new = r not in self.first_seen
            if new:
                self.first_seen[r] = (self.frame_index, float(t))
            if new or self.report == "visible":
                out.append(self._update(r, new))
        self.frame_index += 1
        return out

    def regions(self) -> list[RegionUpdate]:
        """Every region sensed so far."""
        return [self._update(r, False) for r in sorted(self.first_seen)]
