"""The Zenmuse Z3 camera in PyBullet: intrinsics and rendered frames.

* :func:`camera_intrinsics`: a :class:`~scmp_sim.vehicle.CameraIntrinsics` from the ``[camera]``
  table (resolution, zoom between ``hfov_wide_deg`` and ``hfov_tele_deg``, near / far).
* :class:`Renderer`: renders a :class:`~scmp_sim.sim.scene.CityScene` with TinyRenderer
  (PyBullet's CPU rasteriser, always there) or EGL (the ``eglRenderer`` plugin: OpenGL through
  EGL, on a GPU or Mesa's llvmpipe). ``kind``: 'tiny', 'egl' or 'auto' (default; also from the
  environment variable ``SCMP_RENDERER``), resolved by
  :func:`scmp_sim.sim.render_backend.resolve_renderer`: 'auto' uses EGL when it loads, renders
  and runs on a GPU; else TinyRenderer (as fast or faster at 416x416 on a software GL such as
  Mesa's llvmpipe, and with exact depth where llvmpipe's EGL depth buffer is 16-bit). A forced
  'egl' that does not pass the probe raises
  :class:`~scmp_sim.sim.render_backend.RendererError`. ``renderer.name`` says which one renders.
* :meth:`Renderer.render` -> (rgb uint8 HxWx3, depth HxW metres along the optical axis (inf
  where nothing is hit), segmentation int32 HxW in the CameraFrame convention);
  :meth:`Renderer.capture` wraps it into a :class:`~scmp_sim.vehicle.CameraFrame`.

The projection matches the pinhole intrinsics exactly: with the principal point at the image
centre and square pixels it is ``p.computeProjectionMatrixFOV(vfov, W / H, near, far)``
(PyBullet's fov is vertical), otherwise the equivalent off-centre OpenGL matrix. Pixel (u, v)
(integer indices, row v from the top) samples the ray through (u + 0.5, v + 0.5), as
``CameraFrame.unproject`` assumes: TinyRenderer samples half a pixel off that (at a corner),
which the matrix given to it undoes (:data:`SAMPLE_OFFSET`). The view is
``p.computeViewMatrix(eye, eye + z_opt, -y_opt)``.

Imports: numpy, pybullet, :mod:`scmp_sim.vehicle` (CameraFrame, CameraIntrinsics, the
segmentation labels) and this package's airframe, look.city_look (the city look's ground and
shadow pass), render_backend and scene (the scene imports the render back end, never this module).
"""

from __future__ import annotations

import math
import os
import time
from dataclasses import replace

import numpy as np
import pybullet as p

from ..vehicle import CameraFrame, CameraIntrinsics
from ..vehicle.segmentation import GROUND, SKY, UAV
from .airframe import load_airframe
from .look.city_look import compose
from .render_backend import RendererError, quiet_native_output, resolve_renderer
from .scene import CityScene

#: The city look's sky (RGB 0..255), top of the frame and horizon.
SKY_TOP = np.array([120.0, 165.0, 220.0], dtype=np.float32)
SKY_HORIZON = np.array([205.0, 218.0, 230.0], dtype=np.float32)



def sky_rows(height: int) -> np.ndarray:
    """uint8 (height, 3): the city look's sky colour of each image row, SKY_TOP at the top edge
    to SKY_HORIZON at the bottom edge (linear in the row's centre, px)."""
    t = np.clip((np.arange(height, dtype=np.float32) + 0.5) / height, 0.0, 1.0)[:, None]
    return (SKY_TOP[None, :] * (1 - t) + SKY_HORIZON[None, :] * t).astype(np.uint8)


# --- intrinsics -------------------------------------------------------------------------------

def _camera_params(params):
    if params is None:
        params = load_airframe()
    return getattr(params, "camera", params)


def zoom_range(params=None) -> tuple[float, float]:
    """(1, max zoom): focal-length multiples from the wide to the tele end,
    tan(hfov_wide / 2) / tan(hfov_tele / 2) (3.28x for 92 / 35 deg)."""
    c = _camera_params(params)
    return 1.0, math.tan(math.radians(c.hfov_wide_deg) / 2) / math.tan(math.radians(c.hfov_tele_deg) / 2)


def hfov_for_zoom(zoom: float, params=None) -> float:
    """Horizontal FOV (deg) at ``zoom`` (focal-length multiple of the wide end, clipped to
    :func:`zoom_range`): 1 -> hfov_wide_deg, max -> hfov_tele_deg."""
    c = _camera_params(params)
    lo, hi = zoom_range(c)
    z = min(max(float(zoom), lo), hi)
    return math.degrees(2 * math.atan(math.tan(math.radians(c.hfov_wide_deg) / 2) / z))


def camera_intrinsics(params=None, resolution=None, zoom: float = 1.0, hfov_deg: float | None = None) -> CameraIntrinsics:
    """Intrinsics of the Z3 at ``resolution`` (width, height; default ``sim_resolution``) and
    ``zoom`` (see :func:`hfov_for_zoom`; or give ``hfov_deg`` directly), square pixels,
    principal point at the centre, near / far from ``[camera]``. params: an Airframe or its
    ``.camera``; default assets/m100/params.toml."""
    c = _camera_params(params)
    w, h = (int(x) for x in (resolution if resolution is not None else c.sim_resolution))
    if w <= 0 or h <= 0:
        raise ValueError(f"resolution must be positive, got {resolution!r}")
    hfov = float(hfov_deg) if hfov_deg is not None else hfov_for_zoom(zoom, c)
    if not 0 < hfov < 180:
        raise ValueError(f"hfov must be in (0, 180) deg, got {hfov!r}")
    return CameraIntrinsics.from_fov(w, h, hfov, near=float(c.near_m), far=float(c.far_m))


# --- matrices ---------------------------------------------------------------------------------

def view_matrix(position, rotation) -> list[float]:
    """PyBullet view matrix of a camera at ``position`` (ENU) with ``rotation`` optical -> ENU."""
    eye = np.asarray(position, dtype=float).reshape(3)
    r = np.asarray(rotation, dtype=float).reshape(3, 3)
    return list(p.computeViewMatrix(eye.tolist(), (eye + r[:, 2]).tolist(), (-r[:, 1]).tolist()))


#: Where each renderer samples pixel (u, v), in continuous pixel coordinates of the projection,
#: minus (u, v). OpenGL (EGL) samples pixel centres (+0.5, +0.5), as CameraFrame assumes;
#: TinyRenderer samples (u, v + 1) (a pixel corner, rows flipped). Measured with box edges at
#: quarter-pixel offsets (tests/test_scene_camera.py::test_pixel_sampling_matches_the_pinhole).
SAMPLE_OFFSET = {"egl": (0.5, 0.5), "tiny": (0.0, 1.0)}


def projection_matrix(k: CameraIntrinsics, renderer: str = "egl") -> list[float]:
    """PyBullet (OpenGL, column-major) projection matrix for which ``renderer``'s pixel (u, v)
    samples the pinhole ray through (u + 0.5, v + 0.5). For EGL with a centred principal point
    and square pixels that is ``p.computeProjectionMatrixFOV(vfov, W / H, near, far)``; else the
    general off-centre matrix (for TinyRenderer with the principal point moved by half a pixel
    to undo its sampling offset)."""
    su, sv = SAMPLE_OFFSET[renderer]
    k = replace(k, cx=k.cx + su - 0.5, cy=k.cy + sv - 0.5) if (su, sv) != (0.5, 0.5) else k
    centred = abs(k.cx - k.width / 2) < 1e-9 and abs(k.cy - k.height / 2) < 1e-9 and abs(k.fx - k.fy) < 1e-9
    if centred:
        return list(p.computeProjectionMatrixFOV(k.vfov_deg, k.width / k.height, k.near, k.far))
    return list(_projection_general(k).T.reshape(-1))


def _projection_general(k: CameraIntrinsics) -> np.ndarray:
    """Row-major 4x4: eye coords (x right, y up, looking -z) -> clip, pixel rows from the top."""
    w, h, n, f = k.width, k.height, k.near, k.far
    return np.array([
        [2 * k.fx / w, 0.0, 1 - 2 * k.cx / w, 0.0],
        [0.0, 2 * k.fy / h, 2 * k.cy / h - 1, 0.0],
        [0.0, 0.0, -(f + n) / (f - n), -2 * f * n / (f - n)],
        [0.0, 0.0, -1.0, 0.0],
    ])


#: Tilt (rad) given to an exactly vertical optical axis before TinyRenderer renders it (see
#: :func:`_off_vertical`): 0.006 deg, 1/30 of a pixel of a 416 px frame at 77 deg.
NADIR_NUDGE_RAD = 1e-4


def _off_vertical(rotation) -> np.ndarray:
    """``rotation`` turned by NADIR_NUDGE_RAD about the image x axis when its optical axis is
    exactly vertical. PyBullet's TinyRenderer never returns from some exactly nadir views (inside
    its triangle rasteriser; found on portland-gateway-100 once the stabilised gimbal made exact
    nadir the usual pose: the same pose tilted 0.001 deg renders in 0.6 s). The frame keeps the
    pose it was asked for: the difference is far below a pixel."""
    r = np.asarray(rotation, dtype=float)
    if abs(r[2, 2]) < 1.0 - 1e-12:
        return r
    c, s = math.cos(NADIR_NUDGE_RAD), math.sin(NADIR_NUDGE_RAD)
    return r @ np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


#: PyBullet's segmentation value of a pixel where nothing was drawn (the cleared buffer).
NOTHING_DRAWN = -1


def empty_pixels(seg_raw: np.ndarray) -> np.ndarray:
    """Boolean HxW: the pixels where nothing was drawn, from PyBullet's raw segmentation buffer
    (:meth:`Renderer.render_raw` with segmentation; TinyRenderer writes it in the same depth test
    as the z-buffer). Why not ``zbuffer >= 1``: TinyRenderer returns its cleared z-buffer as 1
    give or take two float32 steps, depending on near and far (0.99999994 at 0.5 / 300 m, the
    chase view's planes; 0.99999988 at 0.1 / 100; exactly 1 at the Z3's 0.1 / 500), and a frame
    whose sky reads 0.99999994 would be taken for geometry at the far plane (no ground cover, no
    sky). Asking for the segmentation costs TinyRenderer no measurable time."""
    return np.asarray(seg_raw) == NOTHING_DRAWN


def linearise_depth(zbuffer: np.ndarray, near: float, far: float) -> np.ndarray:
    """PyBullet / OpenGL z-buffer values in [0, 1] -> metres along the optical axis; 1 -> inf
    (see :func:`empty_pixels` for the pixels where nothing was drawn at any near and far)."""
    d = np.asarray(zbuffer, dtype=np.float64)
    with np.errstate(divide="ignore"):
        z = far * near / (far - (far - near) * d)
    return np.where(d >= 1.0, np.inf, z).astype(np.float32)


def ground_mask(k: CameraIntrinsics, eye, rotation, extent, empty: np.ndarray,
                with_depth: bool = False, row0: int = 0):
    """Boolean HxW: the pixels among ``empty`` whose ray through the pixel centre, from ``eye``
    (ENU m) with ``rotation`` (optical -> ENU), meets the plane z = 0 inside ``extent`` (x0, y0,
    x1, y1) at a depth (along the optical axis) between ``k.near`` and ``k.far``: what a render
    of the ground's top face would cover there. with_depth: also that depth, float32 HxW (m,
    inf elsewhere). ``empty`` may be rows ``row0..`` of the frame (a band of it): each row's rays
    are those of its row in the whole frame, to the bit.

    A camera without roll (the optical x axis level, as :func:`scmp_sim.sim.chase.look_at` makes
    it) meets the plane at one depth per image row, and along a row the hit moves on a straight
    line: a row whose first and last pixels hit inside ``extent`` hits inside everywhere, so only
    the rows that cross the extent's edge are worked out pixel by pixel."""
    r = np.asarray(rotation, dtype=float).reshape(3, 3)
    e = np.asarray(eye, dtype=float).reshape(3)
    x0, y0, x1, y1 = extent
    dx = (np.arange(k.width) + 0.5 - k.cx) / k.fx            # ray per unit optical depth, camera frame
    dy = (np.arange(row0, row0 + empty.shape[0]) + 0.5 - k.cy) / k.fy
    out = np.zeros(empty.shape, dtype=bool)

    def hits(t, dxs, dyr):
        """Inside the extent, for depths t and rays (dxs, dyr) (broadcast)."""
        x = e[0] + t * (r[0, 0] * dxs + (r[0, 1] * dyr + r[0, 2]))
        y = e[1] + t * (r[1, 0] * dxs + (r[1, 1] * dyr + r[1, 2]))
        return (x >= x0) & (x <= x1) & (y >= y0) & (y <= y1)

    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        if r[2, 0] == 0.0:                                    # no roll: depth per row
            dz = r[2, 1] * dy + r[2, 2]
            t = np.where(dz < 0, -e[2] / dz, np.inf)
            rows = np.nonzero((dz < 0) & (t >= k.near) & (t <= k.far))[0]
            ends = dx[[0, -1]]
            whole = hits(t[rows, None], ends[None, :], dy[rows, None]).all(axis=1)
            out[rows[whole]] = True
            part = rows[~whole]
            if len(part):
                out[part] = hits(t[part, None], dx[None, :], dy[part, None])
            t = np.broadcast_to(t[:, None], out.shape)
        else:
            dz = r[2, 0] * dx[None, :] + (r[2, 1] * dy[:, None] + r[2, 2])
            t = np.where(dz < 0, -e[2] / dz, np.inf)
            out = (dz < 0) & (t >= k.near) & (t <= k.far) & hits(t, dx[None, :], dy[:, None])
    out &= empty
    if not with_depth:
        return out
    return out, np.where(out, t, np.inf).astype(np.float32)


# --- rendering --------------------------------------------------------------------------------

class Renderer:
    """Renders a :class:`CityScene` from a camera pose. ``kind``: 'tiny', 'egl' or 'auto'
    (default: $SCMP_RENDERER or 'auto'); ``name``: the one in use. light_direction: ENU
    vector toward the light (default sun from the south-east, high).

    fill_ground (default True): on TinyRenderer, whose cost grows with the pixels each triangle
    covers, the ground slab is the dearest thing in a frame (over the embedded default city: 14
    of the 20 ms of a 320 x 360 chase view across the city, most of a 416 x 416 frame looking
    down). So it is not rasterised: the scene is rendered with the ground moved out of view
    (:meth:`CityScene.ground_hidden`), and every pixel left empty whose pinhole ray (through its
    centre, as :data:`SAMPLE_OFFSET` makes TinyRenderer sample) meets the slab's top face (z = 0,
    :meth:`CityScene.ground_extent`) between the near and far planes gets the ground's one
    colour (:meth:`CityScene.ground_rgb`), segmentation GROUND and its exact depth
    (:func:`ground_mask`). Over 40 random chase views of that city, 6 of 4.6 million pixels
    differ from a full render (on the horizon line). EGL (where the ground costs nothing),
    shadows (the ground is not one colour then) or a camera at or below the ground: a full
    render."""

    def __init__(self, kind: str | None = None, *, light_direction=(0.4, -0.5, 1.0), shadow: bool = False,
                 fill_ground: bool = True) -> None:
        self.requested = (kind or os.environ.get("SCMP_RENDERER") or "auto").strip().lower()
        self.name = resolve_renderer(self.requested)
        self.light_direction = [float(x) for x in light_direction]
        self.shadow = bool(shadow)
        self.last_render_s = 0.0
        self.fill_ground = bool(fill_ground)
        self.last_ground = ""           # the last render's ground: 'filled' (computed) or 'drawn' (rasterised)
        #: a :class:`~scmp_sim.sim.render_split.SplitRender` sharing the city look's frames with a
        #: helper process (None: every frame rendered here; see :meth:`split_with`)
        self.split = None

    def __repr__(self) -> str:
        return f"Renderer({self.name!r}, requested {self.requested!r})"

    def _world(self, scene: CityScene):
        try:
            return scene.render_world(self.name)
        except RendererError:
            if self.requested != "auto" or self.name == "tiny":
                raise
            self.name = "tiny"          # auto: EGL probed fine but failed here; fall back
            return scene.render_world("tiny")

    def render_raw(self, scene: CityScene, position, rotation, intrinsics: CameraIntrinsics, uav_pose=None,
                   segmentation: bool = True):
        """(rgba uint8 HxWx4, z-buffer float HxW, PyBullet segmentation HxW) as PyBullet gives them.
        uav_pose: (position, quaternion) to pose the UAV's visual body first (see
        :meth:`CityScene.set_uav_pose`); segmentation=False: PyBullet computes none (the third
        array is then meaningless)."""
        rw = self._world(scene)
        k = intrinsics
        if uav_pose is not None:
            scene.set_uav_pose(*uav_pose)
        if rw.kind != "egl":
            rotation = _off_vertical(rotation)
        t0 = time.perf_counter()
        with quiet_native_output(rw.kind == "egl" and rw.frames < 3):     # early EGL frames print a banner
            w, h, rgba, zbuf, seg = p.getCameraImage(
                k.width, k.height, view_matrix(position, rotation), projection_matrix(k, rw.kind),
                lightDirection=self.light_direction, shadow=int(self.shadow),
                renderer=p.ER_BULLET_HARDWARE_OPENGL if rw.kind == "egl" else p.ER_TINY_RENDERER,
                flags=p.ER_SEGMENTATION_MASK_OBJECT_AND_LINKINDEX if segmentation else p.ER_NO_SEGMENTATION_MASK,
                physicsClientId=rw.client)
        self.last_render_s = time.perf_counter() - t0
        rw.frames += 1
        rgba = np.asarray(rgba, dtype=np.uint8).reshape(h, w, 4)
        zbuf = np.asarray(zbuf, dtype=np.float32).reshape(h, w)
        seg = np.asarray(seg, dtype=np.int64).reshape(h, w)
        return rgba, zbuf, seg

    def render(self, scene: CityScene, position, rotation, intrinsics: CameraIntrinsics, uav_pose=None,
               fill_ground: bool | None = None):
        """(rgb uint8 HxWx3, depth float32 HxW metres along the optical axis (inf: nothing hit),
        segmentation int32 HxW: building index into city.buildings, -1 sky, -2 ground, -3 UAV).
        fill_ground: compute the ground rather than rasterise it (default ``self.fill_ground``;
        see the class doc): the same RGB and segmentation, the ground's exact depth. A scene of
        the 'city' look always has its ground computed (materials, grain, shadows:
        :meth:`_render_city`)."""
        if getattr(scene, "look", "plain") == "city":
            if self.split is not None and self.split.state != "closed":
                return self.split.render(self, scene, position, rotation, intrinsics, uav_pose, True)
            return self._render_city(scene, position, rotation, intrinsics, uav_pose, True)
        colour = self._ground_colour(scene, position, intrinsics, fill_ground)
        if colour is None:
            rgba, zbuf, seg_raw = self.render_raw(scene, position, rotation, intrinsics, uav_pose)
            seg = scene.segmentation_to_buildings(seg_raw, self.name)
            depth = linearise_depth(zbuf, intrinsics.near, intrinsics.far)
            depth[seg == SKY] = np.inf
            return np.ascontiguousarray(rgba[..., :3]), depth, seg
        with scene.ground_hidden(self.name):
            rgba, zbuf, seg_raw = self.render_raw(scene, position, rotation, intrinsics, uav_pose)
        seg = scene.segmentation_to_buildings(seg_raw, self.name)
        depth = linearise_depth(zbuf, intrinsics.near, intrinsics.far)
        sky = seg == SKY
        fill, ground_depth = ground_mask(intrinsics, position, rotation, scene.ground_extent(), sky, with_depth=True)
        depth[sky] = np.inf
        depth[fill] = ground_depth[fill]
        seg[fill] = GROUND
        return self._paint(rgba, fill, colour), depth, seg

    def render_rgb(self, scene: CityScene, position, rotation, intrinsics: CameraIntrinsics,
                   uav_pose=None, fill_ground: bool | None = None) -> np.ndarray:
        """The RGB image alone (uint8 HxWx3, :meth:`render`'s pixels), for views that need no
        depth or segmentation (the run video's chase view): PyBullet computes no segmentation."""
        if getattr(scene, "look", "plain") == "city":
            return self._render_city(scene, position, rotation, intrinsics, uav_pose, False)[0]
        colour = self._ground_colour(scene, position, intrinsics, fill_ground)
        if colour is None:
            rgba, _, _ = self.render_raw(scene, position, rotation, intrinsics, uav_pose, segmentation=False)
            return np.ascontiguousarray(rgba[..., :3])
        with scene.ground_hidden(self.name):
            rgba, zbuf, _ = self.render_raw(scene, position, rotation, intrinsics, uav_pose, segmentation=False)
        fill = ground_mask(intrinsics, position, rotation, scene.ground_extent(), zbuf >= 1.0)
        return self._paint(rgba, fill, colour)

    def render_rows(self, scene: CityScene, position, rotation, k: CameraIntrinsics, rows: tuple[int, int],
                    uav_pose=None, segmentation: bool = True):
        """Rows ``[r0, r1)`` of the 'city' look frame :meth:`render` gives for ``k``: (rgb, depth,
        seg) of shape (r1 - r0, W): the band's own pinhole camera (the principal point moved up
        by r0), so each pixel samples the ray it samples in the whole frame; the sky's gradient
        runs over the whole frame's rows. With an even ``r0`` the rows are those of the whole
        frame to the bit (TinyRenderer's, the ground's and the look's pass: it marches shadows on
        even rows of the band and fills the others in). What :mod:`scmp_sim.sim.render_split`
        splits a frame into."""
        r0, r1 = int(rows[0]), int(rows[1])
        if not 0 <= r0 < r1 <= k.height:
            raise ValueError(f"rows must lie within 0..{k.height} with r0 < r1, got {rows!r}")
        return self._render_city(scene, position, rotation, k, uav_pose, segmentation, rows=(r0, r1))

    def _render_city(self, scene: CityScene, position, rotation, k: CameraIntrinsics, uav_pose, segmentation: bool,
                     rows: tuple[int, int] | None = None):
        """A frame of a 'city' look scene: buildings, trees and the UAV rasterised (the bodies
        out of view hidden first, :meth:`CityScene.cull`; the city look has no ground slab); each empty pixel whose ray meets the ground (:func:`ground_mask`)
        coloured from the ground cover under this light (material colour with a fixed grain,
        times what TinyRenderer gives a white level surface, :meth:`CityScene.ground_rgb`); then every pixel
        with a depth (the UAV's own excepted) marched toward the light through the look's
        height raster (:func:`~scmp_sim.sim.look.city_look.shadow_mask`) and darkened by
        ``shadow_strength`` where something stands in the way. Returns (rgb, depth, seg); seg is
        None when ``segmentation`` is False (then the UAV's own pixels cannot be told and take
        shadows too: the chase view's M100 may darken under a roof's shadow, as it would).
        ``rows``: (r0, r1), render only those rows of the frame of ``k`` (TinyRenderer through the
        band's own pinhole camera, the principal point moved up by r0; the ground, the look's
        pass and the sky's gradient from each pixel's row in the whole frame)."""
        look = scene.city_look
        rw = self._world(scene)
        light = scene.ground_rgb(rw.kind, self.light_direction, False)
        if light is None:
            light = np.array([200, 200, 200], dtype=np.uint8)
        eye = np.asarray(position, dtype=float).reshape(3)
        rot = _off_vertical(rotation) if rw.kind != "egl" else np.asarray(rotation, dtype=float).reshape(3, 3)
        r0, r1 = rows or (0, k.height)
        band = k if (r0, r1) == (0, k.height) else replace(k, height=r1 - r0, cy=k.cy - r0)
        scene.cull(rw.kind, eye, rot, band)
        # PyBullet's segmentation says where nothing was drawn (empty_pixels); the chase view
        # (segmentation False) gets it too but maps no building index
        rgba, zbuf, seg_raw = self.render_raw(scene, eye, rot, band, uav_pose, segmentation=True)
        seg = scene.segmentation_to_buildings(seg_raw, rw.kind) if segmentation else None
        depth = linearise_depth(zbuf, k.near, k.far)
        empty = empty_pixels(seg_raw)
        depth[empty] = np.inf
        fill = np.zeros(empty.shape, dtype=bool)
        if eye[2] > k.near:
            fill, gdepth = ground_mask(k, eye, rot, scene.ground_extent(), empty, with_depth=True, row0=r0)
            depth[fill] = gdepth[fill]
            if seg is not None:
                seg[fill] = GROUND
        rgb = np.ascontiguousarray(rgba[..., :3])
        skip = (seg == UAV) if seg is not None else np.zeros(depth.shape, dtype=bool)
        # every pixel of infinite depth is sky (the UAV's own pixels always have a depth), painted
        # in compose's pass: a clear sky, blue overhead, paler toward the horizon (the whole
        # frame's rows: a band takes its own rows of the gradient)
        compose(look, rgb, depth, fill, skip, eye, rot, k, light, self.light_direction, sky=sky_rows(k.height)[r0:r1],
                row0=r0)
        self.last_ground = "filled"
        return rgb, depth, seg

    def _ground_colour(self, scene: CityScene, position, k: CameraIntrinsics, fill_ground: bool | None):
        """The ground's one colour if this render fills the ground in, else None (and
        ``last_ground`` says which)."""
        fill = self.fill_ground if fill_ground is None else bool(fill_ground)
        rw = self._world(scene)
        colour = None
        if fill and rw.kind == "tiny" and float(np.asarray(position, dtype=float).reshape(3)[2]) > k.near:
            colour = scene.ground_rgb(rw.kind, self.light_direction, self.shadow)
        self.last_ground = "drawn" if colour is None else "filled"
        return colour

    @staticmethod
    def _paint(rgba: np.ndarray, fill: np.ndarray, colour) -> np.ndarray:
        """RGB of ``rgba`` with the ``fill`` pixels set to ``colour``."""
        rgba = np.ascontiguousarray(rgba)
        px = rgba.view(np.uint32)[..., 0]                                   # one RGBA pixel per element
        px[fill] = np.array([*colour, 255], dtype=np.uint8).view(np.uint32)[0]
        return np.ascontiguousarray(rgba[..., :3])

    def capture(self, scene: CityScene, position, rotation, intrinsics: CameraIntrinsics, t: float = 0.0,
                uav_pose=None) -> CameraFrame:
        """A :class:`CameraFrame` rendered at the pose (time ``t`` s)."""
        return camera_frame(self, scene, t, position, rotation, intrinsics, uav_pose)


def camera_frame(renderer: Renderer, scene: CityScene, t: float, position, rotation,
                 intrinsics: CameraIntrinsics, uav_pose=None) -> CameraFrame:
    """Render and wrap: CameraFrame(t, rgb, depth, segmentation (building indices), position,
    rotation (optical -> ENU), intrinsics, renderer name)."""
    pos = np.asarray(position, dtype=float).reshape(3).copy()
    rot = np.asarray(rotation, dtype=float).reshape(3, 3).copy()
    rgb, depth, seg = renderer.render(scene, pos, rot, intrinsics, uav_pose)
    return CameraFrame(float(t), rgb, depth, seg, pos, rot, intrinsics, renderer.name)
