"""The ``Vehicle`` protocol: what the mission code asks of an aircraft, simulated or real.

Frames and units: positions are local ENU metres (east, north, up) in the world's frame
(``scmp_sim.world.geo.GeoFrame``), velocities m/s, angles radians unless a name says ``_deg``,
time seconds since the vehicle started. Attitude is a quaternion (x, y, z, w), body frame
FLU (x forward, y left, z up). No PyBullet (or MAVLink) types cross this interface: the
simulator (``scmp_sim.sim.vehicle.SimVehicle``) and the MAVLink link implement it alike.

A vehicle may have no camera images (a MAVLink aircraft flown without a video stream): it says
so with ``has_camera = False`` and then gives :meth:`pose_frame` instead of :meth:`capture`.
Both members are optional (:func:`has_camera` reads the attribute, default True: a vehicle that
does not say otherwise captures images), so the protocol's required verbs stay the same.

What every vehicle implements alike lives here once: :func:`fly_to_cell` (``goto_cell``) and
:class:`Listeners` (``add_listener`` / ``remove_listener`` and calling the due ones).

Imports: numpy, :mod:`scmp_sim.errors`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable, Protocol, Sequence, runtime_checkable

import numpy as np

from scmp_sim.errors import UserError


class VehicleError(UserError, RuntimeError):
    """A command the vehicle cannot carry out (not armed, out of limits, crashed). One line."""


@dataclass(frozen=True)
class VehicleState:
    t: float                      # s
    position: np.ndarray          # (3,) ENU m
    velocity: np.ndarray          # (3,) ENU m/s
    attitude: np.ndarray          # (4,) quaternion x, y, z, w (body FLU -> ENU)
    angular_velocity: np.ndarray  # (3,) body rad/s
    rotor_speeds: np.ndarray      # (n,) rad/s
    gimbal_pitch: float           # rad, 0 = level, negative = looking down
    gimbal_yaw: float             # rad, relative to the body's heading
    armed: bool
    airborne: bool
    crashed: bool

    @property
    def yaw(self) -> float:
        x, y, z, w = self.attitude
        return float(np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z)))


@dataclass(frozen=True)
class CameraIntrinsics:
    """Pinhole model: pixel (u, v) = (fx X/Z + cx, fy Y/Z + cy) in the camera's optical frame
    (x right, y down, z forward)."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    hfov_deg: float
    near: float
    far: float

    @staticmethod
    def from_fov(width: int, height: int, hfov_deg: float, near: float = 0.1, far: float = 500.0) -> "CameraIntrinsics":
        fx = (width / 2) / np.tan(np.radians(hfov_deg) / 2)
        return CameraIntrinsics(width, height, float(fx), float(fx), width / 2, height / 2, hfov_deg, near, far)

    @property
    def vfov_deg(self) -> float:
        return float(np.degrees(2 * np.arctan((self.height / 2) / self.fy)))

    def matrix(self) -> np.ndarray:
        return np.array([[self.fx, 0, self.cx], [0, self.fy, self.cy], [0, 0, 1.0]])


@dataclass(frozen=True, eq=False)
class CameraFrame:
    """One captured frame and where it was taken from.

    rgb: (H, W, 3) uint8, or None for a *pose-only* frame (where the camera was and how it
    looked, no pixels: ``Vehicle.pose_frame()``, what a perception that needs no images, the
    oracle, senses from); depth: (H, W) metres along the optical axis (inf for sky);
    segmentation: (H, W) int32 building index into the city, or a label of
    :mod:`scmp_sim.vehicle.segmentation` (-1 none / sky, -2 ground, -3 the UAV, -4 clutter), or
    None where the source has none (a real camera); position: camera centre ENU m;
    rotation: (3, 3) camera optical frame -> ENU; intrinsics: the camera's (of the resolution
    it would capture at, for a pose-only frame).
    """

    t: float
    rgb: np.ndarray | None
    depth: np.ndarray | None
    segmentation: np.ndarray | None
    position: np.ndarray
    rotation: np.ndarray
    intrinsics: CameraIntrinsics
    renderer: str = ""

    @property
    def has_pixels(self) -> bool:
        """False for a pose-only frame (no ``rgb``)."""
        return self.rgb is not None

    def ray(self, u: float, v: float) -> np.ndarray:
        """Unit ENU direction of the ray through pixel (u, v)."""
        k = self.intrinsics
        d = np.array([(u - k.cx) / k.fx, (v - k.cy) / k.fy, 1.0])
        d = self.rotation @ d
        return d / np.linalg.norm(d)

    def unproject(self, u: int, v: int) -> np.ndarray:
        """ENU point seen at pixel (u, v), from the depth image."""
        if self.depth is None:
            raise VehicleError("this frame has no depth image")
        k = self.intrinsics
        z = float(self.depth[v, u])
        p = np.array([(u + 0.5 - k.cx) / k.fx * z, (v + 0.5 - k.cy) / k.fy * z, z])
        return self.position + self.rotation @ p


@dataclass(frozen=True)
class VehicleEvent:
    """Something that happened, detail one line. kind: 'crash', 'takeoff', 'landed', 'limit' (a
    command saturated or refused, e.g. a geofence), and over MAVLink also 'link' (the vehicle's
    heartbeat was lost or came back), 'failsafe' (the vehicle entered its failsafe) and 'mode'
    (the vehicle changed flight mode)."""

    t: float
    kind: str
    detail: str
    position: np.ndarray = field(default_factory=lambda: np.zeros(3))


@runtime_checkable
class Vehicle(Protocol):
    """Commands block until done (or ``timeout_s`` passes) and return whether they succeeded."""

    def arm(self) -> None: ...

    def takeoff(self, altitude_m: float, timeout_s: float = 30.0) -> bool: ...

    def goto(self, position: Sequence[float], speed_m_s: float | None = None, yaw: float | None = None,
             tolerance_m: float = 0.3, timeout_s: float = 120.0) -> bool: ...

    def goto_cell(self, cell: Sequence[int], speed_m_s: float | None = None, timeout_s: float = 120.0) -> bool: ...

    def set_velocity(self, velocity: Sequence[float], yaw_rate: float = 0.0, duration_s: float = 0.0) -> None: ...

    def set_gimbal(self, pitch_deg: float, yaw_deg: float = 0.0, wait: bool = True) -> bool: ...

    def set_camera_mode(self, mode: str) -> None: ...

    def state(self) -> VehicleState: ...

    def capture(self) -> CameraFrame:
        """The next camera frame with its pose (a vehicle with ``has_camera`` False raises
        VehicleError: use its ``pose_frame()``)."""

    def land(self, timeout_s: float | None = None) -> bool: ...

    def events(self) -> list[VehicleEvent]: ...

    def add_listener(self, callback: Callable[[VehicleState], None], hz: float) -> None:
        """Telemetry: ``callback(state)`` about every 1/hz seconds while commands run."""

    def remove_listener(self, callback: Callable[[VehicleState], None]) -> None: ...

    def close(self) -> None: ...

    # optional (not checked by isinstance): ``has_camera: bool`` (default True) and, where it is
    # False, ``pose_frame() -> CameraFrame``: the camera's pose now, rgb None


def has_camera(vehicle) -> bool:
    """Whether ``vehicle.capture()`` gives camera images: a vehicle says otherwise with
    ``has_camera = False`` (MavlinkVehicle without a video source); default True."""
    return bool(getattr(vehicle, "has_camera", True))


class Listeners:
    """A vehicle's telemetry listeners (``add_listener`` / ``remove_listener``): each callback is
    due every 1/hz seconds of the vehicle's own clock (simulated or the autopilot's boot time),
    and a late one is called once, its next time moved past ``now`` on its own grid of periods.
    Falsy when there are none, so a vehicle's step loop can skip it cheaply."""

    def __init__(self) -> None:
        self._items: list[list] = []     # [callback, period_s, next_t]

    def __bool__(self) -> bool:
        return bool(self._items)

    def add(self, callback: Callable[[VehicleState], None], hz: float, now: float) -> None:
        """Call ``callback(state)`` about every 1/``hz`` s from ``now`` (s); VehicleError (one
        line) for a rate that is not a finite number > 0 Hz."""
        if not (hz > 0 and math.isfinite(hz)):
            raise VehicleError(f"listener rate must be > 0 Hz, got {hz!r}")
        self._items.append([callback, 1.0 / float(hz), now])

    def remove(self, callback: Callable[[VehicleState], None]) -> None:
        self._items = [l for l in self._items if l[0] is not callback]

    def next_due(self) -> float:
        """The vehicle time (s) at which the next listener is due (there must be one)."""
        return min(l[2] for l in self._items)

    def notify(self, now: float, state: Callable[[], VehicleState]) -> None:
        """Call every listener due at vehicle time ``now`` (s) with one ``state()``."""
        due = [l for l in self._items if now + 1e-9 >= l[2]]
        if not due:
            return
        st = state()
        for l in due:
            l[2] += l[1] * max(1, math.floor((now + 1e-9 - l[2]) / l[1]) + 1)
            l[0](st)


def fly_to_cell(vehicle, cell: Sequence[int], speed_m_s: float | None = None, timeout_s: float = 120.0,
                tolerance_m: float = 0.3) -> bool:
    """``vehicle.goto_cell`` for every vehicle: fly to the centre of grid cell ``cell`` (i, j, k)
    of ``vehicle.grid`` (the world's ``GridMap``, or None), within ``tolerance_m`` metres, at
    ``speed_m_s`` (None: the vehicle's cruise speed), giving up after ``timeout_s`` seconds;
    returns whether it arrived. VehicleError (one line) when the vehicle has no grid or the cell
    lies outside it."""
    grid = vehicle.grid
    if grid is None:
        raise VehicleError(f"this vehicle has no grid: give {type(vehicle).__name__}(grid=...) to fly to cells")
    c = tuple(int(v) for v in cell)
    if not all(0 <= c[i] < grid.shape[i] for i in range(3)):
        raise VehicleError(f"cell {c} lies outside the grid {grid.shape}")
    return vehicle.goto(grid.cell_centre_local(c), speed_m_s, None, tolerance_m, timeout_s)
