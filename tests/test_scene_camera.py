"""The simulator's city scene, gimbal and camera (scmp_sim.sim.scene / gimbal / camera), on real
PyBullet clients and real world files: segmentation masks name the right buildings, pixels
unproject onto them, the horizon splits sky from ground, the gimbal keeps the Z3's limits and
rate, TinyRenderer and EGL agree, and the merged collision meshes hold a dropped sphere and a
ray on the building they were built from. Frames over the city are checked in both scene looks:
'city' (the default: roofs by type, trees, computed ground) and 'plain' (class-coloured flat-topped
boxes on a ground slab)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pybullet as p
import pytest
import shapely

from scmp_sim.sim.airframe import load_airframe
from scmp_sim.sim.camera import (
    Renderer,
    camera_intrinsics,
    hfov_for_zoom,
    linearise_depth,
    projection_matrix,
    zoom_range,
)
from scmp_sim.sim.gimbal import Gimbal, quat_to_matrix
from scmp_sim.sim.look.roofs import render_geometry, surface_height
from scmp_sim.sim.render_backend import egl_status, resolve_renderer
from scmp_sim.sim.scene import CityScene
from scmp_sim.vehicle import CameraIntrinsics
from scmp_sim.vehicle.segmentation import CLUTTER, GROUND, SKY, UAV
from scmp_sim.world.city import BuildingClass
from scmp_sim.world.mesh import build_meshes
from scmp_sim.world.scenario import load_scenario

REPO = Path(__file__).resolve().parents[1]
#: The renderer's frames: .ci/run runs these again as a plainer CPU computes (pyproject.toml).
pytestmark = pytest.mark.numerics


from shared_worlds import city_world, data_dir  # noqa: E402


@pytest.fixture(scope="module")
def airframe():
    return load_airframe()


@pytest.fixture(scope="module")
def city_meshes(tmp_path_factory):
    world = city_world()
    sc = load_scenario(world, data_dir())
    return world, sc, build_meshes(sc.city, tmp_path_factory.mktemp("meshes"))


@pytest.fixture(scope="module")
def city_scene(city_meshes):
    """The Portland (or synthetic) city in a physics client, visuals for TinyRenderer (the
    default 'city' look)."""
    world, sc, meshes = city_meshes
    client = p.connect(p.DIRECT)
    scene = CityScene(sc.city, meshes, client, render_kind="tiny")
    assert scene.look == "city"
    yield world, scene
    scene.close()
    p.disconnect(client)


@pytest.fixture(scope="module")
def plain_scene(city_meshes):
    """The same city in the 'plain' look (class-coloured boxes on a ground slab)."""
    world, sc, meshes = city_meshes
    client = p.connect(p.DIRECT)
    scene = CityScene(sc.city, meshes, client, render_kind="tiny", look="plain")
    yield world, scene
    scene.close()
    p.disconnect(client)


@pytest.fixture(scope="module", params=["city", "plain"])
def any_scene(request):
    """(world, scene) in each look."""
    return request.getfixturevalue("city_scene" if request.param == "city" else "plain_scene")


def densest_spot(city, half: float = 55.0, step: float = 50.0) -> tuple[float, float]:
    """Centre of the (2 half)-m square holding the most modelled building centroids."""
    c = np.array([b.centroid for b in city.modelled()])
    x0, y0, x1, y1 = city.bounds()
    best, arg = -1, (0.0, 0.0)
    for x in np.arange(x0 + half, x1 - half + 1e-9, step):
        for y in np.arange(y0 + half, y1 - half + 1e-9, step):
            n = int(np.sum((np.abs(c[:, 0] - x) < half) & (np.abs(c[:, 1] - y) < half)))
            if n > best:
                best, arg = n, (float(x), float(y))
    return arg


def project(k: CameraIntrinsics, position, rotation, pts) -> np.ndarray:
    """Continuous pixel coordinates (u, v) of ENU points, pinhole math; nan behind."""
    cam = (np.asarray(pts, dtype=float) - position) @ rotation        # rows: R^T (X - c)
    with np.errstate(divide="ignore", invalid="ignore"):
        uv = np.stack([k.fx * cam[:, 0] / cam[:, 2] + k.cx, k.fy * cam[:, 1] / cam[:, 2] + k.cy], 1)
    uv[cam[:, 2] <= 0] = np.nan
    return uv


def down_pose(airframe, xy, altitude=60.0):
    g = Gimbal(airframe)
    g.set_angles(-90.0, 0.0)
    return g.camera_pose([xy[0], xy[1], altitude], [0, 0, 0, 1])


@pytest.fixture(scope="module")
def down_frame(any_scene, airframe):
    world, scene = any_scene
    xy = densest_spot(scene.city)
    pos, rot = down_pose(airframe, xy)
    k = camera_intrinsics(airframe)                  # 416 x 416, wide end (92 deg)
    frame = Renderer("tiny").capture(scene, pos, rot, k, t=1.5)
    return world, scene, frame


def rendered_top(scene, i: int) -> float:
    """Highest z (ENU m) of building i's rendered body: base + height in the plain look; in the
    city look the top of its roof geometry (pitched roofs stay under base + height, a flat roof's
    parapet and rooftop equipment rise above it)."""
    b = scene.city.buildings[i]
    if scene.look == "plain":
        return b.base + b.height
    return float(np.asarray(render_geometry(b, scene.city_look.specs[i]).vertices)[:, 2].max())


def rendered_outline(scene, i: int):
    """Building i's rendered outline seen from above: the footprint (plain look), or the footprint
    grown by its roof's eave overhang (city look: pitched roofs overhang the walls by 0.1-0.6 m,
    mitred, as scmp_sim.sim.look.roofs builds them)."""
    b = scene.city.buildings[i]
    if scene.look == "plain":
        return b.footprint
    spec = scene.city_look.specs[i]
    if spec.shape == "flat" or spec.overhang_m <= 0:
        return b.footprint
    return b.footprint.buffer(spec.overhang_m, join_style="mitre", mitre_limit=spec.mitre_limit)


# --- frames over the city ---------------------------------------------------------------------

def test_downward_frame_contains_the_buildings_below(down_frame):
    world, scene, frame = down_frame
    city, k, seg = scene.city, frame.intrinsics, frame.segmentation
    assert frame.rgb.shape == (k.height, k.width, 3) and frame.rgb.dtype == np.uint8
    assert seg.shape == (k.height, k.width) and seg.dtype == np.int32
    assert frame.depth.shape == seg.shape and frame.renderer == "tiny" and frame.t == 1.5
    assert np.allclose(frame.rotation[:, 2], [0, 0, -1])       # looking straight down
    expected, seen = [], []
    meshed = {r.index for r in scene.mesh_set.records}
    for i, b in enumerate(city.buildings):
        if i not in meshed:
            continue
        c = shapely.Point(b.centroid)
        if not b.footprint.covers(c):
            continue
        u, v = project(k, frame.position, frame.rotation, [[c.x, c.y, b.base + b.height]])[0]
        if not (0 <= u < k.width and 0 <= v < k.height):
            continue
        expected.append(i)
        if seg[int(v), int(u)] == i:
            seen.append(i)
    assert len(expected) >= 10, f"{world}: only {len(expected)} buildings below the camera"
    assert len(seen) >= 0.8 * len(expected), f"{world}: {len(seen)} of {len(expected)} found at their centroid pixel"
    # nothing but buildings and ground straight down from 60 m (no sky, no UAV); the city look
    # adds trees, garages and sheds as CLUTTER (the plain look has none)
    labels = set(np.unique(seg).tolist())
    assert SKY not in labels and UAV not in labels and GROUND in labels
    if scene.look == "city":
        assert CLUTTER in labels, "the city look shows trees below 60 m"
        assert labels - {GROUND, CLUTTER} <= meshed
    else:
        assert labels - {GROUND} <= meshed
    assert np.isfinite(frame.depth).all()
    # nearest surface: the tallest roof in view (the city look's rooftop equipment, sheds and
    # trees included)
    top = max(rendered_top(scene, i) for i in labels if i >= 0)
    if CLUTTER in labels:
        top = max(top, float(scene.city_look.ground.trees.top_m.max()), *(rendered_top(scene, i)
                  for i, b in enumerate(city.buildings) if b.cls is BuildingClass.IGNORED and i in scene.city_look.specs))
    assert frame.depth.max() < 60.0 / math.cos(math.radians(60)) and frame.depth.min() > 60.0 - top - 1


def test_pixels_unproject_onto_their_building(down_frame):
    world, scene, frame = down_frame
    city, seg = scene.city, frame.segmentation
    vs, us = np.nonzero(seg >= 0)
    assert len(us) > 1000
    rng = np.random.default_rng(0)
    pick = rng.choice(len(us), size=min(400, len(us)), replace=False)
    bad = []
    for u, v in zip(us[pick], vs[pick]):
        i = int(seg[v, u])
        b = city.buildings[i]
        x, y, z = frame.unproject(int(u), int(v))
        d = rendered_outline(scene, i).distance(shapely.Point(x, y))
        if d > 0.5 or z > rendered_top(scene, i) + 0.5 or z < b.base - 0.5:
            bad.append((int(u), int(v), i, round(d, 2), round(z, 2), rendered_top(scene, i)))
    assert not bad, f"{world}: {len(bad)} of {len(pick)} pixels off their building, e.g. {bad[:3]}"
    # TinyRenderer's float depth and the half-pixel fix put them on the surface to millimetres
    # (the footprint, or in the city look the roof's outline, eaves included)
    dist = [rendered_outline(scene, int(seg[v, u])).distance(shapely.Point(*frame.unproject(int(u), int(v))[:2]))
            for u, v in zip(us[pick], vs[pick])]
    assert np.max(dist) < 0.02
    if scene.look == "city":
        # ... and never above the rendered roof: z at most the roof surface's top
        # (scmp_sim.sim.look.roofs.surface_height, parapets and equipment included) within 5 cm
        # sideways (a wall or an equipment box's side lies on the edge of its top)
        off = np.array([(a, c) for a in (-0.05, 0.0, 0.05) for c in (-0.05, 0.0, 0.05)])
        above = []
        for u, v in zip(us[pick], vs[pick]):
            i = int(seg[v, u])
            x, y, z = frame.unproject(int(u), int(v))
            sh = surface_height(city.buildings[i], scene.city_look.specs[i], x + off[:, 0], y + off[:, 1])
            if not (np.isfinite(sh).any() and z <= np.nanmax(sh) + 0.02):
                above.append((int(u), int(v), i, round(float(z), 3), np.nanmax(sh) if np.isfinite(sh).any() else None))
        assert not above, f"{world}: {len(above)} pixels above their roof, e.g. {above[:3]}"
    # ground pixels unproject to z = 0
    gv, gu = np.nonzero(seg == GROUND)
    pts = np.array([frame.unproject(int(u), int(v)) for u, v in zip(gu[::997], gv[::997])])
    assert np.abs(pts[:, 2]).max() < 0.1


def test_horizon_frame_sky_on_top_ground_below(city_scene, airframe):
    """A level camera 60 m up: sky above the horizon, the ground below it (on the ground plane),
    nothing of the sky below the far plane's dip. What share of the view below the horizon is
    ground rather than buildings and trees depends on the city and its look seed: measured
    (densest spot, AMD EPYC Zen 3; the same under NUMBA_CPU_NAME=generic, which does not touch
    the mask) over look seeds 0-7, below the dip: portland-gateway-100 0.76-0.79 (0.77 in the
    look a CPU without FMA draws, see tests/test_localise.py), synthetic-100 0.60-0.62; the
    bottom 10 rows alone 0.64-0.72 and 0.45-0.50 (a bound there of 0.5 failed on synthetic-100).
    Asserted: >= 0.4 below the dip (0.2 under the least measured)."""
    _, scene = city_scene
    g = Gimbal(airframe)
    g.set_angles(0.0, 0.0)
    xy = densest_spot(scene.city)
    pos, rot = g.camera_pose([xy[0], xy[1], 60.0], [0, 0, 0, 1])
    k = camera_intrinsics(airframe, resolution=(320, 240))
    _, depth, seg = Renderer("tiny").render(scene, pos, rot, k)
    assert np.allclose(rot[:, 2], [1, 0, 0]) and np.allclose(rot[:, 1], [0, 0, -1])   # forward = east, down
    assert (seg[:10] == SKY).all() and np.isinf(depth[:10]).all()
    assert not (seg[-10:] == SKY).any()
    # the horizon: rows above the centre see sky only, ground appears below the far-plane dip
    dip = math.degrees(math.atan(pos[2] / k.far))
    row = int(k.cy + k.fy * math.tan(math.radians(dip))) + 2
    assert (seg[: int(k.cy) - 1] == SKY).all() and (seg[row:] != SKY).mean() > 0.99
    # the ground: below the horizon only, on the ground plane, most of what lies below the dip
    vs, us = np.nonzero(seg == GROUND)
    assert vs.min() > k.cy
    ray_z = (rot @ np.stack([(us + 0.5 - k.cx) / k.fx, (vs + 0.5 - k.cy) / k.fy, np.ones(len(us))]))[2]
    assert np.abs(pos[2] + depth[vs, us] * ray_z).max() < 0.01
    assert (seg[row:] == GROUND).mean() >= 0.4


def test_uav_is_minus_three(city_scene, airframe):
    _, scene = city_scene
    k = camera_intrinsics(airframe, resolution=(64, 64))
    pos = np.array([0.0, 0.0, 300.0])
    rot = np.array([[1.0, 0, 0], [0, -1.0, 0], [0, 0, -1.0]])          # straight down, x east
    try:
        _, depth, seg = Renderer("tiny").render(scene, pos, rot, k, uav_pose=([0.0, 0.0, 299.0], [0, 0, 0, 1]))
        assert seg[32, 32] == UAV and abs(depth[32, 32] - (1.0 - 0.045)) < 0.02
        scene.set_uav_pose([50.0, 0.0, 299.0], [0, 0, 0, 1])
        _, depth, seg = Renderer("tiny").render(scene, pos, rot, k)
        assert seg[32, 32] != UAV and depth[32, 32] > 250
    finally:
        scene.set_uav_pose([0.0, 0.0, -1000.0], [0, 0, 0, 1])


def test_segmentation_mapping(plain_scene):
    """The plain look: PyBullet body ids (with the link bits) -> building index, the ground slab
    -> GROUND, the UAV -> UAV, unknown ids -> SKY."""
    _, scene = plain_scene
    rw = scene.render_world("tiny")
    uid_of = {int(v): u for u, v in enumerate(rw.lut) if v >= 0}
    i = scene.mesh_set.records[5].index
    raw = np.array([[-1, uid_of[i], uid_of[i] + (0 << 24)], [int(np.nonzero(rw.lut == GROUND)[0][0]),
                    int(np.nonzero(rw.lut == UAV)[0][0]), 10 ** 7]])
    out = scene.segmentation_to_buildings(raw)
    assert out.dtype == np.int32 and out.tolist() == [[SKY, i, i], [GROUND, UAV, SKY]]


def test_segmentation_mapping_city_look(city_scene):
    """The city look: building bodies -> their index, tree tiles and ignored buildings (garages,
    sheds) -> CLUTTER, the UAV -> UAV; no body is the ground (it is computed, not rasterised)."""
    _, scene = city_scene
    rw = scene.render_world("tiny")
    assert rw.ground_body is None and not (rw.lut == GROUND).any()
    bodies = rw.look_bodies
    i = scene.mesh_set.records[5].index
    ign = [j for j in bodies if scene.city.buildings[j].cls is BuildingClass.IGNORED]
    assert ign and rw.tree_bodies, "Portland's look has sheds and trees"
    raw = np.array([[-1, bodies[i], bodies[i] + (1 << 24)], [bodies[ign[0]], rw.tree_bodies[0], rw.uav_body], [10 ** 7] * 3])
    out = scene.segmentation_to_buildings(raw)
    assert out.dtype == np.int32 and out.tolist() == [[SKY, i, i], [CLUTTER, CLUTTER, UAV], [SKY] * 3]
    assert scene.building_bodies("tiny") == {j: u for j, u in bodies.items() if j not in set(ign)}


# --- gimbal -----------------------------------------------------------------------------------

def test_gimbal_limits_saturate(airframe):
    g = Gimbal(airframe)
    assert g.command(-120.0, 400.0) is False and g.limit
    assert g.target_deg == (-90.0, 320.0)
    assert g.command(45.0, -500.0) is False and g.target_deg == (30.0, -320.0)
    assert g.command(-45.0, 10.0) is True and not g.limit and g.target_deg == (-45.0, 10.0)
    g.command(-300.0, 999.0)
    for _ in range(2000):
        g.step(0.01)
    assert g.reached and (g.pitch_deg, g.yaw_deg) == (-90.0, 320.0)
    assert math.isclose(g.pitch, -math.pi / 2) and math.isclose(g.yaw, math.radians(320))
    with pytest.raises(ValueError):
        g.command(float("nan"))


def test_gimbal_rate_limit(airframe):
    g = Gimbal(airframe)
    assert airframe.gimbal.max_rate_deg_s == 120.0
    dt = 1.0 / 240
    g.command(-60.0, 0.0)
    assert math.isclose(g.time_to_reach(), 0.5)
    t, prev, steps = 0.0, g.pitch_deg, 0
    while not g.reached:
        g.step(dt)
        t += dt
        steps += 1
        assert abs(g.pitch_deg - prev) <= 120.0 * dt + 1e-9
        prev = g.pitch_deg
        assert steps < 1000
    assert abs(t - 0.5) <= dt + 1e-9 and g.pitch_deg == -60.0
    # both axes at once: the larger move sets the time; yaw moves the long way, no wrap
    g.set_angles(0.0, 300.0)
    g.command(0.0, -300.0)
    for _ in range(240):
        g.step(dt)
        assert 300.0 >= g.yaw_deg >= -300.0
    assert math.isclose(g.yaw_deg, 300.0 - 120.0, abs_tol=1e-6)


def test_gimbal_camera_pose(airframe):
    g = Gimbal(airframe)
    off = np.array(airframe.gimbal.mount_offset_m)
    pos, rot = g.camera_pose([1.0, 2.0, 3.0], [0, 0, 0, 1])
    assert np.allclose(pos, [1 + off[0], 2 + off[1], 3 + off[2]])
    assert np.allclose(rot, [[0, 0, 1], [-1, 0, 0], [0, -1, 0]])      # optical x right, y down, z fwd
    assert np.allclose(rot @ rot.T, np.eye(3)) and np.isclose(np.linalg.det(rot), 1)
    g.set_angles(-90.0, 0.0)
    _, rot = g.camera_pose([0, 0, 0], [0, 0, 0, 1])
    assert np.allclose(rot[:, 2], [0, 0, -1]) and np.allclose(rot[:, 1], [-1, 0, 0])   # image top = forward
    g.set_angles(30.0, 90.0)                                            # up 30, turned left
    _, rot = g.camera_pose([0, 0, 0], [0, 0, 0, 1])
    assert np.allclose(rot[:, 2], [0, math.cos(math.radians(30)), math.sin(math.radians(30))])
    # body yawed 90 deg (facing north), gimbal centred: looks north, mount offset rotated
    q = p.getQuaternionFromEuler([0, 0, math.pi / 2])
    pos, rot = Gimbal(airframe).camera_pose([0, 0, 10], q)
    assert np.allclose(rot[:, 2], [0, 1, 0]) and np.allclose(pos, [-off[1], off[0], 10 + off[2]])
    assert np.allclose(quat_to_matrix(q), np.array(p.getMatrixFromQuaternion(q)).reshape(3, 3))


# --- intrinsics and matrices ------------------------------------------------------------------

def test_intrinsics_and_projection(airframe):
    k = camera_intrinsics(airframe)
    assert (k.width, k.height) == tuple(airframe.camera.sim_resolution)
    assert math.isclose(k.hfov_deg, 92.0) and k.near == airframe.camera.near_m and k.far == airframe.camera.far_m
    lo, hi = zoom_range(airframe)
    assert lo == 1.0 and 3.0 < hi < 3.5
    assert math.isclose(hfov_for_zoom(hi, airframe), 35.0) and math.isclose(hfov_for_zoom(99, airframe), 35.0)
    k2 = camera_intrinsics(airframe, resolution=(640, 480), zoom=2.0)
    assert math.isclose(k2.fx, 2 * camera_intrinsics(airframe, resolution=(640, 480)).fx)
    # PyBullet's FOV matrix equals the general pinhole matrix for a centred principal point
    from scmp_sim.sim.camera import _projection_general
    m_fov = np.array(projection_matrix(k2)).reshape(4, 4).T
    assert np.allclose(m_fov, _projection_general(k2), atol=1e-6)
    d = linearise_depth(np.array([0.0, 1.0, 0.5]), 0.1, 500.0)
    assert math.isclose(d[0], 0.1, rel_tol=1e-6) and np.isinf(d[1]) and 0.1 < d[2] < 0.3


def test_off_centre_principal_point(city_scene, airframe):
    """A shifted principal point moves the image as the pinhole model says."""
    _, scene = city_scene
    k = camera_intrinsics(airframe, resolution=(200, 160))
    ks = CameraIntrinsics(k.width, k.height, k.fx, k.fy, k.cx + 20, k.cy - 10, k.hfov_deg, k.near, k.far)
    pos, rot = down_pose(airframe, densest_spot(scene.city))
    r = Renderer("tiny")
    _, _, s0 = r.render(scene, pos, rot, k)
    _, _, s1 = r.render(scene, pos, rot, ks)
    assert (s1[10:150, 40:190] == s0[20:160, 20:170]).mean() > 0.98


@pytest.mark.parametrize("kind", ["tiny", "egl"])
def test_pixel_sampling_matches_the_pinhole(kind):
    """Pixel (u, v) shows what the ray through (u + 0.5, v + 0.5) hits: a box edge a quarter
    pixel either side of a pixel centre falls on the predicted side, with any principal point."""
    from scmp_sim.sim.camera import view_matrix
    from scmp_sim.sim.render_backend import load_egl_plugin
    if kind == "egl" and not egl_status()[0]:
        pytest.skip(f"EGL does not load here: {egl_status()[1]}")
    c = p.connect(p.DIRECT)
    try:
        if kind == "egl":
            load_egl_plugin(c)
        rot = np.array([[1.0, 0, 0], [0, -1.0, 0], [0, 0, -1.0]])   # down; image right = east, down = south
        pos = np.array([0.0, 0.0, 10.0])
        for w, h, shift in ((40, 30, 0.0), (41, 31, 3.3)):
            k0 = CameraIntrinsics.from_fov(w, h, 90.0, 0.1, 100.0)
            k = CameraIntrinsics(w, h, k0.fx, k0.fy * 1.1, k0.cx + shift, k0.cy - shift, 90.0, 0.1, 100.0)
            for frac in (0.25, 0.75):
                ue, ve = math.floor(k.cx) + frac, math.floor(k.cy) + frac        # edge, pixel coords
                ex, ey = (ue - k.cx) * 10 / k.fx, (ve - k.cy) * 10 / k.fy      # ... on the ground
                vs = p.createVisualShape(p.GEOM_BOX, halfExtents=[50, 50, 0.5], physicsClientId=c)
                b = p.createMultiBody(0, -1, vs, [ex + 50, -ey - 50, -0.5], physicsClientId=c)
                _, _, _, _, seg = p.getCameraImage(w, h, view_matrix(pos, rot), projection_matrix(k, kind),
                                                   renderer=p.ER_TINY_RENDERER, physicsClientId=c)
                seg = np.asarray(seg).reshape(h, w)
                col = int(np.nonzero(seg[h - 1] >= 0)[0].min())
                row = int(np.nonzero(seg[:, w - 1] >= 0)[0].min())
                assert (col, row) == (math.floor(ue - 0.5) + 1, math.floor(ve - 0.5) + 1), (kind, w, shift, frac)
                p.removeBody(b, physicsClientId=c)
    finally:
        p.disconnect(c)


# --- renderers --------------------------------------------------------------------------------

def test_renderer_detection_and_agreement(city_scene, airframe):
    _, scene = city_scene
    auto = Renderer()
    assert auto.name in ("tiny", "egl") and resolve_renderer("tiny") == "tiny"
    with pytest.raises(ValueError):
        Renderer("vulkan")
    ok, detail = egl_status()
    if not ok:
        pytest.skip(f"EGL does not load here: {detail}")
    egl, tiny = Renderer("egl"), Renderer("tiny")
    assert egl.name == "egl"
    xy = densest_spot(scene.city)
    g = Gimbal(airframe)
    for pitch, yaw in ((-90.0, 0.0), (-30.0, 45.0)):
        g.set_angles(pitch, yaw)
        pos, rot = g.camera_pose([xy[0], xy[1], 60.0], [0, 0, 0, 1])
        k = camera_intrinsics(airframe)
        fe = egl.capture(scene, pos, rot, k)
        ft = tiny.capture(scene, pos, rot, k)
        assert fe.renderer == "egl" and ft.renderer == "tiny"
        agree = (fe.segmentation == ft.segmentation).mean()
        assert agree >= 0.98, f"pitch {pitch}: segmentation agrees on {agree:.3f} of the pixels"
        # depth: TinyRenderer's float z-buffer is exact to mm; EGL's may be 16-bit (Mesa
        # llvmpipe here): one step is z^2 (1/near - 1/far) / 65536 (0.55 m at 60 m)
        both = np.isfinite(fe.depth) & np.isfinite(ft.depth) & (fe.segmentation == ft.segmentation)
        z = ft.depth[both].astype(np.float64)
        step = z ** 2 * (1 / k.near - 1 / k.far) / 65536
        assert (np.abs(fe.depth[both] - z) <= 1.5 * step + 0.01).mean() > 0.99


# --- physics ----------------------------------------------------------------------------------

def test_sphere_rests_on_a_roof(city_scene):
    _, scene = city_scene
    city, c = scene.city, scene.physics_client
    assert len(scene.city_bodies) >= 1 and set(scene.body_class.values()) <= set(BuildingClass)
    cand = [(b.area, i) for i, b in enumerate(city.buildings)
            if i in {r.index for r in scene.mesh_set.records} and b.height > 5]
    _, i = max(cand)
    b = city.buildings[i]
    spot = b.footprint.buffer(-2.0).representative_point()
    roof = b.base + b.height
    radius = 0.25
    p.setGravity(0, 0, -9.81, physicsClientId=c)
    shape = p.createCollisionShape(p.GEOM_SPHERE, radius=radius, physicsClientId=c)
    ball = p.createMultiBody(1.0, shape, -1, [spot.x, spot.y, roof + 2.0], physicsClientId=c)
    try:
        for _ in range(480):
            p.stepSimulation(physicsClientId=c)
        (_, _, z), _ = p.getBasePositionAndOrientation(ball, physicsClientId=c)
        assert abs(z - (roof + radius)) < 0.05, f"ball at z {z:.2f}, roof at {roof:.2f}"
        contacts = p.getContactPoints(bodyA=ball, physicsClientId=c)
        assert contacts
        body_b, pos_b, normal_b = contacts[0][2], contacts[0][6], contacts[0][7]
        assert scene.identify(body_b, pos_b) == scene.identify(body_b, pos_b, normal_b)
        hit = scene.identify(body_b, pos_b)
        assert hit.kind == "building" and hit.building == i and hit.cls is b.cls, hit
        assert scene.building_at(pos_b[0], pos_b[1]) == i
        assert scene.identify(scene.ground_body, (0, 0, 0)).kind == "ground"
    finally:
        p.removeBody(ball, physicsClientId=c)


def test_grid_world_scene_and_rays(tmp_path):
    sc = load_scenario("random-10")
    city = sc.city
    assert len(city.buildings) > 100
    meshes = build_meshes(city, tmp_path)
    c = p.connect(p.DIRECT)
    try:
        scene = CityScene(city, meshes, c)
        cs = sc.cell_size
        obstacles = np.asarray(sc.mission.world.obstacles, dtype=bool)
        # an obstacle voxel with free space above: a ray from the free cell's centre down to the
        # voxel's centre hits its top face, and the hit names that voxel
        vox = [tuple(int(a) for a in v) for v in np.argwhere(obstacles)
               if v[2] + 1 >= obstacles.shape[2] or not obstacles[v[0], v[1], v[2] + 1]]
        assert vox
        checked = 0
        for x, y, z in vox[:: max(1, len(vox) // 10)]:
            centre = np.array([(x + 0.5) * cs, (y + 0.5) * cs, (z + 0.5) * cs])
            res = p.rayTest((centre + [0, 0, cs]).tolist(), centre.tolist(), physicsClientId=c)[0]
            body, frac, pos = res[0], res[2], res[3]
            assert body in scene.body_class, (x, y, z, res)
            assert abs(pos[2] - (z + 1) * cs) < 1e-3 and abs(frac - 0.5) < 1e-4
            hit = scene.identify(body, pos, res[4])
            assert city.buildings[hit.building].source_id == f"cell/{x},{y},{z}"
            checked += 1
        # a ray through free cells only hits nothing
        free = np.argwhere(~obstacles.any(axis=2))
        if len(free):
            x, y = free[0]
            res = p.rayTest([(x + .5) * cs, (y + .5) * cs, obstacles.shape[2] * cs],
                            [(x + .5) * cs, (y + .5) * cs, 0.5], physicsClientId=c)[0]
            assert res[0] == -1
        assert checked >= 5
        # and it renders: straight down over the middle, voxels in the mask
        k = camera_intrinsics(resolution=(96, 96))
        rot = np.array([[1.0, 0, 0], [0, -1.0, 0], [0, 0, -1.0]])
        _, _, seg = Renderer("tiny").render(scene, [50.0, 50.0, 200.0], rot, k)
        occupied = obstacles.any(axis=2).mean()          # share of columns with a voxel
        footprint = (100.0 / (2 * 200.0 * math.tan(math.radians(k.hfov_deg) / 2))) ** 2   # grid's share of the image
        assert (seg >= 0).mean() > 0.5 * occupied * footprint
        assert all(city.buildings[i].source_id.startswith("cell/") for i in np.unique(seg[seg >= 0]))
        scene.close()
    finally:
        p.disconnect(c)


@pytest.mark.parametrize("look", ["plain", "city"])
def test_building_at_stacked_and_walls(tmp_path, look):
    from shapely.geometry import box

    from scmp_sim.world.city import Building, City
    from scmp_sim.world.geo import GeoFrame
    bs = (Building(box(0, 0, 10, 10), 10, BuildingClass.OBSTACLE, "a"),
          Building(box(0, 0, 10, 10), 10, BuildingClass.SPARSE, "b", base=10),
          Building(box(10, 0, 20, 10), 4, BuildingClass.MEDIUM, "c"),
          Building(box(40, 40, 41, 41), 1, BuildingClass.IGNORED, "d", ignored_reason="shed"))
    city = City("t", GeoFrame(45.5, -122.5), bs)
    c = p.connect(p.DIRECT)
    try:
        rc = p.connect(p.DIRECT)                                   # a render client of the caller's
        scene = CityScene(city, build_meshes(city, tmp_path), c, rc, uav_visual=False, look=look)
        pos, rot = np.array([10.0, 5.0, 50.0]), np.array([[1.0, 0, 0], [0, -1, 0], [0, 0, -1]])
        k = camera_intrinsics(resolution=(64, 48), hfov_deg=20.0)
        _, depth, seg = Renderer("tiny").render(scene, pos, rot, k)
        if look == "plain":
            assert set(np.unique(seg).tolist()) == {GROUND, 1, 2}      # 0 is under 1; 3 is ignored
            assert abs(depth[24, 16] - 30.0) < 0.01 and abs(depth[24, 48] - 46.0) < 0.01
        else:
            # the roofs of 1 and 2 below; 0 is under 1 but for its eaves, which may overhang 1's
            # walls; 3 (the shed, 40 m away) is out of view; trees would be CLUTTER
            labels = set(np.unique(seg).tolist())
            assert {GROUND, 1, 2} <= labels <= {GROUND, CLUTTER, 0, 1, 2}
            assert seg[24, 16] == 1 and seg[24, 48] == 2
            for u, v, i in ((16, 24, 1), (48, 24, 2)):                # on the roof surface to 1 cm
                ray = rot @ np.array([(u + 0.5 - k.cx) / k.fx, (v + 0.5 - k.cy) / k.fy, 1.0])
                x, y, z = pos + depth[v, u] * ray
                assert abs(z - surface_height(bs[i], scene.city_look.specs[i], x, y)) < 0.01, (i, z)
            vs, us = np.nonzero(seg == 0)
            for u, v in zip(us, vs):                                   # 0's pixels: its eaves only
                ray = rot @ np.array([(u + 0.5 - k.cx) / k.fx, (v + 0.5 - k.cy) / k.fy, 1.0])
                x, y, z = pos + depth[v, u] * ray
                assert not bs[1].footprint.contains(shapely.Point(x, y)) and z <= 10.0 + 1e-3
        assert scene.building_at(5, 5) == 1                       # tallest when no z
        assert scene.building_at(5, 5, 3.0) == 0 and scene.building_at(5, 5, 15.0) == 1
        assert scene.building_at(15, 5) == 2 and scene.building_at(10.2, 5, 2.0) == 2
        assert scene.building_at(9.8, 5, 2.0) == 0
        assert scene.building_at(30, 30) is None and scene.building_at(40.5, 40.5) is None   # ignored: not meshed
        assert sorted(scene.body_class.values()) == sorted([BuildingClass.SPARSE, BuildingClass.MEDIUM,
                                                            BuildingClass.OBSTACLE])
        scene.close()
        assert p.isConnected(rc)                                   # the caller's: left connected
        p.disconnect(rc)
    finally:
        p.disconnect(c)


def test_class_meshes_split_past_pybullet_limits(tmp_path, monkeypatch):
    """A class too big for one PyBullet mesh shape goes in several bodies; hits still name
    the right building."""
    from scmp_sim.sim import scene as scene_mod
    monkeypatch.setattr(scene_mod, "MAX_MESH_VERTICES", 500)
    sc = load_scenario("random-10")
    meshes = build_meshes(sc.city, tmp_path)
    c = p.connect(p.DIRECT)
    try:
        scene = CityScene(sc.city, meshes, c)
        n_cls = len(meshes.meshes)
        assert len(scene.city_bodies) > n_cls
        assert sorted(np.concatenate(list(scene.body_buildings.values())).tolist()) == \
            sorted(r.index for r in meshes.records)
        obstacles = np.asarray(sc.mission.world.obstacles, dtype=bool)
        checked = 0
        for r in meshes.records[::7]:
            b = sc.city.buildings[r.index]
            i, j, k = (int(v) for v in r.source_id.split("/")[1].split(","))
            if k + 1 < obstacles.shape[2] and obstacles[i, j, k + 1]:
                continue                                          # the ray would start inside a voxel
            x, y = b.centroid
            top = b.base + b.height
            res = p.rayTest([x, y, top + 0.5], [x, y, top - 0.5], physicsClientId=c)[0]
            assert res[0] in scene.body_class
            hit = scene.identify(res[0], res[3], res[4])
            assert hit.kind == "building" and abs(res[3][2] - top) < 1e-3
            assert hit.building == r.index, (hit, r)
            checked += 1
        assert checked >= 10
        scene.close()
    finally:
        p.disconnect(c)


def test_auto_falls_back_when_egl_fails(tmp_path, monkeypatch):
    from shapely.geometry import box

    from scmp_sim.sim import render_backend
    from scmp_sim.sim.render_backend import RendererError
    from scmp_sim.world.city import Building, City
    from scmp_sim.world.geo import GeoFrame
    monkeypatch.setattr(render_backend, "_egl_probe", (False, "SCMP_EGL fail: no display (test)"))
    monkeypatch.delenv("SCMP_RENDERER", raising=False)
    assert Renderer().name == "tiny" and Renderer("auto").name == "tiny"
    monkeypatch.setattr(render_backend, "_egl_probe", (True, "llvmpipe (LLVM 15)"))
    assert Renderer().name == "tiny" and Renderer("egl").name == "egl"   # software GL: auto keeps tiny
    monkeypatch.setattr(render_backend, "_egl_probe", (True, "NVIDIA H100/PCIe/SSE2"))
    assert Renderer().name == "egl"
    monkeypatch.setenv("SCMP_RENDERER", "tiny")
    assert Renderer().name == "tiny"
    monkeypatch.setattr(render_backend, "_egl_probe", (False, "SCMP_EGL fail: no display (test)"))
    city = City("t", GeoFrame(45.5, -122.5), (Building(box(0, 0, 10, 10), 5, BuildingClass.SPARSE, "a"),))
    c = p.connect(p.DIRECT)
    try:
        scene = CityScene(city, build_meshes(city, tmp_path), c)
        with pytest.raises(RendererError, match="no display"):
            Renderer("egl").render(scene, [5, 5, 30], np.diag([1.0, -1.0, -1.0]), camera_intrinsics(resolution=(8, 8)))
        scene.close()
    finally:
        p.disconnect(c)
