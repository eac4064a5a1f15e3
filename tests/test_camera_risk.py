"""The camera risk model (scmp_sim/world/exposure.py) against closed forms, and its plumbing.

A nadir camera at altitude H over a flat square yard sees it at the uniform density
focal_px / H, over the share of the yard inside its footprint (2 H tan(hfov/2) x 2 H tan(vfov/2)):
the model's value must be h * sum_l w_l * share * [focal_px / H >= thr_l]. A building between an
oblique camera and the yard hides it. Private areas tile each building's yard; worlds choose the
model with [risk] model or --risk-model, and the stencils come back from the cache.
"""

from __future__ import annotations

import math
import os

import numpy as np
import pytest
from shapely.geometry import box

from scmp_sim.vehicle.camera_modes import CameraModeSetting, PrivacyParams, load_camera_modes
from scmp_sim.world.city import Building, BuildingClass, City
from scmp_sim.world.exposure import camera_axes, camera_stencils, compute_stencils, footprint_offsets
from scmp_sim.world.geo import GeoFrame
from scmp_sim.world.grid import GridSpec, discretise
from scmp_sim.world.private_areas import PrivateAreas, private_areas
from scmp_sim.world.camera_risk import CameraRisk

FRAME = GeoFrame(45.5263, -122.5479, 0.0)
PRIV = PrivacyParams(r_low_m=0.0)     # the closed forms below are about seeing, not presence


def _gmap(buildings=(), shape=(11, 11, 10)):
    city = City("t", FRAME, tuple(buildings))
    return discretise(city, GridSpec((0.0, 0.0), 10.0, shape))


def _value(gmap, yard, centre, cam_cell, mode: CameraModeSetting, h=8.0):
    model = CameraRisk(("m",), (mode,), PRIV)
    pa = PrivateAreas((yard,), np.array([-1]), 10.0)
    st = compute_stencils(gmap, np.array([centre]), np.array([0]), np.array([h]), pa, model)
    off = np.asarray(cam_cell) - np.asarray(centre)
    hit = np.all(st.offsets == off, axis=1)
    return float(st.values[0][hit].sum()) if hit.any() else 0.0


def test_camera_axes_convention():
    a = camera_axes(-90.0, 0.0)          # nadir, yaw east: axis down, image right = south, image down = west
    assert np.allclose(a[0], [0, 0, -1]) and np.allclose(a[1], [0, -1, 0]) and np.allclose(a[2], [-1, 0, 0])
    a = camera_axes(0.0, 90.0)           # level, looking north: right = east, image down = down
    assert np.allclose(a[0], [0, 1, 0]) and np.allclose(a[1], [1, 0, 0]) and np.allclose(a[2], [0, 0, -1])


@pytest.mark.parametrize("layer", [0, 1, 2, 3, 5, 9])
def test_nadir_over_a_flat_square_yard_matches_the_closed_form(layer):
    nominal = load_camera_modes()["nominal"]
    gm = _gmap()
    c = gm.cell_centre_local((5, 5, 0))
    side = 30.0
    yard = box(c[0] - side / 2, c[1] - side / 2, c[0] + side / 2, c[1] + side / 2)
    H = (layer + 0.5) * 10.0
    th, tv = math.tan(math.radians(nominal.hfov_deg) / 2), math.tan(math.radians(nominal.vfov_deg) / 2)
    share = min(1.0, 2 * H * th / side) * min(1.0, 2 * H * tv / side)
    rho = nominal.focal_px / H
    want = 8.0 * sum(w * share for w, t in zip(PRIV.weights, PRIV.px_per_m) if rho >= t)
    got = _value(gm, yard, (0, 0, 0), (5, 5, layer), nominal)   # region "centre" away from the camera: no r_low there
    # the yard is sampled on a 1 m lattice: a frustum edge is resolved to about one row of 30 points
    assert got == pytest.approx(want, abs=8.0 * 0.04), (layer, got, want, rho)


def test_reduced_mode_observes_nobody_and_privacy_sees_no_ground():
    modes = load_camera_modes()
    gm = _gmap()
    c = gm.cell_centre_local((5, 5, 0))
    yard = box(c[0] - 15, c[1] - 15, c[0] + 15, c[1] + 15)
    # reduced: 263 px focal length, detect (25 px/m) only below 10.5 m: layer 0 (5 m) detects, layer 1 not
    assert _value(gm, yard, (0, 0, 0), (5, 5, 0), modes["reduced"]) == pytest.approx(
        8.0 * 0.1 * min(1, 2 * 5 * math.tan(math.radians(modes["reduced"].hfov_deg) / 2) / 30)
        * min(1, 2 * 5 * math.tan(math.radians(modes["reduced"].vfov_deg) / 2) / 30), abs=0.05)
    assert _value(gm, yard, (0, 0, 0), (5, 5, 1), modes["reduced"]) == 0.0
    for k in range(10):
        for i in (2, 5, 8):
            assert _value(gm, yard, (0, 0, 0), (i, 5, k), modes["privacy"]) == 0.0
    assert footprint_offsets(camera_axes(30.0, 0.0), np.array([0.79, 0.45]), 50.0, 1e4) is None


def test_a_building_between_an_oblique_camera_and_the_yard_hides_it():
    oblique = CameraModeSetting(-30.0, 0.0, 3.9, (3840, 2160))     # looking east, 30 deg down
    c = (75.0, 55.0)                                              # yard centre east of the camera
    yard = box(c[0] - 5, c[1] - 5, c[0] + 5, c[1] + 5)
    cam = (2, 5, 1)                                               # (25, 55, 15) m: 50 m west, 15 m up
    open_ = _value(_gmap(), yard, (7, 5, 0), cam, oblique)
    assert open_ > 0.5
    wall = Building(box(50.0, 30.0, 54.0, 80.0), 30.0, BuildingClass.OBSTACLE, "way/1")
    assert _value(_gmap([wall]), yard, (7, 5, 0), cam, oblique) == 0.0
    low = Building(box(50.0, 30.0, 54.0, 80.0), 3.0, BuildingClass.OBSTACLE, "way/2")   # under the line of sight
    assert _value(_gmap([low]), yard, (7, 5, 0), cam, oblique) == pytest.approx(open_, rel=0.05)


def test_private_areas_tile_each_building_yard_and_exclude_footprints():
    houses = [Building(box(12, 12, 28, 28), 6.0, BuildingClass.SPARSE, "way/1"),
              Building(box(40, 12, 56, 28), 6.0, BuildingClass.SPARSE, "way/2"),
              Building(box(12, 45, 38, 58), 6.0, BuildingClass.SPARSE, "way/3")]   # 3 columns wide
    gm = _gmap(houses, (8, 8, 3))
    pa = private_areas(gm, 10.0)
    assert len(pa) == int(np.sum(gm.cell_class > 1))
    for b, h in enumerate(houses):
        mine = [p for p, bi in zip(pa.polygons, pa.building) if bi == b]
        union = mine[0]
        for p in mine[1:]:
            assert p.intersection(union).area < 1e-6          # pieces do not overlap
            union = union.union(p)
        for other in houses:
            assert union.intersection(other.footprint).area < 1e-6
        grown = h.footprint.buffer(10.0)
        assert union.difference(grown).area < 1e-6           # no farther than the yard width
    # houses 1 and 2 are 12 m apart: each keeps its own side of the gap (the Voronoi cut)
    a1 = shapely_union([p for p, bi in zip(pa.polygons, pa.building) if bi == 0])
    a2 = shapely_union([p for p, bi in zip(pa.polygons, pa.building) if bi == 1])
    assert a1.intersection(a2).area < 1e-6
    assert a1.bounds[2] <= 34.0 + 0.5 and a2.bounds[0] >= 34.0 - 0.5


def shapely_union(parts):
    from shapely import union_all

    return union_all(parts)


def test_world_files_choose_the_model_and_the_stencils_come_from_the_cache(tmp_path, monkeypatch):
    from scmp_sim.world.defaults import load_world

    monkeypatch.setenv("SCMP_CACHE_DIR", str(tmp_path))
    sphere = load_world(None, flight=False)
    assert sphere.risk_model == "sphere" and sphere.mission.world.stencils is None
    cam = load_world(None, flight=False, risk_model="camera")
    assert cam.risk_model == "camera" and cam.mission.world.stencils is not None
    assert [m.name for m in cam.mission.camera.modes] == ["nominal", "reduced", "privacy"]
    assert not cam.camera_build.from_cache and any((tmp_path / "stencils").iterdir())
    again = load_world(None, flight=False, risk_model="camera")
    assert again.camera_build.from_cache
    a, b = cam.mission.world.stencils, again.mission.world.stencils
    assert np.array_equal(a.ptr, b.ptr) and np.array_equal(a.offsets, b.offsets) and np.array_equal(a.values, b.values)
    assert np.array_equal(cam.camera_build.levels, again.camera_build.levels)
    # a truncated or foreign cache entry is rebuilt, not a traceback
    for f in list((tmp_path / "stencils").glob("*.npz")) + list((tmp_path / "areas").glob("*.npz")):
        f.write_bytes(f.read_bytes()[:500])
    rebuilt = load_world(None, flight=False, risk_model="camera")
    assert not rebuilt.camera_build.from_cache
    assert np.array_equal(rebuilt.mission.world.stencils.values, a.values)
    sphere_again = load_world(None, flight=False)
    for f in (tmp_path / "areas").glob("*.npz"):
        f.write_text("not a zip")
    assert [p.wkb for p in sphere_again.private_areas().polygons] == [p.wkb for p in rebuilt.camera_build.areas.polygons]
    # the camera model sees houses from far beyond the sphere model's 20 m
    st = a
    reach = np.abs(st.offsets[:, :2]).max() * 10.0
    assert reach >= 50.0


def test_presence_is_denied_within_r_low_of_the_yard_itself():
    """With presence = "yard", r_low (5 m) is measured from the private area too: the layer-0
    cell centre 5 m straight over a yard is denied, the one beside it (farther than 5 m from the
    yard) is not, nor are the cells above (15 m); the default ("centre") denies the centre cell only."""
    nominal = load_camera_modes()["nominal"]
    gm = _gmap()
    c = gm.cell_centre_local((5, 5, 0))
    yard = box(c[0] - 4, c[1] - 4, c[0] + 4, c[1] + 4)           # inside cell (5, 5)
    centre_only = CameraRisk(("m",), (nominal,), PrivacyParams())
    pa = PrivateAreas((yard,), np.array([-1]), 10.0)
    st0 = compute_stencils(gm, np.array([[0, 0, 0]]), np.array([0]), np.array([8.0]), pa, centre_only)
    assert int(np.isinf(st0.values[0]).sum()) == 1                 # r_low 5 m < one 10 m cell: the centre cell
    model = CameraRisk(("m",), (nominal,), PrivacyParams(presence="yard"))      # r_low_m = 5 m
    st = compute_stencils(gm, np.array([[0, 0, 0]]), np.array([0]), np.array([8.0]), pa, model)
    val = {tuple(int(v) for v in o): float(x) for o, x in zip(st.offsets, st.values[0])}
    assert math.isinf(val[(5, 5, 0)])
    assert not math.isinf(val.get((6, 5, 0), 0.0)) and not math.isinf(val.get((5, 5, 1), 0.0))
    assert math.isinf(val[(0, 0, 0)])                            # the centre cell itself, as before


def test_plan_under_the_camera_model_reports_seconds_at_each_level(tmp_path):
    """`scmp-sim plan --risk-model camera` prints, per planner, the seconds a yard was in view at
    each DORI level; PP (camera always nominal) is in view at least as long as SC-MP."""
    import re
    import subprocess
    import sys

    env = {**os.environ, "SCMP_CACHE_DIR": str(tmp_path)}
    r = subprocess.run([sys.executable, "-m", "scmp_sim", "plan", "--risk-model", "camera", "--planner", "SC-MP,PP"],
                       capture_output=True, text=True, env=env, timeout=300)
    assert r.returncode == 0, r.stderr
    rows = re.findall(r"seconds with a yard in view at each DORI level \(camera model; flight (\d+) s\): "
                      r"detect (\d+), observe (\d+), recognise (\d+), identify (\d+)", r.stdout)
    assert len(rows) == 2, r.stdout
    for flight, *secs in rows:
        secs = [int(x) for x in secs]
        assert secs == sorted(secs, reverse=True) and secs[0] <= int(flight)
    assert int(rows[1][1]) >= int(rows[0][1])
