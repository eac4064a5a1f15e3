"""The 'city' look of the render clients (scmp_sim.sim.scene look="city", scmp_sim.sim.look.city_look,
Renderer._render_city) on a small hand-made city in a real PyBullet scene rendered by
TinyRenderer: view culling never changes a frame; segmentation gives buildings their index,
trees and sheds CLUTTER, the computed ground GROUND at the exact plane depth, the sky SKY; the
ground follows the ground cover's materials; sun shadows darken what a tall building hides and
nothing else; walls and roofs take their own atlas colours and a colour draw changes colours but
not labels; one colour distribution for every class (the plain look's depends on the class); the
light probe depends on the light and is cached.

Units: metres, local ENU (x east, y north, z up)."""

from __future__ import annotations

import inspect
import math

import cv2
import numpy as np
import pybullet as p
import pytest
import shapely
from shapely.geometry import box

from scmp_sim.sim.camera import Renderer, camera_intrinsics
from scmp_sim.sim.chase import look_at
from scmp_sim.sim.look import materials
from scmp_sim.sim.look.city_look import atlas_seed, building_atlas
from scmp_sim.sim.look.ground_cover import LAWN, MATERIALS, STREET
from scmp_sim.sim.look.roofs import SURFACES, render_geometry, surface_height
from scmp_sim.sim.scene import CityScene
from scmp_sim.vehicle.segmentation import CLUTTER, GROUND, SKY
from scmp_sim.world.city import Building, BuildingClass, City
from scmp_sim.world.mesh import build_meshes, building_colour
from scmp_sim.world.synthetic import PORTLAND_GATEWAY, Street


def _b(fp, h, cls, sid, reason=""):
    return Building(footprint=fp, height=h, cls=cls, source_id=sid, height_rule="height", ignored_reason=reason)


#: Three houses and a duplex west of a crossing, an apartment block north-east, a tall commercial
#: building south-east (the easternmost thing: the shadow test's sun comes from the east), a shed.
#: The city look's numba pixel pass: .ci/run runs these again as a plainer CPU computes.
pytestmark = pytest.mark.numerics

HAND = (
    _b(box(-50, 10, -38, 20), 6.0, BuildingClass.SPARSE, "house-1"),       # 0
    _b(box(-30, 10, -18, 20), 6.5, BuildingClass.SPARSE, "house-2"),       # 1
    _b(box(-50, -25, -38, -15), 5.5, BuildingClass.SPARSE, "house-3"),     # 2
    _b(box(-28, -26, -10, -14), 7.0, BuildingClass.MEDIUM, "duplex"),      # 3
    _b(box(10, 10, 40, 30), 14.0, BuildingClass.DENSE, "apartments"),      # 4
    _b(box(20, -40, 36, -20), 25.0, BuildingClass.OBSTACLE, "shop"),       # 5
    _b(box(-47, 24, -43, 27), 2.5, BuildingClass.IGNORED, "shed", "footprint < 30 m2"),   # 6
)
APARTMENTS, SHOP, SHED = 4, 5, 6
#: A north-south and an east-west street (14 m wide) crossing at the origin.
STREETS = (Street("x", 0.0, 14.0, False), Street("y", 0.0, 14.0, True))
K = camera_intrinsics(resolution=(160, 160), hfov_deg=90.0)
NADIR_EYE = np.array([0.0, 0.0, 120.0])
OBLIQUE_EYE = np.array([-60.0, -70.0, 45.0])


def _city(buildings=HAND) -> City:
    return City("look", PORTLAND_GATEWAY, tuple(buildings), source="test")


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    city = _city()
    client = p.connect(p.DIRECT)
    sc = CityScene(city, build_meshes(city, tmp_path_factory.mktemp("meshes")), client, render_kind="tiny",
                   uav_visual=False, look="city", look_seed=0, streets=STREETS)
    assert sc.city_look is not None and len(sc.city_look.ground.trees) > 0
    yield sc
    sc.close()
    p.disconnect(client)


def nadir():
    return NADIR_EYE, look_at(NADIR_EYE, [0.0, 0.0, 0.0])


def oblique():
    return OBLIQUE_EYE, look_at(OBLIQUE_EYE, [10.0, 0.0, 0.0])


def rays(k, rot) -> np.ndarray:
    """(H, W, 3) ENU ray per pixel centre, scaled to unit depth along the optical axis."""
    u, v = np.meshgrid(np.arange(k.width) + 0.5, np.arange(k.height) + 0.5)
    cam = np.stack([(u - k.cx) / k.fx, (v - k.cy) / k.fy, np.ones_like(u)], axis=-1)
    return cam @ np.asarray(rot, dtype=float).T


def world_points(k, eye, rot, depth) -> np.ndarray:
    """(H, W, 3) ENU point per pixel from its depth (nan where the depth is inf)."""
    d = np.where(np.isfinite(depth), depth, np.nan).astype(np.float64)
    return np.asarray(eye, dtype=float) + d[..., None] * rays(k, rot)


def pixel_of(k, eye, rot, pt) -> tuple[int, int]:
    q = (np.asarray(pt, dtype=float) - eye) @ rot
    return int(k.fx * q[0] / q[2] + k.cx), int(k.fy * q[1] / q[2] + k.cy)


def outline(b: Building, spec):
    """The roof's outline from above: the footprint, grown by a pitched roof's eave overhang."""
    if spec.shape == "flat" or spec.overhang_m <= 0:
        return b.footprint
    return b.footprint.buffer(spec.overhang_m, join_style="mitre", mitre_limit=spec.mitre_limit)


def test_culling_does_not_change_the_frame(scene):
    """Bodies hidden by the frustum cull of one view and shown again by the next give the frame
    a render with every body shown gives, and the cull of a view hides only what it cannot see."""
    r = Renderer("tiny")
    rw = scene.render_world("tiny")
    total = len(rw.cull[0])
    assert total == len(rw.look_bodies) + len(rw.tree_bodies)
    eye_a = np.array([-75.0, 0.0, 12.0])                                # low, looking east along the street
    rot_a = look_at(eye_a, [-40.0, 0.0, 3.0])
    k = camera_intrinsics(resolution=(128, 96), hfov_deg=60.0)
    # every body shown (a cull from 300 m up with a 170 deg view sees them all), then the raw
    # rasterisation of view A without any cull
    assert scene.cull("tiny", [0.0, 0.0, 300.0], look_at([0.0, 0.0, 300.0], [0.0, 0.0, 0.0]),
                      camera_intrinsics(resolution=(64, 64), hfov_deg=170.0)) == total
    full = r.render_raw(scene, eye_a, rot_a, k)
    n_a = scene.cull("tiny", eye_a, rot_a, k)
    assert 0 < n_a < total, "view A must cull something for the test to mean anything"
    culled = r.render_raw(scene, eye_a, rot_a, k)
    for a, b in zip(full, culled):
        assert np.array_equal(a, b)
    frame_a = r.render(scene, eye_a, rot_a, k)
    # a very different view (straight down on the apartments' roof): hides most of A's bodies
    eye_b = np.array([25.0, 20.0, 30.0])
    shown_a = rw.cull[3].copy()
    n_b = scene.cull("tiny", eye_b, look_at(eye_b, [25.0, 20.0, 0.0]), k)
    assert n_b < total and (shown_a & ~rw.cull[3]).any()
    again = r.render(scene, eye_a, rot_a, k)
    for a, b in zip(frame_a, again):
        assert np.array_equal(a, b)
    # with the shadow pass off, the culled frame's buildings are the all-bodies rasterisation's
    scene.city_look.shadows = False
    try:
        rgb, _, seg = r.render(scene, eye_a, rot_a, k)
    finally:
        scene.city_look.shadows = True
    assert (seg >= 0).sum() > 500 and np.array_equal(rgb[seg >= 0], full[0][..., :3][seg >= 0])


def test_segmentation_labels_and_ground_depth(scene):
    """Buildings have their index (their pixels lie on their rendered body), the shed and the
    trees CLUTTER, the ground GROUND at the depth where the pixel's ray meets z = 0, the sky SKY."""
    city, look = scene.city, scene.city_look
    eye, rot = oblique()
    _, depth, seg = Renderer("tiny").render(scene, eye, rot, K)
    labels = set(np.unique(seg).tolist())
    assert labels == {SKY, GROUND, CLUTTER, 0, 1, 2, 3, 4, 5}, labels       # 6 (the shed) is never a label
    pts = world_points(K, eye, rot, depth)
    for i in range(6):
        b, spec = city.buildings[i], look.specs[i]
        q = pts[seg == i]
        top = float(np.asarray(render_geometry(b, spec).vertices)[:, 2].max())
        d = shapely.distance(outline(b, spec), shapely.points(q[:, :2]))
        assert d.max() < 0.05 and q[:, 2].max() < top + 0.02 and q[:, 2].min() > b.base - 0.02, i
    # ground: the exact ray-plane depth, z = 0
    g = seg == GROUND
    ray_z = rays(K, rot)[..., 2]
    assert g.sum() > 0.3 * g.size
    assert np.allclose(depth[g], -eye[2] / ray_z[g], rtol=1e-5)
    assert np.abs(pts[g][:, 2]).max() < 1e-3
    # sky: no depth, and every sky ray misses the ground before the far plane
    s = seg == SKY
    assert np.isinf(depth[s]).all() and s[0].all()
    assert np.all((ray_z[s] >= 0) | (-eye[2] / np.where(ray_z[s] < 0, ray_z[s], -1.0) > K.far))
    # trees: CLUTTER pixels away from the shed lie in a tree crown
    t = look.ground.trees
    c = pts[seg == CLUTTER]
    shed = city.buildings[SHED].footprint.buffer(1.0)
    c = c[~shapely.contains_xy(shed, c[:, 0], c[:, 1])]
    assert len(c) > 50
    dxy = np.hypot(c[:, None, 0] - t.x[None], c[:, None, 1] - t.y[None]) / (t.crown_radius_m[None] * 1.1 + 0.2)
    near = np.argmin(dxy, axis=1)
    assert (dxy[np.arange(len(c)), near] <= 1.0).all()
    assert (c[:, 2] <= t.top_m[near] + 0.2).all() and (c[:, 2] >= -1e-3).all()
    # the shed from above: CLUTTER (its own roof, or a crown over it)
    eye, rot = nadir()
    _, _, seg = Renderer("tiny").render(scene, eye, rot, K)
    cx, cy = city.buildings[SHED].centroid
    u, v = pixel_of(K, eye, rot, [cx, cy, 2.0])
    assert seg[v, u] == CLUTTER
    rw = scene.render_world("tiny")
    assert rw.lut[rw.look_bodies[SHED]] == CLUTTER and all(rw.lut[u] == CLUTTER for u in rw.tree_bodies)


def test_ground_pixels_follow_the_ground_cover(scene):
    """Every ground pixel is its world point's material colour (the palettes' first colours
    here) times one grain factor and the probe light: streets grey, lawns green."""
    look = scene.city_look
    saved = (look.ground_colours.copy(), look.shadows)
    r = Renderer("tiny")
    try:
        look.ground_colours = materials.ground_palette(None, MATERIALS)
        look.shadows = False
        eye, rot = nadir()
        rgb, depth, seg = r.render(scene, eye, rot, K)
    finally:
        look.ground_colours, look.shadows = saved
    g = seg == GROUND
    pts = world_points(K, eye, rot, depth)[g]
    mat = look.ground.material_at(pts[:, 0], pts[:, 1])
    # the renderer takes the material up to 0.3 m off the point (edges wander): keep the pixels
    # whose material is the same everywhere within that reach
    same = np.ones(len(mat), bool)
    for dx in (-0.31, 0.0, 0.31):
        for dy in (-0.31, 0.0, 0.31):
            same &= look.ground.material_at(pts[:, 0] + dx, pts[:, 1] + dy) == mat
    assert same.mean() > 0.5
    g[g] = same
    pts, mat = pts[same], mat[same]
    light = scene.ground_rgb("tiny", r.light_direction).astype(float)
    want = materials.ground_palette(None, MATERIALS)[mat] * light
    ratio = (rgb[g].astype(float) + 0.5) / want          # the grain factor, one per pixel
    assert np.percentile(ratio.max(axis=1) - ratio.min(axis=1), 99) < 0.03
    span = 1.0 + 2.6 * look.grain + 0.03                 # fine grain + patches (1.6 x grain on soft ground)
    assert ratio.min() > 2 - span and ratio.max() < span
    street, lawn = rgb[g][mat == STREET].astype(float), rgb[g][mat == LAWN].astype(float)
    assert len(street) > 200 and len(lawn) > 50
    def spread(c):
        return (c.max(axis=1) - c.min(axis=1)).mean()

    assert spread(street) < 8 and spread(lawn) > 30                     # street grey, lawn coloured
    lum = np.array([0.2126, 0.7152, 0.0722])
    assert (street @ lum).mean() < (lawn @ lum).mean()                  # ... and darker (to the eye)
    m = lawn.mean(axis=0)
    assert m[1] > 1.3 * m[0] and m[1] > 1.8 * m[2]                      # green dominant


def test_shadows_darken_what_a_tall_building_hides(scene):
    """Low sun from the east: the ground just west of the 25 m commercial building is shadowed
    (it keeps 1 - shadow_strength of its light), as it is not with the sun high in the west or
    with shadows off; a point east of everything is the same either way."""
    look = scene.city_look
    eye, rot = nadir()
    west, east = [15.0, -30.0, 0.0], [45.0, -30.0, 0.0]            # 5 m west / 9 m east of its walls
    pw, pe = pixel_of(K, eye, rot, west), pixel_of(K, eye, rot, east)
    out = {}
    try:
        for name, light in (("east", (1.0, 0.0, 0.35)), ("west", (-0.5, 0.0, 1.0))):
            r = Renderer("tiny", light_direction=light)
            for shadows in (True, False):
                look.shadows = shadows
                rgb, _, seg = r.render(scene, eye, rot, K)
                assert seg[pw[1], pw[0]] == GROUND and seg[pe[1], pe[0]] == GROUND
                out[name, shadows] = (rgb[pw[1], pw[0]].astype(float), rgb[pe[1], pe[0]].astype(float),
                                      scene.ground_rgb("tiny", r.light_direction).astype(float))
    finally:
        look.shadows = True
    keep = 1.0 - look.shadow_strength
    w_on, e_on, light_e = out["east", True]
    w_off, e_off, _ = out["east", False]
    assert np.abs(w_on - np.floor(w_off * keep + 0.5)).max() <= 1 and w_on.sum() < 0.7 * w_off.sum()
    assert np.array_equal(e_on, e_off)
    w_on_w, _, light_w = out["west", True]
    assert np.array_equal(w_on_w, out["west", False][0])
    assert (w_on / light_e).sum() < 0.7 * (w_on_w / light_w).sum()     # darker than under the west sun


def _surface_pixels(scene, k, eye, rot, depth, seg, i):
    """(wall pixels, roof pixels) masks of building i (a flat roof): walls on the footprint's
    edge below the deck, the deck well inside the parapet and off the rooftop equipment."""
    b, spec = scene.city.buildings[i], scene.city_look.specs[i]
    pts = world_points(k, eye, rot, depth)
    on = seg == i
    q = pts[on]
    deck = b.base + spec.eave_height_m
    edge = shapely.distance(b.footprint.exterior, shapely.points(q[:, :2])) < 0.05
    inner = b.footprint.buffer(-(spec.parapet_width_m + 0.5))
    sh = surface_height(b, spec, q[:, 0], q[:, 1])
    wall, roof = np.zeros(on.shape, bool), np.zeros(on.shape, bool)
    wall[on] = edge & (q[:, 2] < deck - 0.5)
    roof[on] = shapely.contains_xy(inner, q[:, 0], q[:, 1]) & (np.abs(q[:, 2] - deck) < 0.02) & (np.abs(sh - deck) < 1e-6)
    return wall, roof


def test_walls_and_roof_take_their_atlas_columns_and_colour_draws_change_colours_only(scene):
    look = scene.city_look
    spec = look.specs[APARTMENTS]
    assert spec.shape == "flat"
    eye = np.array([0.0, -25.0, 32.0])
    rot = look_at(eye, [25.0, 20.0, 7.0])
    r = Renderer("tiny")
    look.shadows = False
    try:
        rgb, depth, seg = r.render(scene, eye, rot, K)
        wall, roof = _surface_pixels(scene, K, eye, rot, depth, seg, APARTMENTS)
        assert wall.sum() > 100 and roof.sum() > 100
        # the atlas row of the building (its slot among the look's buildings), colour draw 0
        atlas = building_atlas(len(look.specs), atlas_seed(scene.look_seed, 0)).astype(float)
        row = sorted(look.specs).index(APARTMENTS)
        w_col, r_col = atlas[row, SURFACES.index("wall")], atlas[row, SURFACES.index("roof")]
        # TinyRenderer scales a texel by one light factor per face: the pixel over its texel has
        # equal channels (to rounding)
        for mask, col in ((wall, w_col), (roof, r_col)):
            ratio = (rgb[mask].astype(float) + 0.5) / (col + 0.5)
            assert np.percentile(ratio.max(axis=1) - ratio.min(axis=1), 95) < 0.06, col
        def chroma(c):
            return c / c.sum(axis=-1, keepdims=True)

        assert np.abs(chroma(w_col) - chroma(r_col)).max() > 0.02, "seed 0 must give this wall and roof other hues"
        assert np.abs(chroma(rgb[wall].astype(float).mean(0)) - chroma(rgb[roof].astype(float).mean(0))).max() > 0.02
        # colour draw 1: other colours on the buildings and trees, the same labels, the same ground
        scene.use_look_colours("tiny", 1)
        rgb1, depth1, seg1 = r.render(scene, eye, rot, K)
        scene.use_look_colours("tiny", 0)
        rgb0, _, seg0 = r.render(scene, eye, rot, K)
    finally:
        look.shadows = True
    assert np.array_equal(seg1, seg) and np.array_equal(depth1, depth)
    assert np.abs(rgb1[seg >= 0].astype(float) - rgb[seg >= 0]).mean() > 5
    shown = [i for i in range(6) if (seg == i).sum() >= 20]
    assert len(shown) >= 3, shown
    for i in shown:
        assert np.any(rgb1[seg == i] != rgb[seg == i]), i
    assert np.array_equal(rgb1[seg == GROUND], rgb[seg == GROUND])
    assert np.array_equal(rgb0, rgb) and np.array_equal(seg0, seg)


def test_one_colour_distribution_for_every_class(scene, tmp_path):
    """The city look has no class input to its colours: roofs' mean colour is the same whatever
    the class, and a city with its classes shuffled gets the same atlas; the plain look's
    colours do depend on the class."""
    for fn in (materials.surface_colours, building_atlas):
        names = set(inspect.signature(fn).parameters)
        assert not names & {"cls", "klass", "class_", "classes", "building_class"}, (fn, names)
    classes = [BuildingClass.SPARSE, BuildingClass.MEDIUM, BuildingClass.DENSE, BuildingClass.OBSTACLE]
    n = 40000
    rng = np.random.default_rng(5)
    cls_of = rng.integers(0, 4, n)                                    # a class per building slot
    roofs = materials.surface_colours(rng, n, SURFACES)[:, SURFACES.index("roof")]
    means = np.array([roofs[cls_of == c].mean(axis=0) for c in range(4)])
    se = roofs.std(axis=0) / math.sqrt(n / 4)
    assert (np.abs(means - roofs.mean(axis=0)) < 4 * se).all(), means
    # the plain look: building_colour(class, height), the same heights for every class
    heights = rng.uniform(3.0, 30.0, 200)
    plain = np.array([np.mean([building_colour(c, h) for h in heights], axis=0) for c in classes]) / 255.0
    gap = max(np.abs(plain[a] - plain[b]).max() for a in range(4) for b in range(a + 1, 4))
    assert min(np.abs(plain[a] - plain[b]).max() for a in range(4) for b in range(a + 1, 4)) > 0.05 and gap > 0.1
    # the scene's atlas for a city whose classes are rotated among its labelled buildings
    rot_cls = [HAND[(j + 1) % 6].cls for j in range(6)]
    moved = [Building(footprint=b.footprint, height=b.height, cls=rot_cls[j], source_id=b.source_id,
                      height_rule="height") for j, b in enumerate(HAND[:6])] + [HAND[SHED]]
    c = p.connect(p.DIRECT)
    try:
        other = CityScene(_city(moved), build_meshes(_city(moved), tmp_path), c, uav_visual=False, look="city",
                          look_seed=scene.look_seed, streets=STREETS)
        scene.look_texture("tiny", 0)
        other.look_texture("tiny", 0)
        assert [other.city.buildings[j].cls for j in range(6)] != [HAND[j].cls for j in range(6)]
        a = cv2.imread(str(scene._look_files()[3] / "atlas0.png"))
        b = cv2.imread(str(other._look_files()[3] / "atlas0.png"))
        assert a is not None and a.shape[0] >= 7 and np.array_equal(a, b)
        other.close()
    finally:
        p.disconnect(c)


def test_light_probe_depends_on_the_light_and_is_cached(scene):
    eye, rot = nadir()
    l1, l2 = [0.4, -0.5, 1.0], [-0.2, 0.9, 0.3]
    a = scene.ground_rgb("tiny", l1)
    b = scene.ground_rgb("tiny", l2)
    assert a.dtype == np.uint8 and a.shape == (3,) and not np.array_equal(a, b)
    assert scene.ground_rgb("tiny", l1) is a and scene.ground_rgb("tiny", l2) is b      # cached
    assert scene.ground_rgb("tiny", l1, shadow=True) is None
    # the ground of a frame scales with the probe's light
    look = scene.city_look
    look.shadows = False
    try:
        f1 = Renderer("tiny", light_direction=l1).render(scene, eye, rot, K)
        f2 = Renderer("tiny", light_direction=l2).render(scene, eye, rot, K)
    finally:
        look.shadows = True
    g = (f1[2] == GROUND) & (f2[2] == GROUND)
    ratio = (f2[0][g].astype(float) + 0.5) / (f1[0][g].astype(float) + 0.5)
    assert np.allclose(np.median(ratio, axis=0), b.astype(float) / a.astype(float), rtol=0.03)
