"""Ground-truth perception: :class:`OraclePerception`, the :class:`perception.api.Perception`
interface answered from the scenario instead of from pixels.

It senses as the grid simulation does, through the same grid sensing model
(:data:`planner.sensing.SENSING_MODELS`, ``sensing``; default the paper's ``disc``: every private
region whose centre cell lies within ``view_radius_cells``, Euclidean in cells, of the camera
becomes known). The camera position (ENU m) is turned into continuous cell coordinates, cell
centres at integers, so a camera at a cell's centre senses exactly what the model's ``sense`` of
that cell returns. Each region is reported once, when first sensed (``report='new'``), or on
every frame it is within range (``report='visible'``). One region is one grid cell, as in the
planner (a two-layer block is two regions); ``track_id`` is the region's index in
``scenario.mission.world``.

It reads only the frame's position and time, never its pixels (``needs_images = False``): a
pose-only frame (``CameraFrame`` without ``rgb``, from a vehicle's telemetry) will do.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from perception.api import RegionUpdate
from perception.localise import GridFrame
from planner.sensing import DEFAULT_SENSING, make_sensor


class OraclePerception:
    """Regions within ``view_radius_cells`` (default the scenario's view radius) of the camera."""

    #: the camera position is all it reads (perception.types.needs_images)
    needs_images = False

    def __init__(self, scenario: Any, view_radius_cells: float | None = None, report: str = "new",
                 snap_to_cell: bool = True, sensing: str = DEFAULT_SENSING) -> None:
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
        self.sensor = make_sensor(world, self.view_radius, sensing)
        self.names = [world.risk_classes[int(k)].name for k in world.region_classes]
        self.first_seen: dict[int, tuple[int, float]] = {}
        self.frame_index = 0

    def visible(self, position_enu) -> np.ndarray:
        """Indices of the regions within the view radius of an ENU position (of its nearest cell
        centre with ``snap_to_cell``, the default)."""
        c = self.grid.continuous_cell(np.asarray(position_enu, dtype=np.float64))
        return self.visible_from_cell(np.round(c) if self.snap_to_cell else c)

    def visible_from_cell(self, cell) -> np.ndarray:
        """Indices of the regions the sensing model senses from a (continuous) cell position."""
        return self.sensor.sense(cell)

    def _update(self, r: int, new: bool) -> RegionUpdate:
        c = tuple(int(v) for v in self.centres[r])
        f, t = self.first_seen[r]
        return RegionUpdate(int(r), self.names[r], self.grid.cell_centre(np.array(c)), c, (c,), f, t, 1.0,
                            "private", 0.0, 1, new)

    def observe_position(self, position_enu, t: float = 0.0) -> list[RegionUpdate]:
        return self._observe(self.visible(position_enu), t)

    def observe_cell(self, cell, t: float = 0.0) -> list[RegionUpdate]:
        return self._observe(self.visible_from_cell(cell), t)

    def observe(self, frame: Any) -> list[RegionUpdate]:
        """Regions newly (or, with report='visible', currently) within range of ``frame.position``."""
        return self.observe_position(frame.position, float(getattr(frame, "t", self.frame_index)))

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
