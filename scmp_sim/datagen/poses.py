"""Camera poses of a data set's images: where the camera is, how it looks, its intrinsics.

A pose is a camera centre (ENU m), the rotation ``gimbal_rotation(pitch, heading)`` from the
optical frame (x right, y down, z forward) to ENU, and square-pixel intrinsics of the Z3 at a
drawn horizontal FOV. The draws themselves (:class:`~scmp_sim.datagen.settings.PoseRanges`)
are made by :meth:`scmp_sim.datagen.source_scene.SourceScene.sample_pose`, which knows the
roofs the camera must clear.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from scmp_sim.sim.camera import camera_intrinsics
from scmp_sim.sim.gimbal import gimbal_rotation
from scmp_sim.vehicle import CameraIntrinsics


@dataclass(frozen=True, eq=False)
class CameraPose:
    """position: camera centre ENU m; rotation: optical (x right, y down, z forward) -> ENU;
    altitude_m: above the ground (m); pitch_deg: gimbal pitch (-90 straight down); heading_deg:
    ENU yaw (0 east, 90 north)."""

    position: np.ndarray
    rotation: np.ndarray
    intrinsics: CameraIntrinsics
    altitude_m: float
    pitch_deg: float
    heading_deg: float

    def to_json(self) -> dict:
        """The pose as the JSON sidecar records it (rounded: 6 digits, rotation 9)."""
        k = self.intrinsics
        return {"position": [round(float(x), 6) for x in self.position],
                "rotation": [[round(float(x), 9) for x in row] for row in self.rotation],
                "altitude_m": round(self.altitude_m, 6), "pitch_deg": round(self.pitch_deg, 6),
                "heading_deg": round(self.heading_deg, 6),
                "intrinsics": {"width": k.width, "height": k.height, "fx": k.fx, "fy": k.fy, "cx": k.cx,
                               "cy": k.cy, "hfov_deg": k.hfov_deg, "near": k.near, "far": k.far}}


def camera_pose(position, pitch_deg: float, heading_deg: float, image_size: int, hfov_deg: float,
                altitude_m: float | None = None, params=None) -> CameraPose:
    """The pose of a camera at ``position`` (ENU) with gimbal pitch (deg, -90 down) and heading
    (deg, ENU yaw: 0 east, 90 north) on a level body, square ``image_size`` px, ``hfov_deg``;
    ``altitude_m`` defaults to the position's z; ``params``: an Airframe (default: the M100's)."""
    pos = np.asarray(position, dtype=float).reshape(3)
    rot = gimbal_rotation(math.radians(pitch_deg), math.radians(heading_deg))
    k = camera_intrinsics(params, (int(image_size), int(image_size)), hfov_deg=float(hfov_deg))
    return CameraPose(pos, rot, k, float(pos[2] if altitude_m is None else altitude_m), float(pitch_deg),
                      float(heading_deg))
