"""``scmp-sim bench perception``: detector inference time per 416x416 frame on one CPU thread, and
monocular localisation time per box.

With ``--eval-data`` it also reports mAP@0.5, mAP@0.5:0.95, per-class AP and the recall of private
regions on a data set split (a held-out Portland split rendered by ``scmp-sim perception dataset``),
and it renders ``--loc-frames`` frames over Portland from 30-60 m for the localisation error (the
issue's condition, and wider sets for information).

The detector runs on real rendered frames when a data set folder is given (``--data``), else on a
random image of the model's input size; the figure is the median over ``--runs`` calls of the
model alone and of the whole ``Detector.detect`` (letterbox, model, decode, NMS). Localisation is
timed on boxes of the same frames' labels (or synthetic boxes), ``perception.localise.localise_box``
with its default prism fit.
"""

from __future__ import annotations

import math
import statistics
import time
from pathlib import Path

import numpy as np

from perception.localise import CameraModel, LocaliseConfig, localise_box

from scmp_sim.bench.report import DEFAULT_WORLD, emit_section, log, section_head
from scmp_sim.errors import UserError
from scmp_sim.world.scenario import load_scenario

SECTION = "perception"
TITLE = "Perception"
DESCRIPTION = __doc__.splitlines()[0]
#: Goals: model forward per frame (ms, 1 thread), mAP@0.5, recall of private regions,
#: localisation error on detectable boxes (median and p95, m).
GOAL_MODEL_MS = 5.0
GOAL_MAP50 = 0.85          # issue 16 (the city look; issue 10 asked 0.90 of the plain look)
GOAL_PRIVATE_RECALL = 0.95
GOAL_LOC_MEDIAN_M = 5.0
GOAL_LOC_P95_M = 10.0


def mask_boxes(seg: np.ndarray, min_pixels: int = 400, min_fill: float = 0.3, border: bool = False):
    """(building index, (x1, y1, x2, y2) continuous px, visible pixels) per building in a
    segmentation mask, by the detector's label rule (``scmp_sim.datagen.settings.LabelRule``:
    at least ``min_pixels`` visible pixels filling ``min_fill`` of the box); boxes touching the
    image border are left out unless ``border``."""
    h, w = seg.shape
    out = []
    for i in np.unique(seg[seg >= 0]):
        ys, xs = np.nonzero(seg == i)
        x1, x2, y1, y2 = xs.min(), xs.max() + 1, ys.min(), ys.max() + 1
        n = len(xs)
        if not border and (x1 <= 0 or y1 <= 0 or x2 >= w or y2 >= h):
            continue
        if n < min_pixels or n < min_fill * (x2 - x1) * (y2 - y1):
            continue
        out.append((int(i), (float(x1), float(y1), float(x2), float(y2)), int(n)))
    return out


def rendered_localisation(world: str | None = None, frames: int = 24, seed: int = 7,
                          altitude_m: tuple[float, float] = (30.0, 60.0),
                          pitch_deg: tuple[float, float] = (-90.0, -45.0), data_dir=None, cache_dir=None,
                          min_pixels: int | None = None, max_range_m: float = 150.0) -> dict:
    """Monocular localisation error on rendered frames (TinyRenderer, the M100's Z3 camera
    model, 416 px) over a city world (default Portland, ``portland-gateway-100``): ``frames``
    camera poses at an altitude uniform in ``altitude_m``, gimbal pitch uniform in
    ``pitch_deg``, any heading, above random building centroids (+-20 m); per frame the tight
    box of every building in the segmentation mask (off the image border), localised with the
    default prism fit and its class's height prior; error = horizontal distance to the
    footprint centroid. Three sets: ``detectable`` (boxes by the detector's label rule, at
    least ``min_pixels`` (default ``LabelRule().min_pixels``, 400) visible pixels filling 30 % of
    the box: what the shipped detector is trained to find; the
    issue's condition), ``near`` (those localised within ``max_range_m``, DetectorPerception's
    cut) and ``wide`` (every box of at least 64 px of area, any range). Returns a dict:
    per set n, median_m, p95_m; ms_per_box; failed (None results)."""
    # pybullet, the simulator and the data-set renderer: heavy; `scmp-sim` imports this module to build
    # its parser, so they load when the bench renders frames
    import pybullet as p
    from scmp_sim.datagen.settings import LabelRule
    from scmp_sim.datagen.sources import data_dir_default
    from scmp_sim.sim.airframe import load_airframe
    from scmp_sim.sim.camera import Renderer, camera_intrinsics
    from scmp_sim.sim.gimbal import Gimbal
    from scmp_sim.sim.scene import CityScene
    from scmp_sim.world.mesh import build_meshes

    world = world or DEFAULT_WORLD
    rule = LabelRule()
    min_pixels = rule.min_pixels if min_pixels is None else int(min_pixels)
    sc = load_scenario(world, data_dir_default(data_dir))
    client = p.connect(p.DIRECT)
    try:
        scene = CityScene(sc.city, build_meshes(sc.city, Path(cache_dir) if cache_dir else None), client,
                          render_kind="tiny")
        af = load_airframe()
        k = camera_intrinsics(af)
        r = Renderer("tiny")
        rng = np.random.default_rng(seed)
        cent = np.array([b.centroid for b in sc.city.modelled()])
        bl = sc.city.buildings
        rows, dt, n_loc, failed = [], 0.0, 0, 0
        for f in range(frames):
            xy = cent[rng.integers(len(cent))] + rng.uniform(-20, 20, 2)
            g = Gimbal(af)
            g.set_angles(float(rng.uniform(*pitch_deg)), 0.0)
            q = p.getQuaternionFromEuler([0, 0, float(rng.uniform(-math.pi, math.pi))])
            pos, rot = g.camera_pose([xy[0], xy[1], float(rng.uniform(*altitude_m))], q)
            fr = r.capture(scene, pos, rot, k, t=0.5 * f)
            cam = CameraModel.from_frame(fr)
            for i, box, n in mask_boxes(fr.segmentation, min_pixels=1, min_fill=0.0):
                if (box[2] - box[0]) * (box[3] - box[1]) < 64:
                    continue
                b = bl[i]
                name = "commercial" if b.cls.value == "obstacle" else b.cls.value
                t0 = time.perf_counter()
                loc = localise_box(box, cam, name, config=LocaliseConfig(max_range_m=500.0))
                dt += time.perf_counter() - t0
                n_loc += 1
                detectable = n >= min_pixels and n >= rule.min_fill * (box[2] - box[0]) * (box[3] - box[1])
                if loc is None:
                    failed += 1
                    continue
                rows.append((float(np.linalg.norm(loc.point[:2] - np.array(b.centroid))), loc.range_m, detectable))
        scene.close()
    finally:
        p.disconnect(client)
    a = np.array(rows, dtype=float).reshape(-1, 3)

    def part(sel):
        e = a[sel, 0]
        return {"n": int(len(e)), "median_m": float(np.median(e)) if len(e) else float("nan"),
                "p95_m": float(np.percentile(e, 95)) if len(e) else float("nan")}

    det = a[:, 2] > 0
    return {"world": world, "frames": frames, "altitude_m": list(altitude_m), "pitch_deg": list(pitch_deg),
            "min_pixels": min_pixels, "max_range_m": max_range_m, "detectable": part(det),
            "near": part(det & (a[:, 1] <= max_range_m)), "wide": part(np.ones(len(a), bool)),
            "failed": failed, "boxes": n_loc, "ms_per_box": 1e3 * dt / max(n_loc, 1)}


def run(args) -> int:
    """``scmp-sim bench perception``: options weights, data, runs, loc_frames, loc_world,
    data_dir, eval_data, eval_split, out."""
    # torch (with the detector): heavy, only for this bench
    import torch

    from perception.detector import Detector, benchmark

    if args.runs < 1:
        raise UserError(f"--runs must be >= 1, got {args.runs}")
    det = Detector(args.weights, threads=1)   # a bad file: WeightsError (a PerceptionError), one line
    image = None
    if args.data:
        import cv2  # heavy, only to read a rendered frame

        imgs = sorted((Path(args.data) / "images").rglob("*.jpg"))
        if imgs:
            image = cv2.imread(str(imgs[0]), cv2.IMREAD_COLOR)
    log(f"bench perception: {args.runs} runs, 1 thread ...")
    b = benchmark(det, image, runs=args.runs)
    n_params = sum(p.numel() for p in det.model.parameters())

    # localisation: a nadir camera 50 m up over a 10x10 grid of 12 m buildings
    k = 416
    f = (k / 2) / np.tan(np.radians(92 / 2))
    K = np.array([[f, 0, k / 2], [0, f, k / 2], [0, 0, 1.0]])
    cam = CameraModel(K, np.array([[1.0, 0, 0], [0, -1.0, 0], [0, 0, -1.0]]), np.array([0.0, 0.0, 50.0]), k, k)
    rng = np.random.default_rng(0)
    boxes = []
    for _ in range(200):
        cx, cy = rng.uniform(60, k - 60, 2)
        w, h = rng.uniform(10, 50, 2)
        boxes.append((cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2))
    ts = []
    for bx in boxes:
        t0 = time.perf_counter()
        localise_box(bx, cam, "sparse")
        ts.append(time.perf_counter() - t0)
    loc_ms = 1000 * statistics.median(ts)

    rl = None
    if args.loc_frames > 0:
        log(f"bench perception: localisation on {args.loc_frames} rendered frames, 30-60 m ...")
        rl = rendered_localisation(args.loc_world, frames=args.loc_frames, pitch_deg=(-90.0, -30.0),
                                   data_dir=args.data_dir)
    ev = None
    if args.eval_data:
        # torch data loading and evaluation: heavy, only with --eval-data
        from perception.data import YoloDataset
        from perception.evaluate import evaluate_predictions, predict_dataset

        ds = YoloDataset(args.eval_data, args.eval_split, det.config.img_size, augment=False)
        log(f"bench perception: evaluating on {args.eval_data} [{args.eval_split}] ...")
        dets, tgts, ops, igns = predict_dataset(det.model, det.config, ds, iou_thres=det.iou,
                                                operating=(det.conf, det.iou), return_ignore=True)
        ev = evaluate_predictions(dets, tgts, ops, det.config.names, det.conf, ignore=igns)
        ev_plain = evaluate_predictions(dets, tgts, ops, det.config.names, det.conf)
        n_ignore = sum(len(a) for a in ds.ignores) if ds.ignores is not None else 0

    goal = "PASS" if b["model_ms_median"] <= GOAL_MODEL_MS else "MISS"
    lines = section_head(SECTION, TITLE, "scmp-sim bench perception", "scmp_sim/bench/perception.py",
                         extra=f"torch {torch.__version__}") + [
             f"- detector: `{args.weights}`, {n_params / 1e6:.2f} M parameters, input {b['img_size']}x{b['img_size']}, "
             f"1 torch thread, {'a rendered frame' if image is not None else 'a random image'}; median of {args.runs}",
             "", "| step | median | goal |", "|---|---|---|",
             f"| model forward | {b['model_ms_median']:.2f} ms | <= {GOAL_MODEL_MS:g} ms: {goal} |",
             f"| whole detect (letterbox, model, decode, NMS) | {b['detect_ms_median']:.2f} ms | |",
             f"| localise one box (prism fit) | {loc_ms:.2f} ms | |",
             "", "For scale: ultralytics yolo11n measured 26.5 ms at 320 px on this machine (issue text)."]
    if ev is not None:
        ok50 = "PASS" if ev.map50 >= GOAL_MAP50 else "MISS"
        okr = "PASS" if ev.private_recall >= GOAL_PRIVATE_RECALL else "MISS"
        op = (det.weights.metadata or {}).get("operating") if det.weights is not None else None
        op_txt = (f"the weights file's operating threshold, chosen on `{op.get('data')}` [{op.get('split')}] for private "
                  f"recall {op.get('target_private_recall')}" if op else "the default threshold")
        lines += ["", f"Detection on `{args.eval_data}` [{args.eval_split}]: {ev.n_images} frames, {ev.n_targets} boxes, "
                  f"{n_ignore} ignore regions (visible buildings under the label rule: a detection on one counts "
                  "neither way) (pycocotools; operating point conf "
                  f"{ev.conf:g}, {op_txt}; NMS 0.5, match IoU 0.5):", "",
                  "| class | AP@0.5 | AP@0.5:0.95 | boxes | recall | precision |", "|---|---|---|---|---|---|"]
        for name in ev.ap50:
            pc = ev.per_class.get(name, {})
            lines.append(f"| {name} | {ev.ap50[name]:.3f} | {ev.ap[name]:.3f} | {pc.get('targets', 0)} | "
                         f"{pc.get('recall', float('nan')):.3f} | {pc.get('precision', float('nan')):.3f} |")
        lines += [f"| **all** | **{ev.map50:.3f}** (goal >= {GOAL_MAP50:.2f}: {ok50}) | {ev.map:.3f} | {ev.n_targets} | "
                  f"{ev.recall:.3f} | {ev.precision:.3f} |", "",
                  f"Recall of private regions (sparse, medium, dense; {ev.private_targets} boxes): "
                  f"**{ev.private_recall:.3f}** found as a private class (goal >= {GOAL_PRIVATE_RECALL:.2f}: {okr}), "
                  f"{ev.private_recall_exact:.3f} as their own class.", "",
                  f"Without the ignore regions (a detection on a building under the label rule is a false alarm): "
                  f"mAP@0.5 {ev_plain.map50:.3f}, mAP@0.5:0.95 {ev_plain.map:.3f}, precision {ev_plain.precision:.3f} "
                  f"(recall unchanged)."]
    if rl is not None:
        d, nr, wd = rl["detectable"], rl["near"], rl["wide"]
        ok = "PASS" if d["median_m"] <= GOAL_LOC_MEDIAN_M and d["p95_m"] <= GOAL_LOC_P95_M else "MISS"
        lines += ["", f"Localisation on rendered {rl['world']} frames ({rl['frames']} frames, 416 px, 92 deg, "
                  f"{rl['altitude_m'][0]:g}-{rl['altitude_m'][1]:g} m up, gimbal pitch {rl['pitch_deg'][0]:g}.."
                  f"{rl['pitch_deg'][1]:g}, any heading; tight boxes from the segmentation mask, off the border; "
                  "prism fit with the class height prior; error = distance to the footprint centroid):", "",
                  "| boxes | n | median | p95 | goal |", "|---|---|---|---|---|",
                  f"| the detector's label rule (>= {rl['min_pixels']} visible px), any range: the issue's condition | "
                  f"{d['n']} | {d['median_m']:.2f} m | {d['p95_m']:.2f} m | median <= {GOAL_LOC_MEDIAN_M:g}, p95 <= {GOAL_LOC_P95_M:g} m: {ok} |",
                  f"| ... localised within {rl['max_range_m']:g} m (DetectorPerception's cut) | {nr['n']} | "
                  f"{nr['median_m']:.2f} m | {nr['p95_m']:.2f} m | |",
                  f"| every box >= 64 px of area, any range (wider, information) | {wd['n']} | {wd['median_m']:.2f} m | "
                  f"{wd['p95_m']:.2f} m | |"]
    emit_section(args.out, SECTION, TITLE, lines)
    return 0
