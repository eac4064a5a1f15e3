"""The ground filled in rather than rasterised (scmp_sim.sim.camera: Renderer.fill_ground,
ground_mask; scmp_sim.sim.scene: ground_hidden, ground_rgb): the same picture as PyBullet's
TinyRenderer draws with the ground slab in it, over the real synthetic-50 city, at views from
straight down to across the city, from the onboard camera and the video's chase camera.

The one-colour ground fill is the 'plain' look's mechanism (a slab that can be rasterised, one
colour per light, :meth:`CityScene.set_ground_colour`), so those tests build the scene with
``look="plain"``; the 'city' look computes every ground pixel from its ground cover (see
tests/test_city_look.py) and only the chase view's equality with a full render is checked in both."""

from __future__ import annotations

import math

import numpy as np
import pybullet as p
import pytest
from test_video import world  # noqa: F401  (the synthetic-50 city scene, city look, one per module)

from scmp_sim.sim.camera import Renderer, camera_intrinsics, empty_pixels, ground_mask, sky_rows
from scmp_sim.sim.chase import ChaseCamera, ChaseSettings, look_at
from scmp_sim.sim.gimbal import gimbal_rotation, quat_to_matrix
from scmp_sim.sim.scene import GROUND_RGBA, CityScene
from scmp_sim.vehicle import CameraIntrinsics
from scmp_sim.vehicle.segmentation import GROUND, SKY
from scmp_sim.world.mesh import build_meshes
from scmp_sim.world.scenario import load_scenario

#: The renderer's ground pass: .ci/run runs these again as a plainer CPU computes (pyproject.toml).
pytestmark = pytest.mark.numerics


@pytest.fixture(scope="module")
def plain_world():
    """The synthetic-50 city in the 'plain' look (ground slab, class colours)."""
    sc = load_scenario("synthetic-50")
    client = p.connect(p.DIRECT)
    scene = CityScene(sc.city, build_meshes(sc.city, None), client, look="plain")
    yield sc, scene
    scene.close()
    p.disconnect(client)


def _quat(roll, pitch, yaw):
    return np.asarray(p.getQuaternionFromEuler([roll, pitch, yaw]), dtype=float)


def test_filled_ground_is_the_rasterised_ground(plain_world):
    """Onboard views (gimbal from nadir to +30 deg, the body rolled and pitched a little): the
    filled render's RGB and segmentation equal the full render's but for a few horizon pixels,
    its ground depth is the full render's to 1%, everything else identical."""
    sc, scene = plain_world
    r = Renderer("tiny")
    k = camera_intrinsics(resolution=(160, 160))
    rng = np.random.default_rng(7)
    b = sc.city.bounds()
    n = rgb_bad = seg_bad = ground = 0
    for pitch_deg in (-90.0, -60.0, -30.0, 0.0, 30.0) * 3:
        pos = np.array([rng.uniform(b[0], b[2]), rng.uniform(b[1], b[3]), rng.uniform(8.0, 60.0)])
        q = _quat(rng.normal(0, 0.1), rng.normal(0, 0.1), rng.uniform(-math.pi, math.pi))
        rot = quat_to_matrix(q) @ gimbal_rotation(math.radians(pitch_deg), 0.0)
        rgb, depth, seg = r.render(scene, pos, rot, k, uav_pose=(pos, q))
        assert r.last_ground == "filled"
        rgb0, depth0, seg0 = r.render(scene, pos, rot, k, uav_pose=(pos, q), fill_ground=False)
        assert r.last_ground == "drawn"
        n += seg.size
        rgb_bad += int(np.any(rgb != rgb0, axis=2).sum())
        seg_bad += int((seg != seg0).sum())
        g = (seg == GROUND) & (seg0 == GROUND)
        ground += int(g.sum())
        assert np.allclose(depth[g], depth0[g], rtol=0.01)
        other = (seg == seg0) & (seg != GROUND)
        assert np.array_equal(depth[other], depth0[other])
    assert ground > 0.3 * n                 # the ground is most of what these views see
    assert rgb_bad <= 1e-4 * n and seg_bad <= 1e-4 * n, (rgb_bad, seg_bad, n)


@pytest.mark.parametrize("look", ["plain", "city"])
def test_chase_view_fills_the_ground_and_matches_a_full_render(request, look):
    """The chase view (render_rgb, no segmentation) is a full render's RGB: in the plain look
    with the ground filled against the rasterised slab; in the city look (ground always
    computed) against render()'s frame with segmentation."""
    sc, scene = request.getfixturevalue("plain_world" if look == "plain" else "world")
    assert scene.look == look
    b = sc.city.bounds()
    rng = np.random.default_rng(3)
    chase_r, full_r = Renderer("tiny"), Renderer("tiny")
    bad = n = 0
    for _ in range(8):
        pos = np.array([rng.uniform(b[0], b[2]), rng.uniform(b[1], b[3]), rng.uniform(5.0, 40.0)])
        a = rng.uniform(-math.pi, math.pi)
        sample = type("S", (), dict(t=0.0, position=pos, velocity=np.array([5 * math.cos(a), 5 * math.sin(a), 0.0]),
                                    attitude=np.array([0.0, 0.0, 0.0, 1.0])))()
        chase = ChaseCamera(scene, chase_r, size=(160, 180), settings=ChaseSettings(ring=False, render_scale=1.0))
        img = chase(sample)
        assert chase_r.last_ground == "filled" and img.shape == (180, 160, 3)
        eye, rot = ChaseCamera(scene, full_r, size=(160, 180)).pose(sample)
        ref, _, _ = full_r.render(scene, eye, rot, chase.intrinsics, uav_pose=(pos, sample.attitude), fill_ground=False)
        bad += int(np.any(img != ref, axis=2).sum())
        n += ref.shape[0] * ref.shape[1]
    assert bad <= 1e-4 * n, (bad, n)


def test_ground_is_drawn_with_shadows_below_the_near_plane_and_when_asked(plain_world):
    sc, scene = plain_world
    k = camera_intrinsics(resolution=(32, 32))
    down = np.diag([1.0, -1.0, -1.0])
    r = Renderer("tiny", shadow=True)
    r.render(scene, [5.0, 5.0, 30.0], down, k)
    assert r.last_ground == "drawn" and scene.ground_rgb("tiny", r.light_direction, shadow=True) is None
    r = Renderer("tiny")
    r.render(scene, [5.0, 5.0, 0.5 * k.near], down, k)
    assert r.last_ground == "drawn"
    r = Renderer("tiny", fill_ground=False)
    r.render_rgb(scene, [5.0, 5.0, 30.0], down, k)
    assert r.last_ground == "drawn"


def test_ground_colour_follows_set_ground_colour(plain_world):
    """A new ground colour (the data-set renderer tints it) is sampled again: the filled render
    still equals the full one."""
    sc, scene = plain_world
    r = Renderer("tiny")
    k = camera_intrinsics(resolution=(48, 48))
    pos, rot = [20.0, 20.0, 40.0], look_at([20.0, 20.0, 40.0], [60.0, 60.0, 0.0])
    before = scene.ground_rgb("tiny", r.light_direction)
    try:
        scene.set_ground_colour([0.2, 0.3, 0.9], kind="tiny")
        after = scene.ground_rgb("tiny", r.light_direction)
        assert not np.array_equal(before, after)
        filled = r.render_rgb(scene, pos, rot, k)
        full = r.render_rgb(scene, pos, rot, k, fill_ground=False)
        assert np.any(np.all(filled == after, axis=2)) and np.array_equal(filled, full)
    finally:
        scene.set_ground_colour(GROUND_RGBA, kind="tiny")
    assert np.array_equal(scene.ground_rgb("tiny", r.light_direction), before)


def test_ground_mask_row_path_equals_the_per_pixel_path():
    """Cameras without roll take the per-row path; a roll of 1e-300 rad (numerically none) forces
    the per-pixel one: the same pixels and depths, from points inside and outside the slab."""
    k = CameraIntrinsics.from_fov(96, 72, 60.0, near=0.5, far=600.0)
    rng = np.random.default_rng(11)
    extent = (-300.0, -200.0, 400.0, 500.0)
    empty = rng.random((72, 96)) < 0.8
    hit = 0
    for _ in range(100):
        eye = np.array([rng.uniform(-600, 700), rng.uniform(-500, 800), rng.uniform(1.0, 80.0)])
        target = eye + np.array([rng.normal(), rng.normal(), rng.uniform(-0.8, 0.2)])
        rot = look_at(eye, target)
        assert rot[2, 0] == 0.0
        m1, d1 = ground_mask(k, eye, rot, extent, empty, with_depth=True)
        rolled = rot.copy()
        rolled[2, 0] = 1e-300
        m2, d2 = ground_mask(k, eye, rolled, extent, empty, with_depth=True)
        assert int((m1 != m2).sum()) <= 2
        both = m1 & m2
        assert np.allclose(d1[both], d2[both], rtol=1e-6) and np.all(np.isinf(d1[~m1]))
        assert not (m1 & ~empty).any()
        hit += int(m1.sum())
    assert hit > 0


@pytest.mark.parametrize("near,far", [(0.5, 300.0), (0.2, 300.0), (0.1, 100.0), (0.1, 500.0), (0.5, 2000.0)])
def test_the_city_look_finds_the_empty_pixels_at_any_near_and_far(world, near, far):
    """TinyRenderer's cleared z-buffer reads 1 give or take two float32 steps, by near and far
    (0.99999994 at the chase view's 0.5 / 300 m): the city look takes the pixels where nothing
    was drawn from PyBullet's segmentation (empty_pixels), so at every pair of planes the sky is
    exactly there (infinite depth, segmentation SKY, the sky colour) and the ground is computed
    below the horizon."""
    sc, scene = world
    b = sc.city.bounds()
    eye = np.array([(b[0] + b[2]) / 2, (b[1] + b[3]) / 2, 12.0])
    rot = look_at(eye, eye + np.array([30.0, 10.0, 2.0]))          # across the city, the horizon in view
    k = CameraIntrinsics.from_fov(96, 72, 60.0, near=near, far=far)
    r = Renderer("tiny")
    rgb, depth, seg = r.render(scene, eye, rot, k)
    _, zbuf, seg_raw = r.render_raw(scene, eye, rot, k)      # the same bodies culled as render's
    nothing = empty_pixels(seg_raw)
    assert nothing.any() and (~nothing).any()
    assert np.all(np.abs(zbuf[nothing].astype(np.float64) - 1.0) < 1e-6)
    sky = ~np.isfinite(depth)
    assert np.array_equal(sky, seg == SKY)
    assert sky[: k.height // 4].all()                       # looking 4 deg up: the top rows are sky
    assert (seg == GROUND).sum() > 0.08 * seg.size          # and the ground is there below the horizon
    assert np.array_equal(rgb[sky], sky_rows(k.height)[np.nonzero(sky)[0]])
    assert not sky[seg_raw >= 0].any()                      # what was drawn keeps its depth


def test_sky_is_painted_in_the_compose_pass(world):
    """The city look paints each pixel of infinite depth with its row's sky colour in the same
    numba pass as the ground (sky_rows: SKY_TOP at the top to SKY_HORIZON at the bottom): the
    picture a separate numpy pass over the sky pixels gave; the ground is not painted sky."""
    sc, scene = world
    b = sc.city.bounds()
    r = Renderer("tiny")
    for z, target in ((15.0, (40.0, 0.0, -2.0)), (40.0, (10.0, 30.0, -20.0))):
        eye = np.array([(b[0] + b[2]) / 2, (b[1] + b[3]) / 2, z])
        rot = look_at(eye, eye + np.array(target))
        k = CameraIntrinsics.from_fov(120, 90, 70.0, near=0.5, far=300.0)
        rgb, depth, seg = r.render(scene, eye, rot, k)
        sky = ~np.isfinite(depth)
        grad = sky_rows(k.height)
        assert sky.sum() > 300 and np.array_equal(rgb[sky], grad[np.nonzero(sky)[0]])
        ground = seg == GROUND
        as_sky = np.all(rgb == grad[:, None, :], axis=2) & ground
        assert ground.sum() > 1000 and as_sky.sum() < 0.01 * ground.sum()
