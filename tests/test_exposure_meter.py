"""The exposure meter on real PyBullet renders, and the camera risk model against it.

1. Analytic: a tiny boxes city, square yards of known geometry, TinyRenderer frames at chosen
   poses. Nadir at altitude H: every ground pixel has depth H, so a yard fully in the recorded
   band is seen whole at exactly the levels with f_px / H >= threshold and not at the others; a
   yard straddling the band's edge half; an oblique view's observe fraction follows from the
   depth along the axis of each ground point (closed form below). A building between the camera
   and a yard hides it from the model (compute_stencils) and from the frame alike.
2. The model vs the renderer on portland-gateway-100: random (cell, mode) views, the frame's
   measured fraction per level against exposure_check.model_fractions (the model's F_l).
"""

from __future__ import annotations

import math
import time

import numpy as np
import pybullet as p
import pytest
from shapely.geometry import box

from scmp_sim.datagen.poses import camera_pose
from scmp_sim.sensing.exposure_meter import ExposureMeter, FrameExposure
from scmp_sim.sim.camera import Renderer
from scmp_sim.sim.scene import CityScene
from scmp_sim.vehicle import CameraFrame
from scmp_sim.vehicle.camera_modes import CameraModeError, CameraModeSetting, load_camera_modes, load_privacy
from scmp_sim.vehicle.segmentation import GROUND
from scmp_sim.world.exposure import MAX_SPACING_M, MIN_POINTS, compute_stencils
from scmp_sim.world.exposure_check import ModelProbe, model_fractions
from scmp_sim.world.mesh import build_meshes
from scmp_sim.world.private_areas import PrivateAreas
from scmp_sim.world.camera_risk import CameraRisk
from scmp_sim.world.scenario import load_scenario, scenario_from_dict

from shared_worlds import data_dir

RES = 416
MODES = load_camera_modes()
PRIVACY = load_privacy()
NOMINAL = MODES["nominal"]
F_NOM = NOMINAL.focal_px                      # 2427 px/m at 1 m: detect to 97 m, identify to 9.7 m
TAN_H = math.tan(math.radians(NOMINAL.hfov_deg) / 2)
TAN_V = math.tan(math.radians(NOMINAL.vfov_deg) / 2)

# --- 1. analytic ------------------------------------------------------------------------------

# Yard A (open ground, for the nadir cases) at x 20..30, y 40..50; yard Y at x 100..110, y 40..50
# with an obstacle block B (x 80..90, y 30..60, 20 m high) west of it; a small house far off.
BOXES = {"source": {"kind": "boxes", "boxes": [
    {"min": [80, 30], "max": [90, 60], "height": 20, "class": "obstacle"},
    {"min": [170, 70], "max": [190, 90], "height": 6, "class": "sparse"}]},
    "grid": {"cell_size": 10.0, "shape": [20, 10, 6], "origin": [0.0, 0.0], "start": [0, 0, 0], "goal": [19, 0, 0]}}
YARD_A = box(20, 40, 30, 50)
YARD_Y = box(100, 40, 110, 50)
# oblique modes for the occlusion case: looking east from the west of B, west from the east of Y
EAST = CameraModeSetting(-30.0, 0.0, 3.9, (3840, 2160))
WEST = CameraModeSetting(-30.0, 180.0, 3.9, (3840, 2160))
OBL45 = CameraModeSetting(-45.0, 0.0, 3.9, (3840, 2160))


@pytest.fixture(scope="module")
def tiny():
    sc = scenario_from_dict(BOXES, "meter-test", "<test>", None)
    areas = PrivateAreas((YARD_A, YARD_Y), np.array([-1, -1]), 10.0)
    risk = CameraRisk(("nominal", "reduced", "east", "west", "obl45"),
                      (NOMINAL, MODES["reduced"], EAST, WEST, OBL45), PRIVACY)
    client = p.connect(p.DIRECT)
    scene = CityScene(sc.city, build_meshes(sc.city, None), client)
    yield sc, areas, risk, scene, Renderer("tiny"), ExposureMeter(areas, risk)
    scene.close()
    p.disconnect(client)


def _frame(scene, renderer, setting: CameraModeSetting, pos) -> CameraFrame:
    pose = camera_pose(pos, setting.pitch_deg, setting.yaw_deg, RES, setting.hfov_deg)
    return renderer.capture(scene, pose.position, pose.rotation, pose.intrinsics)


def _row(ex: FrameExposure, region: int) -> np.ndarray:
    hit = np.flatnonzero(ex.regions == region)
    return ex.fraction[hit[0]] if len(hit) else np.zeros(len(ex.levels))


def _edge_tol(poly, h: float | None = None, pixel_m: float | None = None) -> float:
    """Largest fraction error of a measurement: each pixel and raster cell is assigned by its
    centre, so the area counted can be off by at most half a pixel's ground extent (``pixel_m``;
    nadir: H / fx of the 416 px render) plus half a 0.25 m raster cell all along the boundary."""
    if pixel_m is None:
        pixel_m = h / ((RES / 2) / TAN_H)
    return poly.length * (0.5 * pixel_m + 0.5 * 0.25) / poly.area


@pytest.mark.parametrize("h", [15.0, 30.0, 60.0, 120.0])
def test_nadir_yard_in_view_is_seen_whole_at_the_levels_its_density_reaches(tiny, h):
    sc, areas, risk, scene, r, meter = tiny
    ex = meter.measure(_frame(scene, r, NOMINAL, (25.0, 45.0, h)), "nominal")
    want = (F_NOM / h >= np.asarray(PRIVACY.px_per_m)).astype(float)   # 15 m: 1 1 1 0; 120 m: 0 0 0 0
    got = _row(ex, 0)
    assert 0 in ex.regions                                   # seen (pixels) even where no level is reached
    np.testing.assert_allclose(got, want, atol=_edge_tol(YARD_A, h))
    assert abs(ex.max_px_per_m[list(ex.regions).index(0)] - F_NOM / h) < 1e-3 * F_NOM / h
    top = int(want.sum()) - 1
    assert ex.level_index[list(ex.regions).index(0)] == top
    assert ex.top_level == (PRIVACY.levels[top] if top >= 0 else None)
    assert 1 not in ex.regions                               # yard Y is 75 m away: out of frame


def test_the_recorded_band_cuts_the_rows_not_the_columns(tiny):
    # nadir, yaw 0: image right = south, so columns run north-south (the square render's and the
    # 16:9 recording's full hfov, +-H tan(hfov/2) = +-23.7 m at 30 m) and rows east-west, of which
    # only the band |v - cy| <= fx tan(vfov/2) (+-13.35 m) is recorded
    sc, areas, risk, scene, r, meter = tiny
    h = 30.0
    tol = _edge_tol(YARD_A, h)
    half = meter.measure(_frame(scene, r, NOMINAL, (25.0 - h * TAN_V, 45.0, h)), "nominal")
    np.testing.assert_allclose(_row(half, 0)[:2], [0.5, 0.5], atol=tol)   # yard straddles the band's edge
    side = meter.measure(_frame(scene, r, NOMINAL, (25.0, 45.0 - 15.0, h)), "nominal")
    np.testing.assert_allclose(_row(side, 0)[:2], [1.0, 1.0], atol=tol)   # 10..20 m north: in the columns
    out = meter.measure(_frame(scene, r, NOMINAL, (25.0 - 20.0, 45.0, h)), "nominal")
    assert 0 not in out.regions                              # 15..25 m east: rendered, but outside the band
    # the reduced mode (416 x 234): the same band, density 263 / h px/m: detect only at 10 m, where
    # the band (+-4.45 m east-west) holds 8.9 of the yard's 10 m
    red = meter.measure(_frame(scene, r, MODES["reduced"], (25.0, 45.0, 10.0)), "reduced")
    np.testing.assert_allclose(_row(red, 0), [2 * 10.0 * TAN_V / 10.0, 0, 0, 0], atol=_edge_tol(YARD_A, 10.0))


def test_oblique_view_area_and_density_follow_the_closed_form(tiny):
    # pitch -45 at 30 m, looking east: a ground point s m east of the camera is at depth
    # (s + H) / sqrt(2) along the axis, so it is seen at observe level where s <= f / 62.5 * sqrt(2) - H
    # (24.9 m); yard A spans s = 20..30 m: detect (depth <= 97 m) over all of it (the pixel-area
    # formula integrates to the yard's area) and observe over (24.9 - 20) / 10 of it
    sc, areas, risk, scene, r, meter = tiny
    h = 30.0
    ex = meter.measure(_frame(scene, r, OBL45, (20.0 - 20.0, 45.0, h)), "obl45")
    s_obs = F_NOM / PRIVACY.px_per_m[1] * math.sqrt(2) - h
    want = [1.0, (s_obs - 20.0) / 10.0, 0.0, 0.0]
    # the yard's largest pixel: at its far edge, depth 42.4 m, 42.4 / fx = 0.16 m across the view
    # and 1 / sin 45 deg times that (0.23 m) along it
    fx = (RES / 2) / TAN_H
    np.testing.assert_allclose(_row(ex, 0), want, atol=_edge_tol(YARD_A, pixel_m=60 / math.sqrt(2) / fx * math.sqrt(2)))


def test_a_building_between_camera_and_yard_hides_it_from_model_and_frame(tiny):
    sc, areas, risk, scene, r, meter = tiny
    g = sc.grid
    west_cell, east_cell = (6, 4, 1), (14, 4, 1)             # (65, 45, 15) and (145, 45, 15)
    centres = np.array([[2, 4, 0], [10, 4, 0]])               # regions: yard A, yard Y
    st = compute_stencils(g, centres, np.array([0, 0]), np.array([1.0, 1.0, 1.0]), areas, risk)

    def stencil_value(region, cell, mode):
        o = st.offsets[st.ptr[region]:st.ptr[region + 1]] + centres[region]
        hit = np.flatnonzero((o == np.array(cell)).all(axis=1))
        return float(st.values[risk.mode_names.index(mode), st.ptr[region] + hit[0]]) if len(hit) else 0.0

    # the model: hidden behind B from the west, seen from the east (detect level: depth ~42 m)
    assert stencil_value(1, west_cell, "east") == 0.0
    assert stencil_value(1, east_cell, "west") > 0.0
    mf_w = model_fractions(g, areas, risk, [1], west_cell, "east")[0]
    mf_e = model_fractions(g, areas, risk, [1], east_cell, "west")[0]
    assert mf_w.max() == 0.0 and mf_e[0] > 0.9
    # the frame: from the west, B fills the view of Y (no ground pixel of Y), from the east Y is open
    c_w, c_e = g.cell_centre_local(west_cell), g.cell_centre_local(east_cell)
    fw = _frame(scene, r, EAST, c_w)
    ex_w = meter.measure(fw, "east")
    u, v = _project(fw, (105.0, 45.0, 0.0))
    assert 0 <= u < RES and 0 <= v < RES and fw.segmentation[v, u] >= 0     # Y's centre is in frame: a building
    assert 1 not in ex_w.regions
    ex_e = meter.measure(_frame(scene, r, WEST, c_e), "west")
    np.testing.assert_allclose(_row(ex_e, 1), mf_e, atol=0.05)
    assert _row(ex_e, 1)[0] > 0.9


def _project(frame: CameraFrame, point) -> tuple[int, int]:
    k = frame.intrinsics
    q = frame.rotation.T @ (np.asarray(point, dtype=float) - frame.position)
    return int(k.fx * q[0] / q[2] + k.cx), int(k.fy * q[1] / q[2] + k.cy)


def test_pose_only_frames_and_json(tiny):
    sc, areas, risk, scene, r, meter = tiny
    f = _frame(scene, r, NOMINAL, (25.0, 45.0, 30.0))
    pose_only = CameraFrame(f.t, None, None, None, f.position, f.rotation, f.intrinsics)
    e = meter.measure(pose_only, "nominal")
    assert len(e.regions) == 0 and e.fraction.shape == (0, 4) and e.top_level is None
    assert e.level_index.shape == (0,)
    with pytest.raises(CameraModeError, match="unknown camera mode 'zoom'"):
        meter.measure(f, "zoom")
    j = meter.measure(f, "nominal").to_json()
    import json

    back = json.loads(json.dumps(j))
    assert back["regions"] == [0] and back["levels"] == list(PRIVACY.levels) and back["mode"] == "nominal"
    assert back["fraction"][0][:2] == pytest.approx([1.0, 1.0], abs=0.05) and back["pixels"][0] > 1000


def test_without_segmentation_ground_is_where_the_depth_meets_z0(tiny):
    # a real camera has no segmentation: ground pixels are those whose back-projection lands on
    # z = 0; a roof or wall pixel does not, so yard Y behind block B stays hidden
    sc, areas, risk, scene, r, meter = tiny
    for setting, mode, pos in [(NOMINAL, "nominal", (25.0, 45.0, 30.0)), (EAST, "east", (65.0, 45.0, 15.0)),
                               (WEST, "west", (145.0, 45.0, 15.0))]:
        f = _frame(scene, r, setting, pos)
        a = meter.measure(f, mode)
        b = meter.measure(CameraFrame(f.t, f.rgb, f.depth, None, f.position, f.rotation, f.intrinsics), mode)
        assert list(a.regions) == list(b.regions) and np.abs(a.fraction - b.fraction).max(initial=0.0) < 0.01
    assert 1 not in meter.measure(_frame(scene, r, EAST, (65.0, 45.0, 15.0)), "east").regions


def test_pixel_ground_area_matches_neighbouring_back_projections(tiny):
    # the formula depth^2 / (fx fy |(R q)_z|) against the parallelogram spanned by the ground hits
    # of a pixel's neighbours (central differences), on an oblique yawed view
    sc, areas, risk, scene, r, meter = tiny
    f = _frame(scene, r, CameraModeSetting(-40.0, 35.0, 3.9, (3840, 2160)), (0.0, 0.0, 25.0))
    k, R = f.intrinsics, f.rotation

    def hit(u, v):
        q = np.array([(u - k.cx) / k.fx, (v - k.cy) / k.fy, 1.0])
        z = -f.position[2] / (R[2] @ q)
        return f.position + z * (R @ q), z, R[2] @ q

    for u, v in [(50.5, 300.5), (208.5, 208.5), (400.5, 380.5)]:
        _, z, qz = hit(u, v)
        du = (hit(u + 0.5, v)[0] - hit(u - 0.5, v)[0])
        dv = (hit(u, v + 0.5)[0] - hit(u, v - 0.5)[0])
        exact = abs(du[0] * dv[1] - du[1] * dv[0])
        assert z * z / (k.fx * k.fy * abs(qz)) == pytest.approx(exact, rel=1e-3)


# --- 2. the model vs the renderer on Portland ----------------------------------------------------

PORTLAND = data_dir() / "portland"
HAVE_PORTLAND = all((PORTLAND / f"1n2e34{s}.osm").is_file() for s in "abcd")
#: the planner's camera-model modes, plus an oblique, yawed one (the yaw and pitch conventions of
#: exposure.camera_axes against the simulator's gimbal_rotation)
OBLIQUE = CameraModeSetting(-50.0, 60.0, 3.9, (3840, 2160))
N_VIEWS = 240


@pytest.fixture(scope="module")
def portland():
    if not HAVE_PORTLAND:
        pytest.skip(f"Portland OSM files 1n2e34{{a,b,c,d}}.osm not under {PORTLAND} (set SCMP_DATA_DIR)")
    sc = load_scenario("portland-gateway-100", data_dir())
    areas = sc.private_areas()
    names = ("nominal", "reduced", "privacy", "oblique")
    risk = CameraRisk(names, (MODES["nominal"], MODES["reduced"], MODES["privacy"], OBLIQUE), PRIVACY)
    client = p.connect(p.DIRECT)
    scene = CityScene(sc.city, build_meshes(sc.city, None), client)
    yield sc, areas, risk, scene
    scene.close()
    p.disconnect(client)


def test_model_agrees_with_rendered_frames_on_portland(portland):
    sc, areas, risk, scene = portland
    g = sc.grid
    meter = ExposureMeter(areas, risk)
    probe = ModelProbe(g, areas, risk)
    renderer = Renderer("tiny")
    rng = np.random.default_rng(15)
    free = np.argwhere(~g.obstacles)
    # the reduced mode (263 px/m at 1 m) reaches detect level within 10.5 m only: from layer 0
    # (5 m up); its views are drawn there, the others' from every layer
    low = free[free[:, 2] == 0]
    L = len(PRIVACY.levels)
    all_ids = np.arange(len(areas))
    meas_l, model_l, ms_nominal, n_privacy_ground = [], [], [], 0
    for v in range(N_VIEWS):
        mode = risk.mode_names[v % len(risk.mode_names)]
        pool = low if mode == "reduced" else free
        cell = pool[rng.integers(len(pool))]
        s = risk.mode(mode)
        frame = _frame(scene, renderer, s, g.cell_centre_local(cell))
        t0 = time.process_time()                             # CPU time: the figure, not the machine's load
        ex = meter.measure(frame, mode)
        if mode == "nominal":
            ms_nominal.append(1000 * (time.process_time() - t0))
        mf = probe.fractions(all_ids, cell, mode)
        if mode == "privacy":
            k = frame.intrinsics                             # ground in the recorded band (the square
            half = k.fy * math.tan(math.radians(s.vfov_deg) / 2)   # render's lower rows do see some)
            band = np.abs(np.arange(RES) + 0.5 - k.cy) <= half
            n_privacy_ground += int((frame.segmentation[band] == GROUND).sum())
            assert len(ex.regions) == 0 and mf.max() == 0.0
            continue
        ids = np.union1d(ex.regions, np.flatnonzero(mf.max(axis=1) > 0))
        m = np.zeros((len(ids), L))
        m[np.searchsorted(ids, ex.regions)] = ex.fraction
        seen = np.full(len(ids), -1)
        seen[np.searchsorted(ids, ex.regions)] = ex.level_index
        meas_l.append(np.column_stack([m, seen, ids, np.full(len(ids), risk.mode_names.index(mode))]))
        model_l.append(mf[ids])
    meas = np.concatenate(meas_l)
    model = np.concatenate(model_l)
    seen, rid, mode_of = meas[:, L], meas[:, L + 1].astype(np.int64), meas[:, L + 2].astype(np.int64)
    meas = meas[:, :L]
    per_mode = {}
    for k, name in enumerate(risk.mode_names):
        sel = (mode_of == k) & ((meas[:, 0] > 0) | (model[:, 0] > 0))
        if sel.any():
            per_mode[name] = (int(sel.sum()), round(float(np.median(np.abs(meas[sel, 0] - model[sel, 0]))), 4))
    mae, mean_ae, n_pairs = [], [], []
    for lv in range(L):
        sel = (meas[:, lv] > 0) | (model[:, lv] > 0)
        err = np.abs(meas[sel, lv] - model[sel, lv])
        n_pairs.append(int(sel.sum()))
        mae.append(float(np.median(err)) if len(err) else 0.0)
        mean_ae.append(float(err.mean()) if len(err) else 0.0)
    obs = seen >= 1
    recall_all = float((model[obs, 0] > 0).mean())
    # The model samples an area on a lattice of spacing s = min(1 m, sqrt(area / 100)): a strip of
    # it thinner than s (at the frame's edge) can hold no lattice point, and such a strip covers at
    # most s * (the area's longest bbox side) / area of it. The recall that the model's resolution
    # can reach counts the regions seen at observe or finer over more than that.
    area = areas.area_m2
    spacing = np.minimum(MAX_SPACING_M, np.sqrt(area / MIN_POINTS))
    side = np.array([max(b[2] - b[0], b[3] - b[1]) if not pl.is_empty else 0.0
                     for pl, b in ((pl, pl.bounds) for pl in areas.polygons)])
    strip = spacing * side / np.where(area > 0, area, np.inf)
    resolved = obs & (meas[:, 1] > strip[rid])
    recall = float((model[resolved, 0] > 0).mean())
    print(f"\nmodel vs renderer, portland-gateway-100: {N_VIEWS} views ({len(meas)} (view, region) pairs), "
          f"median |error| per level {dict(zip(PRIVACY.levels, (round(x, 4) for x in mae)))}, mean |error| "
          f"{dict(zip(PRIVACY.levels, (round(x, 4) for x in mean_ae)))}, pairs per level {n_pairs}; recall (regions seen "
          f"at observe+ have model fraction > 0) {recall:.4f} of {int(resolved.sum())} seen over more than a "
          f"lattice strip, {recall_all:.4f} of all {int(obs.sum())}; meter {np.median(ms_nominal):.2f} ms/frame "
          f"median CPU (nominal, 416 px); per mode (pairs, median |error| at detect) {per_mode}")
    assert n_privacy_ground == 0                             # the privacy mode sees no ground at all
    assert n_pairs[0] >= 500 and n_pairs[1] >= 100 and obs.sum() >= 100   # enough was seen to compare
    assert max(mae) <= 0.05
    assert recall >= 0.95 and recall_all >= 0.95     # the issue: recall >= 0.95 of every region seen at observe+
    # the meter's time per frame is printed above, not asserted: speed lives in the benchmarks
