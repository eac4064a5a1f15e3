"""Measure the shipped detector's sensing table on rendered frames (``scmp-sim perception sensing-table``).

The envelope the plans fly: camera positions drawn uniformly over the world's grid at the centre
height of each of its layers (clear of roofs within 2 m), each camera mode of
``assets/m100/params.toml [camera_modes]`` at its pitch and world-fixed yaw, the recorded frame
downscaled to the detector's input width (``[sensing] detector_width_px``, 416 px; the height by
the mode's aspect ratio, so the mode's focal length in the detector's input is exactly
``focal_det`` of :mod:`scmp_sim.world.camera_sensing`). Frames are rendered by the data-set
renderer (:func:`scmp_sim.datagen.render.render_sample`, the simulator's city look, its own
colours: no domain randomisation, as a flight sees it). Frame ``i`` uses mode ``i % K`` and
layer ``(i // K) % Z``; its position is drawn from ``default_rng([seed, i, 0x5E45])``.

Truth: every private building (class sparse, medium or dense) with at least 16 visible pixels
(the label rule's ignore threshold; no fill rule), its visible-pixel box. A truth building is
*detected* when a private-class box of the detector (at its file's operating threshold) has IoU
>= 0.5 with it (greedy by score, one box per building: COCO's rule, class-agnostic among the
private classes since any private class makes a private region). A *false alarm* is a
private-class box that matches no private truth building (IoU < 0.5 with every one, those under
16 px included), whose ray through its bottom-centre pixel meets the ground (the perception drops
any other box, issue 26: so a frame with no ground in view has none), and whose centre pixel is not
on a private building (a box on a house that misses the IoU rule, e.g. a fragment of a roof that
fills the frame, localises onto that house's region: no region that is not there). It would add a
believed region where none is (a commercial building or a lawn taken for a house counts). The
table also records every unmatched private box per mode (``unmatched``) for the reader. Each truth building is binned by its least extent in the detector input
(``footprint_extent * fx / depth``, depth along the optical axis to its footprint's centroid at
mid-height; the world layer computes the same for a cell) and its off-nadir angle (from the
camera to that point).

Imports: the data-set renderer (pybullet), the world's scenario and tables, perception's detector
(torch, lazily).
"""

from __future__ import annotations

import math
import shlex
import sys
import time
from pathlib import Path

import numpy as np

from scmp_sim.datagen.labels import Box
from scmp_sim.datagen.poses import CameraPose
from scmp_sim.datagen.render import render_sample
from scmp_sim.datagen.settings import CLASS_ID, CLASSES, LabelRule
from scmp_sim.datagen.source_scene import SourceScene
from scmp_sim.datagen.sources import Source
from scmp_sim.errors import UserError
from scmp_sim.resources import DEFAULT_WEIGHTS
from scmp_sim.sim.camera import Renderer, camera_intrinsics
from scmp_sim.sim.gimbal import gimbal_rotation
from scmp_sim.vehicle.camera_modes import load_camera_modes, load_sensing
from scmp_sim.world.camera_sensing import footprint_extent
from scmp_sim.world.detector_table import SensingTable, file_sha256
from scmp_sim.world.scenario import load_scenario

#: Bin edges of the table: least extent in the detector's input (px) and off-nadir angle (deg).
EXTENT_BINS_PX = (0.0, 5.0, 10.0, 20.0, 40.0, 80.0, math.inf)
ANGLE_BINS_DEG = (0.0, 15.0, 30.0, 45.0, 60.0, 90.0, 180.0)
#: Matching rule: IoU of a private box with a truth building's visible-pixel box.
MATCH_IOU = 0.5
#: Truth: private buildings with at least this many visible pixels (the label rule's ignore floor).
TRUTH_MIN_PIXELS = 16
PRIVATE_IDS = frozenset(i for i, n in enumerate(CLASSES) if n != "commercial")
PRIVATE_CLASSES = frozenset(c for c, i in CLASS_ID.items() if i in PRIVATE_IDS)


def building_geometry(city, building: int, cam: np.ndarray, rot: np.ndarray, fx: float) -> tuple[float, float]:
    """(least extent in px, off-nadir angle in deg) of ``building`` from a camera at ``cam``
    (ENU m) with optical-to-ENU rotation ``rot`` and focal length ``fx`` px (module docstring)."""
    b = city.buildings[int(building)]
    c = b.footprint.centroid
    v = np.array([c.x, c.y, b.base + 0.5 * b.height]) - cam
    depth = float(v @ rot[:, 2])
    px = footprint_extent(b.footprint) * fx / max(depth, 0.1)
    ang = math.degrees(math.acos(float(np.clip(-v[2] / max(np.linalg.norm(v), 1e-9), -1.0, 1.0))))
    return px, ang


def _iou(a, boxes: np.ndarray) -> np.ndarray:
    x0, y0, x1, y1 = a
    ix = np.clip(np.minimum(x1, boxes[:, 2]) - np.maximum(x0, boxes[:, 0]), 0, None)
    iy = np.clip(np.minimum(y1, boxes[:, 3]) - np.maximum(y0, boxes[:, 1]), 0, None)
    inter = ix * iy
    union = (x1 - x0) * (y1 - y0) + (boxes[:, 2] - boxes[:, 0]) * (boxes[:, 3] - boxes[:, 1]) - inter
    return inter / np.maximum(union, 1e-9)


def match(truth: list[Box], dets, iou: float = MATCH_IOU) -> tuple[np.ndarray, list]:
    """(detected flag per truth box, unmatched detections): private-class detections ``dets``
    (perception.detector.Detection, by decreasing score) matched greedily to the truth boxes
    (pixel-edge xyxy of the visible pixels) at IoU >= ``iou``; a second box on a matched building
    (IoU >= ``iou`` with it) is a duplicate, not unmatched."""
    tb = np.array([[t.x0, t.y0, t.x1 + 1, t.y1 + 1] for t in truth], dtype=np.float64).reshape(-1, 4)
    hit = np.zeros(len(truth), dtype=bool)
    left = []
    for d in dets:
        if not len(tb):
            left.append(d)
            continue
        ov = _iou((d.x1, d.y1, d.x2, d.y2), tb)
        free = np.where(hit, -1.0, ov)
        k = int(np.argmax(free))
        if free[k] >= iou:
            hit[k] = True
        elif not np.any(ov >= iou):
            left.append(d)
    return hit, left


def is_false_alarm(d, segmentation: np.ndarray, private_buildings: set, rot: np.ndarray, k) -> bool:
    """Whether an unmatched box ``d`` is a false alarm (module docstring): its bottom-centre ray
    meets the ground, and its centre pixel is not on a private building."""
    u, v = 0.5 * (d.x1 + d.x2), d.y2
    ray = rot @ np.array([(u - k.cx) / k.fx, (v - k.cy) / k.fy, 1.0])
    if ray[2] >= 0.0:
        return False
    h, w = segmentation.shape
    i = int(np.clip(0.5 * (d.y1 + d.y2), 0, h - 1))
    j = int(np.clip(u, 0, w - 1))
    return int(segmentation[i, j]) not in private_buildings


def measure(world: str, frames: int, *, data_dir=None, weights: str | Path = DEFAULT_WEIGHTS, seed: int = 0,
            command: str | None = None, progress: bool = True, cache_dir=None) -> SensingTable:
    """Render ``frames`` frames of ``world`` (module docstring), run the detector of ``weights``
    at its operating threshold, and return the measured :class:`SensingTable`."""
    # torch (perception.detector): heavy, only for the measurement
    from perception.detector import Detector

    if frames < 1:
        raise UserError(f"--frames must be >= 1, got {frames}")
    t0 = time.perf_counter()
    sc = load_scenario(world, data_dir, risk_model="camera", sensing="radius")
    if sc.city is None:
        raise UserError(f"{world}: the sensing table needs a city world (buildings to render)")
    det = Detector(weights, channels="rgb")
    private_names = {i for i, n in enumerate(det.names) if n != "commercial"}
    modes = load_camera_modes()
    width = load_sensing().detector_width_px
    names = list(modes)
    gmap = sc.grid
    X, Y, Z = gmap.shape
    cs = gmap.spec.cell_size
    e0, n0 = gmap.spec.origin
    rule = LabelRule(min_pixels=TRUTH_MIN_PIXELS, min_fill=0.0, ignore_min_pixels=TRUTH_MIN_PIXELS)
    E, A = len(EXTENT_BINS_PX) - 1, len(ANGLE_BINS_DEG) - 1
    n_truth = np.zeros((E, A), dtype=np.int64)
    n_det = np.zeros((E, A), dtype=np.int64)
    n_frames = {m: 0 for m in names}
    n_fa = {m: 0 for m in names}
    n_un = {m: 0 for m in names}
    private_b = {i for i, b in enumerate(sc.city.buildings) if b.cls in PRIVATE_CLASSES}
    renderer = Renderer("tiny")
    with SourceScene(Source(f"world:{world}", sc.city), cache_dir) as src:
        for i in range(frames):
            name = names[i % len(names)]
            m = modes[name]
            z = (((i // len(names)) % Z) + 0.5) * cs
            rng = np.random.default_rng([seed, i, 0x5E45])
            for _ in range(100):
                x, y = e0 + rng.uniform(0, X * cs), n0 + rng.uniform(0, Y * cs)
                if src.max_top_near(x, y, 2.0) < z - 0.5:
                    break
            h = max(1, round(width * m.resolution[1] / m.resolution[0]))
            k = camera_intrinsics(None, (width, h), hfov_deg=m.hfov_deg)
            rot = gimbal_rotation(math.radians(m.pitch_deg), math.radians(m.yaw_deg))
            pose = CameraPose(np.array([x, y, z]), rot, k, z, m.pitch_deg, m.yaw_deg)
            s = render_sample(src, pose, None, rule, renderer=renderer)
            truth = [b for b in s.boxes + s.ignored if b.cls in PRIVATE_IDS and b.pixels >= TRUTH_MIN_PIXELS]
            dets = [d for d in det.detect(np.ascontiguousarray(s.rgb)) if d.cls in private_names]
            hit, left = match(truth, dets)
            n_frames[name] += 1
            n_un[name] += len(left)
            n_fa[name] += sum(is_false_alarm(d, s.segmentation, private_b, rot, k) for d in left)
            for t, h_ in zip(truth, hit):
                px, ang = building_geometry(sc.city, t.building, pose.position, rot, k.fx)
                a = min(int(np.searchsorted(EXTENT_BINS_PX, px, side="right")) - 1, E - 1)
                b = min(int(np.searchsorted(ANGLE_BINS_DEG, ang, side="right")) - 1, A - 1)
                n_truth[a, b] += 1
                n_det[a, b] += int(h_)
            if progress and (i + 1) % 25 == 0:
                print(f"sensing table: {i + 1}/{frames} frames, {time.perf_counter() - t0:.0f} s", file=sys.stderr)
    cmd = command or f"scmp-sim perception sensing-table --world {shlex.quote(world)} --frames {frames} --seed {seed}"
    return SensingTable(file_sha256(weights), EXTENT_BINS_PX, ANGLE_BINS_DEG, n_truth, n_det, n_frames, n_fa,
                        float(det.conf), MATCH_IOU, cmd, time.perf_counter() - t0, n_un,
                        (f"{world}: positions uniform over the grid at each layer's centre height, modes "
                         f"{', '.join(names)} round robin, frames {width} px wide; truth: private buildings with "
                         f">= {TRUTH_MIN_PIXELS} visible px; match IoU >= {MATCH_IOU} to a private-class box",))
