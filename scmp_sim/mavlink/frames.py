"""Frame conversions between this project's conventions and MAVLink's.

This project (``scmp_sim.vehicle``): world ENU (x east, y north, z up), body FLU (x forward,
y left, z up), attitude a quaternion (x, y, z, w) body -> world; gimbal pitch positive up, yaw
relative to the body, positive to the left; heading yaw 0 = east, counter-clockwise positive.

MAVLink: world NED (x north, y east, z down), body FRD (x forward, y right, z down), Euler
angles roll/pitch/yaw (ZYX) body FRD -> NED, heading 0 = north, clockwise positive; quaternions
(w, x, y, z); gimbal pitch positive up, yaw positive to the right (clockwise seen from above).
"""

from __future__ import annotations

import math

import numpy as np

#: ENU <-> NED (a symmetric permutation with a sign: its own inverse).
ENU_NED = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
#: FLU <-> FRD (its own inverse).
FLU_FRD = np.diag([1.0, -1.0, -1.0])


def enu_to_ned(v) -> np.ndarray:
    """(east, north, up) -> (north, east, down)."""
    x, y, z = (float(a) for a in v)
    return np.array([y, x, -z])


def ned_to_enu(v) -> np.ndarray:
    """(north, east, down) -> (east, north, up)."""
    n, e, d = (float(a) for a in v)
    return np.array([e, n, -d])


def quat_xyzw_to_matrix(q) -> np.ndarray:
    x, y, z, w = (float(a) for a in q)
    n = math.sqrt(x * x + y * y + z * z + w * w) or 1.0
    x, y, z, w = x / n, y / n, z / n, w / n
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def matrix_to_quat_xyzw(r) -> np.ndarray:
    """Rotation matrix -> unit quaternion (x, y, z, w), w >= 0."""
    m = np.asarray(r, dtype=float)
    tr = m[0, 0] + m[1, 1] + m[2, 2]
    if tr > 0:
        s = math.sqrt(tr + 1.0) * 2
        q = [(m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, 0.25 * s]
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2]) * 2
        q = [0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s, (m[2, 1] - m[1, 2]) / s]
    elif m[1, 1] > m[2, 2]:
        s = math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2]) * 2
        q = [(m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s, (m[0, 2] - m[2, 0]) / s]
    else:
        s = math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1]) * 2
        q = [(m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s, (m[1, 0] - m[0, 1]) / s]
    q = np.asarray(q)
    q /= np.linalg.norm(q)
    return -q if q[3] < 0 else q


def euler_zyx_to_matrix(roll: float, pitch: float, yaw: float) -> np.ndarray:
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    return np.array([
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ])


def matrix_to_euler_zyx(r) -> tuple[float, float, float]:
    m = np.asarray(r, dtype=float)
    pitch = -math.asin(max(-1.0, min(1.0, m[2, 0])))
    return math.atan2(m[2, 1], m[2, 2]), pitch, math.atan2(m[1, 0], m[0, 0])


def attitude_to_mavlink(q_xyzw) -> tuple[float, float, float]:
    """Body FLU -> ENU quaternion -> MAVLink ATTITUDE (roll, pitch, yaw) rad, FRD -> NED."""
    r = ENU_NED @ quat_xyzw_to_matrix(q_xyzw) @ FLU_FRD
    return matrix_to_euler_zyx(r)


def attitude_from_mavlink(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """MAVLink ATTITUDE (rad) -> body FLU -> ENU quaternion (x, y, z, w)."""
    return matrix_to_quat_xyzw(ENU_NED @ euler_zyx_to_matrix(roll, pitch, yaw) @ FLU_FRD)


def yaw_enu_to_ned(yaw: float) -> float:
    """Heading: ENU (0 east, CCW) -> NED (0 north, CW), wrapped to (-pi, pi]."""
    return _wrap(math.pi / 2 - yaw)


def yaw_ned_to_enu(yaw: float) -> float:
    return _wrap(math.pi / 2 - yaw)


def _wrap(a: float) -> float:
    a = math.fmod(a + math.pi, 2 * math.pi)
    if a <= 0:
        a += 2 * math.pi
    return a - math.pi


def gimbal_quat_wxyz(pitch_rad: float, yaw_left_rad: float) -> list[float]:
    """Gimbal attitude relative to the vehicle as MAVLink wants it in
    GIMBAL_DEVICE_ATTITUDE_STATUS (FRD, yaw in the vehicle frame): q (w, x, y, z) of the Euler
    angles (0, pitch, -yaw_left)."""
    q = matrix_to_quat_xyzw(euler_zyx_to_matrix(0.0, pitch_rad, -yaw_left_rad))
    return [float(q[3]), float(q[0]), float(q[1]), float(q[2])]


def gimbal_from_quat_wxyz(q) -> tuple[float, float]:
    """Inverse of :func:`gimbal_quat_wxyz`: (pitch rad, positive up; yaw rad, positive left)."""
    w, x, y, z = (float(a) for a in q)
    m = quat_xyzw_to_matrix((x, y, z, w))
    # roll is held level: with roll 0, column 1 of Rz(yaw) Ry(pitch) is (-sin yaw, cos yaw, 0)
    # at every pitch, so yaw stays defined looking straight down (where ZYX Euler angles lock)
    pitch = -math.asin(max(-1.0, min(1.0, m[2, 0])))
    yaw = math.atan2(-m[0, 1], m[1, 1])
    return pitch, -yaw
