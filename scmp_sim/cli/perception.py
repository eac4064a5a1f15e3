"""``scmp-sim perception dataset|train|eval|detect``: the building detector's data, training and use.

- dataset: render a YOLO data set from the simulator (scmp_sim.datagen.dataset): train split
  from the class-mixed synthetic cities, val split from Portland (held out) when the data
  directory is given, else held-out synthetic cities.
- train: the plain-torch YOLO detector (perception/) on such a data set; resumable.
- eval: mAP@0.5 and mAP@0.5:0.95 (pycocotools) and precision/recall at the operating threshold.
- calibrate: the operating threshold for a private-region recall target, written into the weights
  file only when the target is reached (or with --force).
- sensing-table: the detector's measured detection probability (per pixel extent and off-nadir
  angle) and false-alarm rate per camera mode on rendered frames, written beside the weights
  (scmp_sim.datagen.sensing_table; what the ``camera-detector`` grid sensing model draws with).
- detect: boxes on an image, drawn into a copy (default in the current directory, so that a data
  set's image folder never gains files the next training run would read as frames).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from scmp_sim.cli import options
from scmp_sim.errors import UserError
from scmp_sim.resources import DEFAULT_WEIGHTS

# perception.* (torch), cv2 and the data-set renderer (pybullet) are imported inside the commands:
# they are heavy, and every `scmp-sim` command builds this parser. perception's own errors
# (DatasetError, TrainError, WeightsError, ...) are in scmp_sim.errors.USER_ERRORS.


def cmd_dataset(args) -> int:
    # the data-set renderer (pybullet, numba, trimesh): heavy
    from scmp_sim.datagen.dataset import generate_dataset
    from scmp_sim.datagen.settings import Appearance

    sources = [s.strip() for s in args.sources.split(",")] if args.sources else None
    if args.images < 1:
        raise UserError(f"--images must be >= 1, got {args.images}")
    st = generate_dataset(args.out, sources, args.images, seed=args.seed, image_size=args.size,
                          split_name=args.split, cache_dir=args.cache_dir, progress=not args.no_progress,
                          jobs=args.jobs, data_dir=args.data_dir,
                          appearance=Appearance(look=args.look, colours=args.colours))
    print(st.summary())
    return 0


def cmd_train(args) -> int:
    # torch (perception.*): heavy, see the note above cmd_dataset
    from perception.train import train

    res = train(args.data, args.out, epochs=args.epochs, batch=args.batch, img_size=args.size, lr=args.lr,
                seed=args.seed, resume=args.resume, progress=not args.no_progress, threads=args.threads,
                init=args.init, val_every=args.val_every)
    best = "n/a" if res.best_map50 is None else f"{res.best_map50:.3f}"
    print(f"trained {res.epochs} epochs in {res.seconds:.0f} s ({res.images_per_s:.1f} images/s); "
          f"last {res.last}; best {res.best} (mAP@0.5 {best})")
    return 0


def _model_and_split(args, train_state: bool = False):
    """(model, weights file, data set split) from --weights, DATA and --split; one-line errors,
    among them a data set whose class names differ from the weights' (class ids are positions in
    the names list: scoring it would read every class as another)."""
    # torch (perception.*): heavy, see the note above cmd_dataset
    from perception.data import YoloDataset
    from perception.weights import load_model

    model, wf = load_model(args.weights, train_state=train_state)
    ds = YoloDataset(args.data, args.split, wf.config.img_size, augment=False)
    if ds.names is not None and tuple(ds.names) != tuple(wf.config.names):
        raise UserError(f"{args.data}: data set classes {list(ds.names)} differ from {args.weights}'s "
                        f"{list(wf.config.names)}")
    return model, wf, ds


def cmd_eval(args) -> int:
    # torch (perception.*): heavy, see the note above cmd_dataset
    from perception.evaluate import evaluate_model
    from perception.weights import operating_conf

    model, wf, ds = _model_and_split(args)
    conf = args.conf if args.conf is not None else operating_conf(wf)
    r = evaluate_model(model, wf.config, ds, conf=conf, nms_iou=args.nms, progress=not args.no_progress,
                       use_ignore=not args.no_ignore)
    n_ign = sum(len(a) for a in ds.ignores) if ds.ignores is not None and not args.no_ignore else 0
    print(f"{args.weights} on {args.data} [{args.split}]: {r.n_images} images, {r.n_targets} boxes"
          + (f", {n_ign} ignore regions" if n_ign else (" (ignore regions not used)" if args.no_ignore else "")))
    print(f"mAP@0.5 {r.map50:.3f}  mAP@0.5:0.95 {r.map:.3f}  precision {r.precision:.3f}  recall {r.recall:.3f} "
          f"at conf {r.conf:g}")
    if r.private_targets:
        print(f"private regions (sparse, medium, dense; {r.private_targets} boxes): recall {r.private_recall:.3f} "
              f"as any private class, {r.private_recall_exact:.3f} as their own class")
    for name, ap in r.ap50.items():
        pc = r.per_class.get(name, {})
        print(f"  {name:<11} AP@0.5 {ap if ap == ap else float('nan'):.3f}  AP@0.5:0.95 {r.ap.get(name, float('nan')):.3f}"
              f"  targets {pc.get('targets', 0)}"
              f"  recall {pc.get('recall', float('nan')):.3f}")
    if r.confusion:
        from perception.evaluate import confusion_text  # torch: heavy (loaded above already)

        print(f"confusion at conf {r.conf:g}, IoU {r.iou:g} (boxes; rows true, columns detected):")
        print(confusion_text(r.confusion, list(r.ap50)))
    if args.json:
        Path(args.json).write_text(json.dumps(r.to_dict(), indent=1))
    return 0


def cmd_calibrate(args) -> int:
    """Set a weights file's operating threshold for a private-region recall target on a split.
    When the target is out of reach nothing is written (exit 1) unless --force: the lowest
    threshold of the grid is no operating point one should deploy without knowing it."""
    # torch (perception.*): heavy, see the note above cmd_dataset
    from perception.evaluate import choose_operating_conf
    from perception.weights import save_weights

    if not 0.0 < args.recall <= 1.0:
        raise UserError(f"--recall must be in (0, 1], got {args.recall}")
    model, wf, ds = _model_and_split(args, train_state=True)     # a run's last.pt stays resumable
    op = choose_operating_conf(model, wf.config, ds, args.recall, nms_iou=args.nms, progress=not args.no_progress)
    print(f"{args.weights} on {args.data} [{args.split}]: operating threshold {op.conf:g}: private recall "
          f"{op.private_recall:.3f} (target {op.target_recall:g}{'' if op.met else ', NOT reached'}), "
          f"precision {op.precision:.3f}, recall {op.recall:.3f}")
    out = Path(args.out) if args.out else Path(args.weights)
    if not op.met and not args.force:
        print(f"scmp-sim: error: private recall target {op.target_recall:g} not reached: {op.private_recall:.3f} at the "
              f"lowest threshold {op.conf:g}; nothing written to {out} (--force writes it anyway)", file=sys.stderr)
        return 1
    meta = dict(wf.metadata or {})
    meta["operating"] = {"conf": op.conf, "nms_iou": args.nms, "target_private_recall": op.target_recall,
                         "met": op.met, "private_recall": round(op.private_recall, 4),
                         "precision": round(op.precision, 4), "data": str(args.data), "split": args.split,
                         "images": len(ds)}
    try:
        save_weights(out, wf.state_dict, wf.config, meta, wf.train_state)
    except OSError as e:
        raise UserError(f"cannot write {out}: {e}") from None
    print(f"operating threshold written into {out}", file=sys.stderr)
    return 0 if op.met else 1


def cmd_detect(args) -> int:
    # cv2 and torch (perception.detector): heavy
    import cv2

    from perception.detector import Detector

    image = Path(args.image)
    if not image.is_file():
        raise UserError(f"{image}: {'not a file' if image.exists() else 'no such image file'}")
    level = cv2.utils.logging.getLogLevel()
    cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_SILENT)   # its own log lines: the one below says it
    try:
        img = cv2.imread(str(image), cv2.IMREAD_COLOR)
    finally:
        cv2.utils.logging.setLogLevel(level)
    if img is None:
        raise UserError(f"{image}: not an image file OpenCV can read")
    det = Detector(args.weights, conf=args.conf)
    found = det.detect(img, channels="bgr")
    for d in found:
        print(f"{d.name:<11} {d.score:.2f}  ({d.x1:.0f}, {d.y1:.0f}, {d.x2:.0f}, {d.y2:.0f})")
    out = Path(args.output) if args.output else Path(Path(args.image).stem + "_boxes.png")    # current directory
    if not cv2.imwrite(str(out), det.draw(img, found)):
        raise UserError(f"cannot write {out}")
    print(f"{len(found)} boxes; drawn into {out}", file=sys.stderr)
    return 0


def cmd_sensing_table(args) -> int:
    # the data-set renderer (pybullet) and the detector (torch): heavy
    from scmp_sim.datagen.sensing_table import measure
    from scmp_sim.world.detector_table import table_path, write_table

    if args.frames < 1:
        raise UserError(f"--frames must be >= 1, got {args.frames}")
    weights = Path(args.weights)
    if not weights.is_file():
        raise UserError(f"--weights {weights}: no such file")
    out = Path(args.out) if args.out else table_path(weights)
    cmd = "scmp-sim perception sensing-table" + "".join(
        f" {k} {v}" for k, v in (("--world", args.world), ("--frames", args.frames), ("--seed", args.seed)))
    t = measure(args.world, args.frames, data_dir=args.data_dir, weights=weights, seed=args.seed, command=cmd,
                progress=not args.no_progress, cache_dir=args.cache_dir)
    write_table(t, out)
    p = t.p_detect
    print(f"{sum(t.frames.values())} frames, {int(t.n_truth.sum())} private buildings in view, "
          f"{int(t.n_detected.sum())} detected; {t.seconds:.0f} s -> {out}")
    for i in range(p.shape[0]):
        lo, hi = t.extent_bins_px[i], t.extent_bins_px[i + 1]
        cells = "  ".join(f"{t.n_detected[i, j]}/{t.n_truth[i, j]}" for j in range(p.shape[1]))
        print(f"  extent {lo:g}-{hi:g} px: {cells}")
    print("  false alarms per frame: " + ", ".join(f"{m} {t.false_alarm_rate(m):.3f} ({t.false_alarms[m]}/{t.frames[m]})"
                                                  for m in t.frames))
    return 0


def _model_and_split_options(q, data_help: str) -> None:
    """DATA, --weights, --split, --nms: what eval and calibrate read (see _model_and_split)."""
    q.add_argument("data", help=data_help)
    q.add_argument("--weights", default=str(DEFAULT_WEIGHTS), help="weights file (default the shipped one)")
    q.add_argument("--split", default="val")
    q.add_argument("--nms", type=float, default=0.5, help="NMS IoU of the detector (default 0.5)")


def register(sub) -> None:
    p = sub.add_parser("perception", help="detector data set, training, evaluation, detection")
    ps = p.add_subparsers(dest="perception_command", metavar="ACTION", required=True)

    q = ps.add_parser("dataset", help="render a YOLO data set from the simulator")
    q.add_argument("--out", required=True, help="data set folder (images/, labels/, dataset.yaml)")
    q.add_argument("--split", default="train", help="split name (default train; 'val' uses the held-out worlds)")
    q.add_argument("--images", type=int, default=2000, help="images to render (default 2000)")
    q.add_argument("--sources", default=None,
                   help="comma-separated sources: synthetic:SEED, random:SEED or world names (default per split)")
    q.add_argument("--size", type=int, default=416, help="image size in pixels (default 416)")
    q.add_argument("--seed", type=int, default=0)
    q.add_argument("--jobs", type=int, default=1, help="worker processes (default 1)")
    q.add_argument("--look", choices=("city", "plain"), default="city",
                   help="scene look: city (roofs by type, one colour distribution, streets, trees, shadows; default) "
                        "or plain (class-coloured boxes, the look before issue 16)")
    q.add_argument("--colours", choices=("drawn", "permuted", "single"), default="drawn",
                   help="city look: building colours as drawn (default), permuted among classes, or from a single "
                        "palette per surface (the colour-shortcut check renders the same poses each way)")
    options.world_dirs(q)
    options.no_progress(q)
    q.set_defaults(func=cmd_dataset)

    q = ps.add_parser("train", help="train the detector (resumable)")
    q.add_argument("data", help="data set folder or its dataset.yaml")
    q.add_argument("--out", default="runs/detector", help="run folder: checkpoints, log CSV (default runs/detector)")
    q.add_argument("--epochs", type=int, default=30)
    q.add_argument("--batch", type=int, default=16)
    q.add_argument("--size", type=int, default=None, help="input size (default the model's, 416)")
    q.add_argument("--lr", type=float, default=2e-3)
    q.add_argument("--seed", type=int, default=0)
    q.add_argument("--threads", type=int, default=None, help="torch CPU threads (default all cores)")
    q.add_argument("--resume", action="store_true", help="continue from <out>/last.pt")
    q.add_argument("--init", default=None, help="start a fresh run from these weights (fine-tuning; e.g. the shipped file)")
    q.add_argument("--val-every", type=int, default=1, help="evaluate the val split every N epochs (default 1)")
    options.no_progress(q)
    q.set_defaults(func=cmd_train)

    q = ps.add_parser("eval", help="mAP@0.5, mAP@0.5:0.95, precision and recall on a split")
    _model_and_split_options(q, "data set folder or its dataset.yaml")
    q.add_argument("--conf", type=float, default=None,
                   help="operating confidence threshold (default the weights file's, else 0.25)")
    q.add_argument("--no-ignore", action="store_true",
                   help="count detections on the data set's ignore regions (visible buildings under the label rule) as false alarms")
    q.add_argument("--json", default=None, help="also write the metrics as JSON")
    options.no_progress(q)
    q.set_defaults(func=cmd_eval)

    q = ps.add_parser("calibrate", help="set the weights file's operating threshold for a private-region recall target")
    _model_and_split_options(q, "data set folder or its dataset.yaml (a held-out selection split, not the test split)")
    q.add_argument("--recall", type=float, default=0.95, help="private-region recall to reach (default 0.95)")
    q.add_argument("--out", default=None, help="weights file to write (default: rewrite --weights in place, atomically)")
    q.add_argument("--force", action="store_true",
                   help="write the file even when the target is not reached (at the lowest threshold, 0.01; exit 1)")
    options.no_progress(q)
    q.set_defaults(func=cmd_calibrate)

    q = ps.add_parser("sensing-table", help="measure the detector's detection probability and false-alarm rate on "
                                            "rendered frames (the camera-detector sensing model's table)")
    q.add_argument("--world", default="portland-gateway-50", help="world whose city is rendered (default portland-gateway-50)")
    q.add_argument("--frames", type=int, default=300, help="frames to render (default 300; modes round robin)")
    q.add_argument("--seed", type=int, default=0)
    q.add_argument("--weights", default=str(DEFAULT_WEIGHTS), help="weights file (default the shipped one)")
    q.add_argument("--out", default=None, help="table to write (default beside the weights: <stem>.sensing.json)")
    options.world_dirs(q)
    options.no_progress(q)
    q.set_defaults(func=cmd_sensing_table)

    q = ps.add_parser("detect", help="detect buildings in an image and draw the boxes")
    q.add_argument("image")
    q.add_argument("--weights", default=str(DEFAULT_WEIGHTS))
    q.add_argument("--conf", type=float, default=None, help="score threshold (default the weights file's operating one)")
    q.add_argument("-o", "--output", default=None, help="image to write (default IMAGE-NAME_boxes.png in the current directory)")
    q.set_defaults(func=cmd_detect)
