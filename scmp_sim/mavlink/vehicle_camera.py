"""The camera of :class:`~.vehicle.MavlinkVehicle`: a video frame's time on the vehicle's clock
(from the telemetry clock samples), the camera pose at that time (from the pose history) and the
M100 gimbal geometry that turns the two into a :class:`~scmp_sim.vehicle.CameraFrame`; without a
video source, :meth:`VehicleCamera.pose_frame`: the same geometry over the latest telemetry, a
frame without pixels (for a perception that reads only the pose, the oracle).
"""

from __future__ import annotations

import time
from bisect import bisect_left
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from ..sim.airframe import load_airframe
from ..sim.camera import camera_intrinsics
from ..sim.gimbal import gimbal_rotation
from ..vehicle import CameraFrame, VehicleError
from . import frames as fr


@dataclass(frozen=True)
class Pose:
    """Where the vehicle was at vehicle time ``t``: ENU position, attitude (xyzw) and gimbal (rad)."""

    t: float
    position: np.ndarray
    attitude: np.ndarray
    gimbal_pitch: float
    gimbal_yaw: float


@lru_cache(maxsize=1)
def m100_airframe():
    """The M100's parameters (assets/m100/params.toml), read once."""
    return load_airframe()


class VehicleCamera:
    """The camera half of :class:`~.vehicle.MavlinkVehicle` (a mixin: it reads the ``_clock``
    and ``_poses`` histories the receive thread records, ``_video``, ``_hfov`` and
    ``video_latency_s``)."""

    def vehicle_time_at(self, local: float) -> float:
        """Vehicle time (s) at local monotonic time ``local``, from the telemetry clock samples."""
        with self._cond:
            c = list(self._clock)
        if not c:
            return self._t
        ts = [a for a, _ in c]
        i = bisect_left(ts, local)
        if i <= 0:
            a, b = c[0], c[min(1, len(c) - 1)]
        elif i >= len(c):
            a, b = c[max(0, len(c) - 20)], c[-1]
        else:
            a, b = c[i - 1], c[i]
        if b[0] - a[0] <= 1e-9:
            return b[1] + (local - b[0])
        rate = (b[1] - a[1]) / (b[0] - a[0])
        return a[1] + rate * (local - a[0])

    def pose_at(self, t: float) -> Pose:
        """The pose history interpolated at vehicle time ``t`` (clamped to the history's ends)."""
        with self._cond:
            h = list(self._poses)
        if not h:
            st = self.state()
            return Pose(st.t, st.position, st.attitude, st.gimbal_pitch, st.gimbal_yaw)
        ts = [p.t for p in h]
        i = bisect_left(ts, t)
        if i <= 0:
            return h[0]
        if i >= len(h):
            return h[-1]
        a, b = h[i - 1], h[i]
        w = (t - a.t) / (b.t - a.t) if b.t > a.t else 1.0
        qb = b.attitude if float(np.dot(a.attitude, b.attitude)) >= 0 else -b.attitude
        q = (1 - w) * a.attitude + w * qb
        return Pose(t, (1 - w) * a.position + w * b.position, q / np.linalg.norm(q),
                    (1 - w) * a.gimbal_pitch + w * b.gimbal_pitch, (1 - w) * a.gimbal_yaw + w * b.gimbal_yaw)

    @property
    def has_camera(self) -> bool:
        """Whether :meth:`capture` has a video source (``video=``); without one, :meth:`pose_frame`."""
        return self._video is not None

    def capture(self) -> CameraFrame:
        """The next video frame, with the camera pose at its time (see :mod:`.vehicle`)."""
        if self._video is None:
            raise VehicleError("this vehicle has no video source: give --video URL (or MavlinkVehicle(video=...))")
        self._notify()
        f = self._video.next_frame(time.monotonic(), timeout_s=5.0)
        t = self.vehicle_time_at(f.t_local - self.video_latency_s)
        h, w = f.rgb.shape[:2]
        return self._camera_frame(self.pose_at(t), f.rgb, (w, h), "video")

    def pose_frame(self) -> CameraFrame:
        """The camera's pose now, without pixels (``rgb`` None): the latest telemetry (position,
        attitude, gimbal angles) through the M100 gimbal geometry, intrinsics of the current
        camera mode at the Z3's simulated resolution. What a perception that reads only the pose
        (the oracle) senses from when there is no video source; needs no video."""
        self._notify()
        st = self.state()
        return self._camera_frame(Pose(float(st.t), st.position, st.attitude, st.gimbal_pitch, st.gimbal_yaw),
                                  None, None, "telemetry")

    def _camera_frame(self, pose: Pose, rgb, size, renderer: str) -> CameraFrame:
        """A CameraFrame at ``pose``: camera centre and optical axes through the gimbal geometry;
        ``size`` (width, height) px of the intrinsics, None: the camera's simulated resolution."""
        af = m100_airframe()
        rb = fr.quat_xyzw_to_matrix(pose.attitude)
        pos = pose.position + rb @ np.asarray(af.gimbal.mount_offset_m, dtype=float)
        rot = rb @ gimbal_rotation(pose.gimbal_pitch, pose.gimbal_yaw)
        k = camera_intrinsics(af, size, hfov_deg=self._hfov)
        return CameraFrame(float(pose.t), rgb, None, None, pos, rot, k, renderer=renderer)
