"""Kinematic model of the Zenmuse Z3 gimbal: rate-limited pitch and yaw, and the camera pose.

Angles are in degrees in this module's API (``command``, ``pitch_deg``, ``yaw_deg``; the
limits and rate of ``[gimbal]`` in assets/m100/params.toml are in degrees too); ``pitch`` and
``yaw`` give radians, as :class:`scmp_sim.vehicle.VehicleState` wants them.

Conventions (body frame FLU: x forward, y left, z up):

* yaw is about the body z axis, positive to the left (counter-clockwise seen from above);
* pitch is about the yawed y axis, positive looking up, -90 deg straight down;
* at (pitch, yaw) = (0, 0) the optical axis is the body +x axis, image right = body -y,
  image down = body -z.

The gimbal is a stop-limited pan (no slip ring): yaw moves linearly within its +-320 deg, it
never wraps, so a move from +300 to -300 deg turns 600 deg the long way through 0.

The camera centre sits at ``mount_offset_m`` in the body frame (the gimbal's rotation centre;
the optical centre's small offset from it is neglected).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

#: Camera optical frame (x right, y down, z forward) -> FLU at zero gimbal angles: columns are
#: the optical axes in FLU: x_opt = -y_flu, y_opt = -z_flu, z_opt = +x_flu.
OPTICAL_TO_FLU = np.array([[0.0, 0.0, 1.0],
                           [-1.0, 0.0, 0.0],
                           [0.0, -1.0, 0.0]])


def quat_to_matrix(q) -> np.ndarray:
    """Rotation matrix of a unit quaternion (x, y, z, w) (normalised here)."""
    x, y, z, w = (float(v) for v in q)
    n = math.sqrt(x * x + y * y + z * z + w * w)
    if not n > 0:
        raise ValueError(f"zero quaternion {q!r}")
    x, y, z, w = x / n, y / n, z / n, w / n
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def rot_z(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rot_y(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def gimbal_rotation(pitch_rad: float, yaw_rad: float) -> np.ndarray:
    """Camera optical frame -> body FLU at the given gimbal angles.

    Rz(yaw) Ry(-pitch) OPTICAL_TO_FLU: a right-handed turn about +y tips +x down, so looking up
    (positive pitch) is a turn by -pitch.
    """
    return rot_z(yaw_rad) @ rot_y(-pitch_rad) @ OPTICAL_TO_FLU


def _gimbal_params(params):
    """Accept an Airframe (uses .gimbal) or the Gimbal parameter dataclass itself."""
    return getattr(params, "gimbal", params)


@dataclass(frozen=True)
class GimbalCommand:
    """The last command: as asked and as clipped to the limits; ``limited``: whether it was."""

    pitch_asked_deg: float
    yaw_asked_deg: float
    pitch_deg: float
    yaw_deg: float
    limited: bool


class Gimbal:
    """Rate-limited kinematic pitch/yaw gimbal.

    ``Gimbal(params)``: params is an :class:`~scmp_sim.sim.airframe.Airframe` or its ``.gimbal``
    (pitch_min/max_deg, yaw_min/max_deg, max_rate_deg_s, mount_offset_m). Starts level and
    centred (0, 0) unless told otherwise.

    ``command(pitch_deg, yaw_deg)`` sets the target, clipped to the limits; an out-of-range
    command saturates, sets ``limit`` (True until the next in-range command) and returns False.
    ``step(dt)`` moves each axis toward its target by at most ``max_rate_deg_s * dt``.
    ``reached``: both axes at their targets (within ``tolerance_deg``).
    """

    def __init__(self, params, pitch_deg: float = 0.0, yaw_deg: float = 0.0, tolerance_deg: float = 1e-6) -> None:
        g = _gimbal_params(params)
        self.pitch_min_deg = float(g.pitch_min_deg)
        self.pitch_max_deg = float(g.pitch_max_deg)
        self.yaw_min_deg = float(g.yaw_min_deg)
        self.yaw_max_deg = float(g.yaw_max_deg)
        self.max_rate_deg_s = float(g.max_rate_deg_s)
        self.mount_offset = np.asarray(g.mount_offset_m, dtype=float).reshape(3)
        if not (self.pitch_min_deg <= self.pitch_max_deg and self.yaw_min_deg <= self.yaw_max_deg):
            raise ValueError("gimbal limits: min must not exceed max")
        if not (math.isfinite(self.max_rate_deg_s) and self.max_rate_deg_s > 0):
            raise ValueError(f"gimbal max_rate_deg_s must be > 0, got {self.max_rate_deg_s!r}")
        self.tolerance_deg = float(tolerance_deg)
        self._pitch = self._clip_pitch(float(pitch_deg))
        self._yaw = self._clip_yaw(float(yaw_deg))
        self._target = (self._pitch, self._yaw)
        self.limit = False
        self.last_command: GimbalCommand | None = None
        self.t = 0.0

    # --- limits ---------------------------------------------------------------------------
    def _clip_pitch(self, v: float) -> float:
        return min(max(v, self.pitch_min_deg), self.pitch_max_deg)

    def _clip_yaw(self, v: float) -> float:
        return min(max(v, self.yaw_min_deg), self.yaw_max_deg)

    # --- commands -------------------------------------------------------------------------
    def command(self, pitch_deg: float, yaw_deg: float | None = None) -> bool:
        """Target angles in degrees (yaw relative to the body; None keeps the current target).
        Returns True if within the limits; False if saturated (``limit`` is then True)."""
        p = float(pitch_deg)
        y = float(self._target[1] if yaw_deg is None else yaw_deg)
        if not (math.isfinite(p) and math.isfinite(y)):
            raise ValueError(f"gimbal command must be finite, got pitch {pitch_deg!r}, yaw {yaw_deg!r}")
        pc, yc = self._clip_pitch(p), self._clip_yaw(y)
        limited = (pc != p) or (yc != y)
        self._target = (pc, yc)
        self.limit = limited
        self.last_command = GimbalCommand(p, y, pc, yc, limited)
        return not limited

    def command_rad(self, pitch_rad: float, yaw_rad: float | None = None) -> bool:
        """:meth:`command` in radians."""
        return self.command(math.degrees(pitch_rad), None if yaw_rad is None else math.degrees(yaw_rad))

    def step(self, dt: float) -> None:
        """Advance ``dt`` seconds: each axis moves toward its target at most max_rate * dt."""
        dt = float(dt)
        if dt < 0 or not math.isfinite(dt):
            raise ValueError(f"dt must be >= 0, got {dt!r}")
        d = self.max_rate_deg_s * dt
        tp, ty = self._target
        self._pitch += min(max(tp - self._pitch, -d), d)
        self._yaw += min(max(ty - self._yaw, -d), d)
        self.t += dt

    def time_to_reach(self) -> float:
        """Seconds until both axes reach their targets at the rate limit."""
        tp, ty = self._target
        return max(abs(tp - self._pitch), abs(ty - self._yaw)) / self.max_rate_deg_s

    @property
    def reached(self) -> bool:
        tp, ty = self._target
        return abs(tp - self._pitch) <= self.tolerance_deg and abs(ty - self._yaw) <= self.tolerance_deg

    # --- state ----------------------------------------------------------------------------
    @property
    def pitch_deg(self) -> float:
        return self._pitch

    @property
    def yaw_deg(self) -> float:
        return self._yaw

    @property
    def pitch(self) -> float:
        """Current pitch in radians."""
        return math.radians(self._pitch)

    @property
    def yaw(self) -> float:
        """Current yaw in radians (relative to the body)."""
        return math.radians(self._yaw)

    @property
    def target_deg(self) -> tuple[float, float]:
        """(pitch, yaw) target in degrees, after clipping."""
        return self._target

    def set_angles(self, pitch_deg: float, yaw_deg: float = 0.0) -> None:
        """Jump to the angles (clipped) and make them the target: for set-up, not flight."""
        self._pitch, self._yaw = self._clip_pitch(float(pitch_deg)), self._clip_yaw(float(yaw_deg))
        self._target = (self._pitch, self._yaw)

    def rotation_body(self) -> np.ndarray:
        """Camera optical frame -> body FLU at the current angles."""
        return gimbal_rotation(self.pitch, self.yaw)

    def camera_pose(self, body_position, body_quaternion) -> tuple[np.ndarray, np.ndarray]:
        """(camera centre ENU m, rotation optical -> ENU) for a body at ``body_position`` (ENU)
        with attitude ``body_quaternion`` (x, y, z, w; FLU -> ENU).

        The Z3 is a stabilised 3-axis gimbal: its pitch is relative to the horizon and its pan to
        the airframe's heading, so the body's roll and pitch (up to 35 deg in a hard turn) do not
        tilt the camera; only the heading turns it. The mount point moves with the body."""
        rb = quat_to_matrix(body_quaternion)
        pos = np.asarray(body_position, dtype=float).reshape(3) + rb @ self.mount_offset
        heading = math.atan2(rb[1, 0], rb[0, 0])
        return pos, rot_z(heading) @ self.rotation_body()
