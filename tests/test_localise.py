"""Monocular localisation, fusion and the perception interface (perception/localise.py,
perception/fusion.py, perception/api.py, scmp_sim/sensing/oracle.py).

Unit part: exact ray/plane geometry on random synthetic cameras, the prism fit on exact boxes,
rays that miss, a tracker fed noisy boxes of three buildings, the oracle against the grid
simulation's sensor. Rendered part: frames of the simulator over portland-gateway-100 (or
synthetic-100 when the Portland data is absent), ground-truth boxes from the segmentation
mask, localised with class-prior heights and compared with the footprint centroids.
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np
import pytest

from perception.api import (
    BoxDetection,
    DetectorPerception,
    Perception,
    RegionUpdate,
    as_detections,
)
from perception.fusion import RegionTracker, TrackerConfig
from perception.localise import (
    CameraModel,
    GridFrame,
    HeightPriors,
    LocaliseConfig,
    intersect_plane,
    localise_box,
    localise_point,
)

REPO = Path(__file__).resolve().parents[1]

OPT_TO_FLU = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


def rot_z(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rot_y(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def gimbal_rot(pitch_deg, yaw_deg):
    """Optical -> ENU for a camera pitched (negative: down) and yawed (from east, CCW)."""
    return rot_z(math.radians(yaw_deg)) @ rot_y(-math.radians(pitch_deg)) @ OPT_TO_FLU


def random_rotation(rng):
    q = rng.normal(size=4)
    x, y, z, w = q / np.linalg.norm(q)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def camera(rot, pos, w=416, h=416, hfov=92.0, cx=None, cy=None, fy_scale=1.0):
    f = (w / 2) / math.tan(math.radians(hfov) / 2)
    K = np.array([[f, 0, w / 2 if cx is None else cx], [0, f * fy_scale, h / 2 if cy is None else cy], [0, 0, 1.0]])
    return CameraModel(K, rot, pos, w, h)


def prism_box(cam, centre, half, h, z0=0.0):
    (px, py), (a, b) = centre, half
    pts = np.array([[px + sx * a, py + sy * b, z] for sx in (-1, 1) for sy in (-1, 1) for z in (z0, z0 + h)])
    uv = cam.project(pts)
    return np.array([uv[:, 0].min(), uv[:, 1].min(), uv[:, 0].max(), uv[:, 1].max()])


# --- geometry, exact ------------------------------------------------------------------------

def test_points_on_planes_localise_back_exactly():
    rng = np.random.default_rng(1)
    checked = missed = 0
    for _ in range(400):
        rot = random_rotation(rng)
        pos = rng.uniform([-200, -200, 5], [200, 200, 120])
        cam = camera(rot, pos, w=int(rng.integers(64, 900)), h=int(rng.integers(64, 700)),
                     hfov=rng.uniform(20, 120), cx=None, cy=None, fy_scale=rng.uniform(0.9, 1.1))
        z = rng.choice([0.0, 4.6, 7.0, 12.0, rng.uniform(-5, 30)])
        uv = rng.uniform([0, 0], [cam.width, cam.height])
        d = cam.rays(uv)[0]
        t = (z - pos[2]) / d[2]
        p = localise_point(cam, uv[0], uv[1], z)
        if not (t > 0 and abs(d[2]) >= math.sin(math.radians(1.0))):
            assert p is None
            missed += 1
            continue
        truth = pos + t * d
        uv2 = cam.project(truth[None])[0]                    # the pinhole model, back to pixels
        assert np.allclose(uv2, uv, atol=1e-7)
        back = localise_point(cam, uv2[0], uv2[1], z)
        assert back is not None and np.linalg.norm(back - truth) < 1e-6
        checked += 1
    assert checked > 100 and missed > 50


def test_camera_model_matches_the_vehicle_frame_convention():
    from scmp_sim.vehicle import CameraFrame, CameraIntrinsics
    k = CameraIntrinsics(320, 240, 250.0, 260.0, 161.5, 118.0, 65.0, 0.1, 500.0)
    rot = gimbal_rot(-60, 30)
    frame = CameraFrame(2.0, np.zeros((240, 320, 3), np.uint8), None, None, np.array([5.0, 6.0, 40.0]), rot, k)
    cam = CameraModel.from_frame(frame)
    for u, v in ((0, 0), (160.5, 120.5), (319.9, 3.3)):
        assert np.allclose(cam.rays([u, v])[0], frame.ray(u, v), atol=1e-12)


def test_rays_that_miss_give_none():
    cam = camera(gimbal_rot(20.0, 0.0), [0.0, 0.0, 40.0])     # looking 20 deg up
    assert localise_point(cam, 208, 208, 0.0) is None         # the ground is behind the ray
    assert localise_point(cam, 208, 0, 4.6) is None
    assert localise_box((180, 180, 230, 230), cam, "sparse") is None
    level = camera(gimbal_rot(0.0, 0.0), [0.0, 0.0, 40.0])
    assert localise_point(level, 208, 208, 0.0) is None       # parallel to the ground
    assert localise_point(level, 208, 208 + 1e-9, 0.0) is None
    _, _, ok = intersect_plane(level, [[208, 415], [208, 100]], 0.0)
    assert ok.tolist() == [True, False]
    down = camera(gimbal_rot(-90.0, 0.0), [0.0, 0.0, 10.0])
    assert localise_box((190, 190, 220, 220), down, "dense") is None   # camera below the 12 m roofs
    assert localise_box((220, 190, 190, 220), down, "sparse") is None  # empty box


def test_prism_fit_recovers_the_centre_from_exact_boxes():
    rng = np.random.default_rng(2)
    pri = HeightPriors()
    n = 0
    for _ in range(200):
        pitch, yaw = rng.uniform(-90, -45), rng.uniform(-180, 180)
        pos = np.array([*rng.uniform(-50, 50, 2), rng.uniform(30, 60)])
        cam = camera(gimbal_rot(pitch, yaw), pos)
        cls = str(rng.choice(["sparse", "medium", "dense", "commercial"]))
        h = pri.height(cls)
        ax = cam.R[:, 2]
        c = pos[:2] + ax[:2] / max(np.linalg.norm(ax[:2]), 1e-9) * rng.uniform(0, 40) + rng.uniform(-10, 10, 2)
        half = rng.uniform(3, 12, 2)
        box = prism_box(cam, c, half, h)
        if not np.all(np.isfinite(box)) or box[0] < 2 or box[1] < 2 or box[2] > 414 or box[3] > 414:
            continue
        loc = localise_box(box, cam, cls)
        assert loc is not None and loc.method == "prism"
        assert np.linalg.norm(loc.point[:2] - c) < 1e-3, (pitch, yaw, loc.point, c)
        assert abs(loc.point[2] - h) < 1e-12 and abs(loc.range_m - np.linalg.norm(loc.point - pos)) < 1e-9
        fp = loc.footprint
        assert np.allclose(fp.min(axis=0), c - half, atol=1e-3) and np.allclose(fp.max(axis=0), c + half, atol=1e-3)
        # the roof-centre estimate on the same box is pulled toward the camera by the walls
        rc = localise_box(box, cam, cls, method="roof-centre")
        assert np.linalg.norm(rc.point[:2] - c) >= np.linalg.norm(loc.point[:2] - c)
        n += 1
    assert n >= 100


def test_uncertainty_grows_with_range_and_obliqueness():
    pri = HeightPriors()
    sig = []
    for pitch in (-90, -70, -55, -45):
        cam = camera(gimbal_rot(pitch, 0.0), [0.0, 0.0, 40.0])
        # a house on the optical axis
        d = cam.R[:, 2]
        t = (pri.height("sparse") - 40.0) / d[2]
        c = (cam.C + t * d)[:2]
        loc = localise_box(prism_box(cam, c, (5, 5), pri.height("sparse")), cam, "sparse")
        assert np.linalg.norm(loc.point[:2] - c) < 1e-3
        sig.append(loc.sigma_m)
        assert np.all(np.linalg.eigvalsh(loc.cov) > 0)
    assert all(a < b for a, b in zip(sig, sig[1:])), sig
    for m in ("roof-centre", "ground-bottom", "ground-centre"):
        near = localise_box((190, 190, 230, 230), camera(gimbal_rot(-90, 0), [0, 0, 30.0]), "sparse", method=m)
        far = localise_box((190, 190, 230, 230), camera(gimbal_rot(-90, 0), [0, 0, 90.0]), "sparse", method=m)
        assert near.sigma_m < far.sigma_m and near.range_m < far.range_m


def test_footprint_cells_of_a_big_building():
    grid = GridFrame(-500.0, -500.0, 10.0, (100, 100, 10))
    cam = camera(gimbal_rot(-90, 0), [3.0, 2.0, 60.0])
    c, half = np.array([3.0, 2.0]), np.array([16.0, 9.0])     # 32 x 18 m, 12 m tall
    loc = localise_box(prism_box(cam, c, half, 12.0), cam, "dense")
    cells = set(loc.cells(grid))
    cols = {(i, j) for i, j, _ in cells}
    expect = {(i, j) for i in range(100) for j in range(100)
              if abs(-500 + (i + .5) * 10 - c[0]) < half[0] and abs(-500 + (j + .5) * 10 - c[1]) < half[1]}
    assert cols == expect and len(cols) == 6
    assert {k for _, _, k in cells} == {0, 1}                  # 12 m: two 10 m layers
    assert loc.cell(grid) == (50, 50, 0)
    # a house smaller than a cell, off every cell centre: its own column
    small = localise_box(prism_box(cam, (1.0, 1.0), (2, 2), 4.6), cam, "sparse")
    assert small.cells(grid) == [(50, 50, 0)]


# --- fusion ---------------------------------------------------------------------------------

BUILDINGS = [((12.0, 6.0), (6.0, 5.0), "sparse"), ((-23.0, 33.0), (8.0, 6.0), "medium"),
             ((33.0, -16.0), (12.0, 9.0), "dense")]
WRONG = {"sparse": "medium", "medium": "dense", "dense": "medium"}


def noisy_boxes(cam, rng, frame, noise_px=1.5):
    """Boxes of the three BUILDINGS seen by cam (building 2 only from frame 4), clipped to the
    image as a detector reports them, 20 % with a wrong class, plus a clutter box now and then."""
    pri = HeightPriors()
    out = []
    for bi, (c, half, cls) in enumerate(BUILDINGS):
        if bi == 2 and frame < 4:
            continue
        box = prism_box(cam, c, half, pri.height(cls)) + rng.normal(0, noise_px, 4)
        if not np.all(np.isfinite(box)):
            continue
        box = np.clip(box, 0, 416)
        if (box[2] - box[0]) * (box[3] - box[1]) < 400:
            continue
        name = WRONG[cls] if rng.random() < 0.2 else cls
        out.append(BoxDetection(*box, score=float(rng.uniform(0.5, 0.85)), name=name))
    if frame % 3 == 1:
        u, v = rng.uniform(40, 360, 2)
        out.append(BoxDetection(u, v, u + 15, v + 12, score=0.3, name="sparse"))
    return out


def flight(n=10):
    """Camera poses around the three buildings: 50 m up, moving south-west to north-east,
    looking at a point near their middle (pitch about -90..-55)."""
    target = np.array([8.0, 3.0])
    for f in range(n):
        pos = np.array([-30.0 + 7.0 * f, -25.0 + 4.0 * f, 50.0])
        d = target - pos[:2]
        pitch = -math.degrees(math.atan2(pos[2] - 6.0, max(np.linalg.norm(d), 1e-6)))
        yield f, camera(gimbal_rot(pitch, math.degrees(math.atan2(d[1], d[0]))), pos)


def test_tracker_converges_on_three_buildings():
    rng = np.random.default_rng(3)
    grid = GridFrame(-500.0, -500.0, 10.0, (100, 100, 10))
    tracker = RegionTracker(grid)
    reported: dict[int, RegionUpdate] = {}
    for f, cam in flight():
        locs = [localise_box(b.xyxy, cam, b.name, score=b.score) for b in noisy_boxes(cam, rng, f)]
        for u in tracker.update([l for l in locs if l is not None], f, t=0.5 * f, camera=cam):
            assert u.confidence > 0 and u.kind == "private" and u.cells
            if u.new:
                assert u.track_id not in reported
            reported[u.track_id] = u
    conf = tracker.regions()
    assert len(conf) == 3, [(r.cls, r.centre, r.hits) for r in conf]
    assert {r.track_id for r in conf} == set(reported)
    for (c, half, cls), first in zip(BUILDINGS, (0, 0, 4)):
        r = min(conf, key=lambda r: np.linalg.norm(r.centre[:2] - c))
        assert np.linalg.norm(r.centre[:2] - c) < 1.0, (cls, r.centre, c)
        assert r.cls == cls and r.first_seen_frame == first and r.first_seen_t == 0.5 * first
        assert math.isclose(r.centre[2], HeightPriors().height(cls))     # the majority class's roof
        assert r.hits >= 5 and r.confidence > 0.9 and r.sigma_m < 2.0
        assert r.cell == tuple(int(v) for v in grid.cell_of(np.array([*c, 0.0])))
    # nothing new from the same scene once converged: at most small moves
    f, cam = 10, camera(gimbal_rot(-70, 0), [0.0, 0.0, 45.0])
    locs = [localise_box(b.xyxy, cam, b.name, score=b.score) for b in noisy_boxes(cam, rng, 99, noise_px=0.0)]
    assert all(not u.new for u in tracker.update([l for l in locs if l], f, 5.0, cam))


def test_tracker_confirmation_and_misses():
    grid = GridFrame(0.0, 0.0, 10.0, (20, 20, 5))
    cam = camera(gimbal_rot(-90, 0), [100.0, 100.0, 50.0])
    loc = localise_box(prism_box(cam, (100.0, 100.0), (5, 5), 4.6), cam, "sparse", score=0.6)
    t = RegionTracker(grid, TrackerConfig(max_misses=2))
    assert t.update([loc], 0, 0.0, cam) == []                  # one hit at 0.6: tentative
    assert t.update([], 1, 1.0, cam) == [] and t.tracks[0].misses == 1
    assert t.update([], 2, 2.0, cam) == [] and t.tracks == []  # seen twice and missed: dropped
    sure = localise_box(prism_box(cam, (100.0, 100.0), (5, 5), 4.6), cam, "sparse", score=0.95)
    (u,) = t.update([sure], 3, 3.0, cam)                      # one very confident hit
    assert u.new and u.first_seen_frame == 3 and u.cell == (10, 10, 0)
    for f in range(4, 10):                                     # a confirmed track is kept
        t.update([], f, float(f), cam)
    assert len(t.regions()) == 1 and t.regions()[0].confidence < 0.95
    strict = RegionTracker(grid, TrackerConfig(strict_classes=True))
    a = localise_box(prism_box(cam, (100.0, 100.0), (5, 5), 4.6), cam, "sparse", score=0.6)
    b = localise_box(prism_box(cam, (120.0, 100.0), (5, 5), 4.6), cam, "commercial", score=0.6)
    strict.update([a], 0, 0.0, cam)
    moved = localise_box(prism_box(cam, (102.0, 100.0), (5, 5), 4.6), cam, "commercial", score=0.6)
    strict.update([moved, b], 1, 1.0, cam)
    assert len(strict.tracks) == 3                             # no cross-class association


class ListDetector:
    """A detector that returns prepared boxes, as an (N, 6) array (x1, y1, x2, y2, score, cls)."""

    class_names = ("sparse", "medium", "dense", "commercial")

    def __init__(self):
        self.next = np.zeros((0, 6))

    def detect(self, image):
        assert image.ndim == 3
        return self.next


def test_detector_perception_pipeline():
    from scmp_sim.vehicle import CameraFrame, CameraIntrinsics
    rng = np.random.default_rng(4)
    grid = GridFrame(-500.0, -500.0, 10.0, (100, 100, 10))
    det = ListDetector()
    per = DetectorPerception(det, grid)
    assert isinstance(per, Perception)
    k = CameraIntrinsics.from_fov(416, 416, 92.0)
    names = list(ListDetector.class_names)
    ups = []
    for f, cam in flight():
        boxes = noisy_boxes(cam, rng, f)
        det.next = np.array([[*b.xyxy, b.score, names.index(b.name)] for b in boxes])
        frame = CameraFrame(0.5 * f, np.zeros((416, 416, 3), np.uint8), None, None, cam.C, cam.R, k)
        ups += per.observe(frame)
        assert len(per.last_localisations) <= len(boxes)
    assert len({u.track_id for u in ups}) == 3 and len(per.regions()) == 3
    for c, _, cls in BUILDINGS:
        r = min(per.regions(), key=lambda r: np.linalg.norm(r.centre[:2] - c))
        assert r.cls == cls and np.linalg.norm(r.centre[:2] - c) < 1.0


def test_detection_formats():
    names = ("sparse", "medium", "dense", "commercial")
    a = as_detections(np.array([[1, 2, 11, 12, 0.5, 2]]), names)
    assert a == [BoxDetection(1, 2, 11, 12, 0.5, 2, "dense")]
    assert as_detections([{"xyxy": [1, 2, 11, 12], "score": 0.5, "cls": 3}], names)[0].name == "commercial"
    assert as_detections(a)[0] == a[0] and as_detections(np.zeros((0, 6))) == [] and as_detections(None) == []
    torch = pytest.importorskip("torch")
    t = as_detections(torch.tensor([[1.0, 2, 11, 12, 0.25, 0]]), names)
    assert t[0].name == "sparse" and t[0].score == 0.25

    class ChannelsDetector:                       # detect(image, channels=...) as perception.detector's
        seen = []

        def detect(self, image, channels="bgr"):
            self.seen.append(channels)
            return [BoxDetection(1, 2, 11, 12, 0.9, 1, "medium")]

    class F:
        rgb = np.zeros((8, 8, 3), np.uint8)
        position, rotation, t = np.array([0.0, 0, 50]), gimbal_rot(-90, 0), 0.0

        class intrinsics:
            fx = fy = 8.0
            cx = cy = 4.0
            width = height = 8
    det = ChannelsDetector()
    det.names = names
    per = DetectorPerception(det, GridFrame(-50, -50, 10, (10, 10, 3)), min_box_px=0)
    per.observe(F)
    assert det.seen == ["rgb"] and per.class_names == names and len(per.last_localisations) == 1


def test_detector_module_detections_are_accepted():
    try:
        from perception.detector import Detection
    except Exception as e:                        # being written elsewhere; torch / cv2 absent
        pytest.skip(f"perception.detector not importable: {e}")
    d = Detection(1.0, 2.0, 11.0, 12.0, 0.5, 2, "dense")
    assert as_detections([d]) == [BoxDetection(1.0, 2.0, 11.0, 12.0, 0.5, 2, "dense")]


# --- the oracle -----------------------------------------------------------------------------

def test_oracle_returns_exactly_the_regions_within_r():
    from planner.sensing import DiscSensor as Sensor
    from scmp_sim.sensing.oracle import OraclePerception
    from scmp_sim.world.scenario import load_scenario
    sc = load_scenario("synthetic-100")
    world, gm = sc.mission.world, sc.grid
    assert world.n_regions > 50
    rng = np.random.default_rng(5)
    for R in (1.0, 3.0, 4.5):
        orc = OraclePerception(sc, R, report="visible")
        exact = OraclePerception(sc, R, report="visible", snap_to_cell=False)
        sensor = Sensor(world, R)
        for _ in range(40):
            cell = rng.integers(0, world.shape)
            pos = gm.cell_centre_local(cell)                   # camera at a cell centre
            got = orc.observe_position(pos, 1.0)
            assert sorted(u.track_id for u in got) == sorted(sensor.sense(cell).tolist())
            near = pos + rng.uniform(-4.9, 4.9, 3)              # within half a cell: senses as its cell
            assert sorted(orc.visible(near).tolist()) == sorted(sensor.sense(cell).tolist())
            off = pos + rng.uniform(-5, 5, 3)                  # unsnapped: Euclidean in continuous cells
            cont = (off - [*gm.spec.origin, 0.0]) / gm.spec.cell_size - 0.5
            d = np.linalg.norm(world.region_centres - cont, axis=1)
            assert sorted(exact.visible(off).tolist()) == np.flatnonzero(d <= R).tolist()
    # report='new': each region once, with the frame and time it was first within range
    orc = OraclePerception(sc)
    assert orc.view_radius == sc.view_radius
    seen: dict[int, RegionUpdate] = {}
    for f in range(60):
        cell = (f + 20, 50, 1)

        class F:
            position = gm.cell_centre_local(cell)
            t = 0.25 * f
        for u in orc.observe(F):
            assert u.track_id not in seen and u.first_seen_frame == f and u.first_seen_t == 0.25 * f
            assert u.kind == "private" and u.cells == (u.cell,) and u.confidence == 1.0
            assert u.cls == world.risk_classes[world.region_classes[u.track_id]].name
            assert np.allclose(u.centre, gm.cell_centre_local(u.cell))
            seen[u.track_id] = u
    assert seen and set(seen) == {u.track_id for u in orc.regions()}
    assert isinstance(orc, Perception)


# --- rendered frames ------------------------------------------------------------------------

from shared_worlds import city_world, data_dir  # noqa: E402


def gt_boxes(seg: np.ndarray, min_area_px: float = 64.0, border: bool = False):
    """One tight box per building index in the mask: (index, (x1, y1, x2, y2)) in continuous
    pixels; boxes under min_area_px (area) or (unless ``border``) touching the image border
    are dropped."""
    h, w = seg.shape
    out = []
    idx = np.unique(seg[seg >= 0])
    for i in idx:
        ys, xs = np.nonzero(seg == i)
        x1, x2, y1, y2 = xs.min(), xs.max() + 1, ys.min(), ys.max() + 1
        if (not border and (x1 <= 0 or y1 <= 0 or x2 >= w or y2 >= h)) or (x2 - x1) * (y2 - y1) < min_area_px:
            continue
        out.append((int(i), (float(x1), float(y1), float(x2), float(y2))))
    return out


def class_name(b) -> str:
    return "commercial" if b.cls.value == "obstacle" else b.cls.value


@pytest.fixture(scope="module")
def rendered(tmp_path_factory):
    """48 frames from 30-60 m (the issue's condition), gimbal pitch -90..-30 (the issue's
    camera range), any heading, over random building centroids."""
    p = pytest.importorskip("pybullet")
    from scmp_sim.sim.airframe import load_airframe
    from scmp_sim.sim.camera import Renderer, camera_intrinsics
    from scmp_sim.sim.gimbal import Gimbal
    from scmp_sim.sim.scene import CityScene
    from scmp_sim.world.mesh import build_meshes
    from scmp_sim.world.scenario import load_scenario
    world = city_world()
    sc = load_scenario(world, data_dir())
    client = p.connect(p.DIRECT)
    scene = CityScene(sc.city, build_meshes(sc.city, tmp_path_factory.mktemp("meshes")), client, render_kind="tiny")
    af = load_airframe()
    k = camera_intrinsics(af)
    r = Renderer("tiny")
    rng = np.random.default_rng(7)
    cent = np.array([b.centroid for b in sc.city.modelled()])
    frames = []
    for f in range(48):
        xy = cent[rng.integers(len(cent))] + rng.uniform(-20, 20, 2)
        g = Gimbal(af)
        g.set_angles(float(rng.uniform(-90, -30)), 0.0)
        q = p.getQuaternionFromEuler([0, 0, float(rng.uniform(-math.pi, math.pi))])
        pos, rot = g.camera_pose([xy[0], xy[1], float(rng.uniform(30, 60))], q)
        frames.append(r.capture(scene, pos, rot, k, t=0.5 * f))
    yield world, sc, scene, frames
    scene.close()
    p.disconnect(client)


def _binomial_cdf(n: int, q: float) -> np.ndarray:
    """P(K <= k) for k = 0..n, K binomial (n, q)."""
    k = np.arange(n + 1)
    logp = [math.lgamma(n + 1) - math.lgamma(i + 1) - math.lgamma(n - i + 1) for i in k]
    return np.cumsum(np.exp(np.array(logp) + k * math.log(q) + (n - k) * math.log1p(-q)))


def quantile_ci(x, q: float, conf: float = 0.95) -> tuple[float, float]:
    """A distribution-free ``conf`` confidence interval of the ``q``-quantile of the distribution
    x was drawn from: order statistics of x between which the true quantile lies with
    probability >= ``conf`` (the number of draws below it is binomial (n, q))."""
    x = np.sort(np.asarray(x, dtype=float))
    cdf, tail = _binomial_cdf(len(x), q), (1.0 - conf) / 2
    lo = int(np.searchsorted(cdf, tail, side="right"))     # P(K < lo) <= tail
    hi = int(np.searchsorted(cdf, 1.0 - tail))             # P(K > hi) <= tail
    return float(x[max(lo - 1, 0)]), float(x[min(hi, len(x) - 1)])


def quantile_goal_missed(errs, bound: float, q: float, conf: float = 0.99) -> tuple[bool, int, int]:
    """Whether errs show their ``q``-quantile above ``bound`` at confidence ``conf``: more of them
    over ``bound`` than a share ``1 - q`` gives but with probability ``1 - conf`` (one-sided
    exact binomial test). Returns (missed, count over bound, the most the goal allows)."""
    over = int(np.sum(np.asarray(errs) > bound))
    allowed = int(np.searchsorted(_binomial_cdf(len(errs), 1.0 - q), conf))
    return over > allowed, over, allowed


#: What these 48 frames measured (AMD EPYC Zen 3). The boxes come from TinyRenderer's masks, which
#: neither numba nor torch compute: the same numbers under NUMBA_CPU_NAME=generic
#: ATEN_CPU_CAPABILITY=default. Look seeds 0-7 draw the trees, roofs and ground anew (trees hide
#: parts of buildings and so move the boxes: a far larger change than a CPU's last bits):
#: portland-gateway-100, detectable boxes at any range: 393-411 boxes, median 1.34-1.50 m, p95
#: 7.5-8.8 m (3.4-4.5 % over 10 m; the first 24 frames alone: p95 4.9-7.2 m); within 150 m:
#: median 1.27-1.42 m, p95 4.4-5.6 m. The look a CPU without FMA draws for look seed 0 (libm's
#: last bits move a few footprint vertices, and the look is seeded by a hash of the footprints;
#: GLIBC_TUNABLES=glibc.cpu.hwcaps=-AVX2,-FMA,-AVX,-AVX512F, as .ci/run's second pass sets it):
#: 395 boxes, p95 9.0 m (within 150 m 4.7 m). Over 96 frames (look seed 0): p95 7.8 m, its 95 %
#: interval 6.6-9.2 m: the goal is met, without much to spare.
#: synthetic-100 (the fallback without the Portland data; the goal was set on Portland): within
#: 150 m median 1.05-1.24 m, p95 4.3-4.8 m; at any range the goal is NOT met: p95 12.4-14.0 m
#: (6.6-8.0 % over 10 m); over 96 frames 14.8 m, 95 % interval 13.1-17.5 m. The error grows
#: with range alike in both worlds (p95 3.4-3.6 m within 100 m, 18-19 m at 150-250 m, 38-50 m
#: at 250-500 m); synthetic-100 shows 2.8 times as many detectable boxes beyond 150 m (71-87 in
#: these frames, Portland 26-33). There the any-range p95 is held to its measured spread plus
#: 3 m (SYNTHETIC_ANY_RANGE_P95_M): a regression guard, not the goal.
GOAL_MEDIAN_M, GOAL_P95_M = 5.0, 10.0
SYNTHETIC_ANY_RANGE_P95_M = 17.0


@pytest.mark.numerics
def test_localisation_on_rendered_frames(rendered, record_property):
    """The issue's goal (issue 5) on rendered Portland frames from 30-60 m: median <= 5 m, p95
    <= 10 m, over the boxes the detector is trained to find (its label rule, LabelRule(): >= 400
    visible pixels filling >= 30 % of the box; off the image border), at any range and within
    DetectorPerception's 150 m cut; every box of >= 64 px area (wider): median <= 5 m. On
    synthetic-100 (no Portland data) the goal within 150 m, and the any-range p95 against its
    measured value (the numbers above).

    A goal on a quantile is tested as a quantile estimate with its uncertainty: it fails when the
    boxes show the quantile above the bound at 99 % confidence (for the p95 of some 400 boxes:
    more than about 30 over 10 m, where 5 % is 20). The p95 is printed with its distribution-free
    95 % interval."""
    from scmp_sim.datagen.settings import LabelRule
    rule = LabelRule()
    world, sc, scene, frames = rendered
    bl = sc.city.buildings
    rows, n_none, dt = [], 0, 0.0
    for fr in frames:
        cam = CameraModel.from_frame(fr)
        for i, box in gt_boxes(fr.segmentation):
            b = bl[i]
            n_px = int(np.sum(fr.segmentation == i))
            detectable = n_px >= rule.min_pixels and n_px >= rule.min_fill * (box[2] - box[0]) * (box[3] - box[1])
            t0 = time.perf_counter()
            loc = localise_box(box, cam, class_name(b), config=LocaliseConfig(max_range_m=500.0))
            dt += time.perf_counter() - t0
            if loc is None:
                n_none += 1
                continue
            rows.append((float(np.linalg.norm(loc.point[:2] - np.array(b.centroid))), loc.range_m, detectable))
    a = np.array(rows)
    errs, ranges, det = a[:, 0], a[:, 1], a[:, 2] > 0
    n_all = len(errs) + n_none
    sets = {"det": errs[det], "near": errs[det & (ranges <= 150.0)],      # DetectorPerception's max_range_m
            "all": errs}
    stats = {"world": world, "boxes": n_all, "none": n_none, "ms_per_box": 1e3 * dt / max(n_all, 1)}
    for name, e in sets.items():
        stats |= {f"{name}_n": len(e), f"{name}_median_m": float(np.median(e)),
                  f"{name}_p95_m": float(np.percentile(e, 95)),
                  f"{name}_p95_ci95_m": tuple(round(v, 2) for v in quantile_ci(e, 0.95))}
    for kk, v in stats.items():
        record_property(kk, v)
    print(f"\nlocalisation on {world}: " + ", ".join(f"{kk} {v:.2f}" if isinstance(v, float) else f"{kk} {v}"
                                                 for kk, v in stats.items()))
    assert stats["det_n"] >= 300, stats
    goal = ["near", "det"] if world.startswith("portland") else ["near"]
    for name in goal:
        for bound, q in ((GOAL_MEDIAN_M, 0.5), (GOAL_P95_M, 0.95)):
            missed, over, allowed = quantile_goal_missed(sets[name], bound, q)
            assert not missed, f"{name}: {over} of {len(sets[name])} boxes over {bound} m (the goal allows {allowed}): {stats}"
    if "det" not in goal:
        assert stats["det_p95_m"] <= SYNTHETIC_ANY_RANGE_P95_M, stats
    assert stats["all_median_m"] <= GOAL_MEDIAN_M, stats
    assert n_none <= 0.1 * n_all, stats


@pytest.mark.numerics
def test_detector_perception_on_rendered_frames(rendered):
    """The whole pipeline with a ground-truth 'detector' (boxes from the mask, clipped at the
    border as a detector's are) over one straight flight line at 25 m: confirmed private tracks
    lie on residential buildings, and cover most of what the oracle senses."""
    from scmp_sim.sensing.oracle import OraclePerception
    from scmp_sim.sim.camera import Renderer
    from scmp_sim.sim.gimbal import gimbal_rotation
    world, sc, scene, frames = rendered
    bl = sc.city.buildings

    class MaskDetector:
        frame = None

        def detect(self, image):
            assert image is self.frame.rgb
            return [BoxDetection(*box, score=0.8, name=class_name(bl[i]))
                    for i, box in gt_boxes(self.frame.segmentation, border=True)]

    det = MaskDetector()
    per = DetectorPerception(det, sc.grid)
    orc = OraclePerception(sc)                               # R = 3 cells
    k = frames[0].intrinsics
    r = Renderer("tiny")
    e0, n0, e1, n1 = sc.grid.spec.extent
    rc = np.array([b.centroid for b in bl if b.cls.residential])
    inner = rc[(rc[:, 0] > e0 + 100) & (rc[:, 0] < e1 - 100) & (rc[:, 1] > n0 + 100) & (rc[:, 1] < n1 - 100)]
    n_near = [(np.sum(np.linalg.norm(rc - c, axis=1) < 50.0), i) for i, c in enumerate(inner)]
    start = inner[max(n_near)[1]]                            # the most residential spot in the grid
    rot = gimbal_rotation(math.radians(-70), 0.0)            # body heading east
    for f in range(12):
        pos = np.array([start[0] - 40 + 8.0 * f, start[1], 25.0])   # 25 m: layer 2's centre
        det.frame = r.capture(scene, pos, rot, k, t=0.5 * f)
        per.observe(det.frame)
        orc.observe(det.frame)
    priv = [u for u in per.regions() if u.private]
    assert len(priv) >= 5
    import shapely
    from shapely.strtree import STRtree
    resid = [b for b in bl if b.cls.residential]
    tree = STRtree([b.footprint for b in resid])
    ok = 0
    for u in priv:                     # on a residential footprint (truncated views: not its centre)
        j = tree.query_nearest(shapely.Point(*u.centre[:2]), max_distance=2.0)
        ok += len(j) > 0
        assert 0 <= u.first_seen_frame <= 11 and u.hits >= 1 and 0 < u.confidence <= 1
    assert ok >= 0.9 * len(priv), (ok, len(priv))
    # what the oracle senses (region cells within R of the camera): their buildings are found
    truth = {u.cell for u in orc.regions()}
    found = {c for u in priv for c in u.cells}
    bld = {int(sc.grid.cell_building[c]) for c in truth}
    hit = {i for i in bld if any(bl[i].footprint.distance(shapely.Point(*u.centre[:2])) <= 2.0 for u in priv)}
    print(f"\nflight line: {len(priv)} private tracks ({ok} on a residential footprint), {len(found)} cells; "
          f"oracle: {len(truth)} region cells ({len(truth & found)} among the tracks' cells) of {len(bld)} "
          f"buildings, {len(hit)} of them tracked")
    assert bld and len(hit) >= 0.75 * len(bld)
