"""A chase camera over a :class:`~scmp_sim.sim.scene.CityScene`: the city seen from behind and
above the UAV, with the UAV in the picture (for the run video, ``scmp_sim.outputs.video``).

It renders through the scene's render client (:class:`~scmp_sim.sim.camera.Renderer`, the
same TinyRenderer / EGL client as the onboard camera, not a second copy of the city), which
already holds the UAV's visual body (a centre box and two arm bars, ``CityScene.set_uav_pose``):
the chase camera poses it at the sample's position and attitude before rendering, so the UAV
appears as itself, in the simulator's own lighting. It asks for the RGB alone
(:meth:`~scmp_sim.sim.camera.Renderer.render_rgb`: no segmentation), which in the city look is
the onboard camera's picture: ground cover, trees, sun shadows and the sky gradient, composed
by the same pass from the chase camera's own pose and intrinsics. It renders at
``render_scale`` of the size it is shown (half each way by default: 320 x 360 for the video's
640 x 720 panel; the video recorder calls :meth:`ChaseCamera.resize` with its left panel's
size) and scales the picture up (see :meth:`ChaseCamera.resize` for why). Since the M100 is
only 0.65 m across, the camera follows close (``distance_m`` 8 m behind, ``height_m`` 3 m
above, looking at a point ``lead_m`` 6 m ahead) and also draws a thin ring around the UAV's
image position, so it stays findable.

Heading: along the horizontal velocity when faster than 0.5 m/s, else the body yaw; turned
toward the new heading at most ``max_turn_deg_s`` per simulated second, so the camera does not
snap round at a 90-degree grid corner.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from ..vehicle import CameraIntrinsics
from .camera import Renderer


@dataclass
class ChaseSettings:
    """Where the chase camera sits relative to the UAV (m, deg)."""

    distance_m: float = 8.0
    height_m: float = 3.0
    lead_m: float = 6.0
    hfov_deg: float = 60.0
    max_turn_deg_s: float = 90.0
    ring: bool = True
    far_m: float = 300.0     # city look's draw distance (m): beyond it the sky. The city look culls what lies farther
                             # and computes no ground there
    render_scale: float = 0.5  # rendered pixels per shown pixel along each axis (see ChaseCamera.resize)


def look_at(eye, target, up=(0.0, 0.0, 1.0)) -> np.ndarray:
    """Camera optical frame (x right, y down, z forward) -> ENU rotation looking from ``eye`` at
    ``target`` with ``up`` roughly up."""
    z = np.asarray(target, dtype=float) - np.asarray(eye, dtype=float)
    z /= max(np.linalg.norm(z), 1e-9)
    x = np.cross(z, np.asarray(up, dtype=float))
    if np.linalg.norm(x) < 1e-6:               # looking straight up / down
        x = np.cross(z, np.array([0.0, 1.0, 0.0]))
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return np.stack([x, y, z], axis=1)


def _yaw_of(q) -> float:
    x, y, z, w = (float(v) for v in np.asarray(q, dtype=float).reshape(4))
    return math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


class ChaseCamera:
    """``ChaseCamera(scene, renderer=None, size=(640, 720))``; call it with a PoseSample (or
    anything with ``t``, ``position``, ``velocity``, ``attitude``) to get an RGB uint8 image of
    shape (size[1], size[0], 3), rendered at ``render_size`` (see :meth:`resize`). renderer: a
    :class:`~scmp_sim.sim.camera.Renderer`, a kind ('tiny', 'egl', 'auto') or None
    ($SCMP_RENDERER / auto)."""

    def __init__(self, scene, renderer=None, size: tuple[int, int] = (640, 720),
                 settings: ChaseSettings | None = None) -> None:

        self.scene = scene
        self.renderer = renderer if isinstance(renderer, Renderer) else Renderer(renderer)
        self.settings = settings or ChaseSettings()
        self.resize(size)
        self._heading: float | None = None
        self._t: float | None = None
        self.frames = 0
        self.last_render_s = 0.0

    def resize(self, size: tuple[int, int]) -> None:
        """Show ``size`` (width, height) px from now on (the video recorder asks for its panel's
        size). The city is rendered at ``settings.render_scale`` of it along each axis
        (``render_size``, at least 16 px a side; ``intrinsics`` are the rendered ones) and scaled
        up bilinearly to ``size``; the ring is drawn on the shown picture (``view_intrinsics``),
        so it stays a thin sharp line. Why: a frame's cost grows with its pixels (TinyRenderer's
        fill, and the city look's ground and shadow pass per pixel): over the main job's poses a
        640 x 720 render costs 4 to 5 times a 320 x 360 one, for a picture that the bilinear
        step keeps smooth (TinyRenderer draws no texture detail finer than a few pixels here)."""
        w, h = int(size[0]), int(size[1])
        if w < 16 or h < 16:
            raise ValueError(f"chase view size must be at least 16x16 px, got {size!r}")
        sc = float(self.settings.render_scale)
        if not 0.0 < sc <= 1.0:
            raise ValueError(f"chase render_scale must be in (0, 1], got {sc!r}")
        self.size = (w, h)
        self.render_size = (max(16, int(round(w * sc))), max(16, int(round(h * sc))))
        far = self.settings.far_m if getattr(self.scene, "look", "plain") == "city" else 2000.0   # the plain look as it was
        hfov = self.settings.hfov_deg
        self.intrinsics = CameraIntrinsics.from_fov(*self.render_size, hfov, near=0.5, far=far)
        self.view_intrinsics = CameraIntrinsics.from_fov(w, h, hfov, near=0.5, far=far)

    def heading(self, sample) -> float:
        """The camera's heading (rad, ENU, 0 = east) for this sample, rate-limited."""
        v = np.asarray(getattr(sample, "velocity", np.zeros(3)), dtype=float).reshape(3)
        want = math.atan2(v[1], v[0]) if math.hypot(v[0], v[1]) > 0.5 else _yaw_of(sample.attitude)
        t = float(getattr(sample, "t", 0.0))
        if self._heading is None or self._t is None or t < self._t:
            self._heading = want
        else:
            step = math.radians(self.settings.max_turn_deg_s) * max(0.0, t - self._t)
            d = (want - self._heading + math.pi) % (2 * math.pi) - math.pi
            self._heading += max(-step, min(step, d))
        self._t = t
        return self._heading

    def pose(self, sample) -> tuple[np.ndarray, np.ndarray]:
        """(eye ENU m, rotation optical -> ENU) of the chase camera for a sample."""
        s = self.settings
        p = np.asarray(sample.position, dtype=float).reshape(3)
        h = self.heading(sample)
        fwd = np.array([math.cos(h), math.sin(h), 0.0])
        eye = p - s.distance_m * fwd + np.array([0.0, 0.0, s.height_m])
        eye[2] = max(eye[2], 1.0)
        return eye, look_at(eye, p + s.lead_m * fwd)

    def __call__(self, sample) -> np.ndarray:
        eye, rot = self.pose(sample)
        pos = np.asarray(sample.position, dtype=float).reshape(3)
        att = np.asarray(sample.attitude, dtype=float).reshape(4)
        img = self.renderer.render_rgb(self.scene, eye, rot, self.intrinsics, uav_pose=(pos, att))
        self.last_render_s = self.renderer.last_render_s
        self.frames += 1
        if self.render_size != self.size:
            img = cv2.resize(img, self.size, interpolation=cv2.INTER_LINEAR)
        if self.settings.ring:
            self._ring(img, eye, rot, pos)
        return img

    def _ring(self, img: np.ndarray, eye, rot, pos) -> None:
        """A yellow ring about 0.9 m around the UAV's image position, 1 px wide per 360 px of height."""
        k = self.view_intrinsics
        c = rot.T @ (pos - eye)
        if c[2] <= 0.1:
            return
        u, v = k.fx * c[0] / c[2] + k.cx, k.fy * c[1] / c[2] + k.cy
        r = max(6, int(round(k.fx * 0.9 / c[2])))     # about 0.9 m around the frame centre
        if -r <= u < k.width + r and -r <= v < k.height + r:
            cv2.circle(img, (int(round(u)), int(round(v))), r, (255, 215, 0), max(1, round(k.height / 360)),
                       cv2.LINE_AA)


def chase_camera(vehicle, size: tuple[int, int] = (640, 720)) -> ChaseCamera | None:
    """The chase view of a simulated vehicle (its scene and renderer), or None for a vehicle
    without a scene (a real aircraft over MAVLink): what ``scmp-sim run --record`` asks for."""
    scene = getattr(vehicle, "scene", None)
    if scene is None:
        return None
    return ChaseCamera(scene, getattr(vehicle, "renderer", None), size=size)
