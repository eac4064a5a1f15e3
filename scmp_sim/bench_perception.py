"""``scmp-sim bench perception``: detector inference time per 416x416 frame on one CPU thread, and
monocular localisation time per box.

The detector runs on real rendered frames when a data set folder is given (``--data``), else on a
random image of the model's input size; the figure is the median over ``--runs`` calls of the
model alone and of the whole ``Detector.detect`` (letterbox, model, decode, NMS). Localisation is
timed on boxes of the same frames' labels (or synthetic boxes), ``perception.localise.localise_box``
with its default prism fit.
"""

from __future__ import annotations

import statistics
import sys
import time
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

from .cli import UserError

SECTION = "perception"


def run_perception_bench(args) -> int:
    import torch

    from perception.detector import Detector, benchmark
    from perception.localise import CameraModel, localise_box
    from perception.weights import WeightsError

    from .bench import machine_info, write_section

    if args.runs < 1:
        raise UserError(f"--runs must be >= 1, got {args.runs}")
    try:
        det = Detector(args.weights, threads=1)
    except WeightsError as e:
        raise UserError(str(e)) from None
    image = None
    if args.data:
        import cv2

        imgs = sorted((Path(args.data) / "images").rglob("*.jpg"))
        if imgs:
            image = cv2.imread(str(imgs[0]), cv2.IMREAD_COLOR)
    print(f"bench perception: {args.runs} runs, 1 thread ...", file=sys.stderr)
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

    m = machine_info()
    goal = "PASS" if b["model_ms_median"] <= 5.0 else "MISS"
    lines = [f"<!-- BEGIN {SECTION} -->", "## Perception", "",
             "Written by `scmp-sim bench perception` (scmp_sim/bench_perception.py); rerun it to refresh this section.",
             "", f"- machine: {m['cpu']}, {m['cores']} cores, {m['ram']} RAM, torch {torch.__version__}, "
             f"commit {m['commit']}, {datetime.now(timezone.utc):%Y-%m-%d %H:%M} UTC",
             f"- detector: `{args.weights}`, {n_params / 1e6:.2f} M parameters, input {b['img_size']}x{b['img_size']}, "
             f"1 torch thread, {'a rendered frame' if image is not None else 'a random image'}; median of {args.runs}",
             "", "| step | median | goal |", "|---|---|---|",
             f"| model forward | {b['model_ms_median']:.2f} ms | <= 5 ms: {goal} |",
             f"| whole detect (letterbox, model, decode, NMS) | {b['detect_ms_median']:.2f} ms | |",
             f"| localise one box (prism fit) | {loc_ms:.2f} ms | |",
             "", "For scale: ultralytics yolo11n measured 26.5 ms at 320 px on this machine (issue text).",
             f"<!-- END {SECTION} -->"]
    text = "\n".join(lines)
    print(text)
    if args.out != "-":
        write_section(Path(args.out), SECTION, text)
        print(f"\nwrote the '## Perception' section of {args.out}")
    return 0


def add_perception_bench(sub) -> None:
    from .perception_cmd import DEFAULT_WEIGHTS

    q = sub.add_parser("perception", help="detector inference time (1 thread) and localisation time",
                       description=__doc__.splitlines()[0])
    q.add_argument("--weights", default=str(DEFAULT_WEIGHTS), help="weights file (default the shipped one)")
    q.add_argument("--data", default=None, help="a data set folder to take a rendered frame from")
    q.add_argument("--runs", type=int, default=100)
    q.add_argument("--out", default="BENCHMARKS.md", help="markdown file to update; '-' for none")
    q.set_defaults(func=run_perception_bench)
