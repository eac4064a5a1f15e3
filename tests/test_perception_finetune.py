"""The user's path to their own frames: fine-tune the shipped detector on a labelled folder,
calibrate the operating threshold on a held-out selection split, evaluate on a test split.

The data set is drawn by the test (``_write_dataset``): 416 x 416 JPEG frames of a textured
ground (grass / soil / asphalt noise, a road, tree crowns) with rectangular "buildings" of the
four classes, told apart by form and size only (one roof colour distribution for every class,
as the rendered data): ``sparse`` a small gable roof (two shaded halves and a ridge),
``medium`` a longer gable split into two units, ``dense`` a large hipped block, ``commercial``
a large flat roof with plant boxes beside a striped car park. YOLO labels are written from the
drawn rectangles; a few under-sized houses go to ``ignore/`` (don't-care regions). The folder
and its ``dataset.yaml`` are laid out as perception/README.md "Fine-tuning on your own frames"
tells a user to lay out theirs, and the commands are the ones it documents, run through
``scmp_sim.cli.main`` (in-process: one torch import for the whole flow; the corrupt-file case
runs as a subprocess so that what the user would see on stderr is checked whole).

Sizes (assumption: chosen so the flow takes well under a minute on two shared cores): 10 train,
3 val (selection), 3 test frames; 2 epochs of batch 5 at one thread (4 optimiser steps).
"""

from __future__ import annotations

import json
import math
import os
import re
import subprocess
import sys
import time
from contextlib import redirect_stdout
from io import StringIO
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

from scmp_sim.cli import main

ROOT = Path(__file__).resolve().parents[1]
WEIGHTS = ROOT / "perception" / "weights" / "buildings.pt"
SIZE = 416                                       # px: the shipped model's input size
NAMES = ("sparse", "medium", "dense", "commercial")
SPLITS = {"train": 10, "val": 3, "test": 3}      # frames per split
TINY = {"train": 2, "val": 1, "test": 1}         # for the refusals (nothing trains)

#: Per class: box (w, h) range in px at 416 (assumption: house ~10-14 m at ~0.3 m/px, 40-60 m up).
CLASS_SIZE = {0: ((26, 40), (24, 34)), 1: ((48, 66), (28, 38)), 2: ((70, 100), (52, 76)), 3: ((84, 120), (60, 90))}
GROUND = ((70, 120, 80), (80, 105, 120), (105, 105, 105))        # BGR: grass, soil, asphalt-ish


def _roof_colour(rng: np.random.Generator) -> np.ndarray:
    """One roof colour distribution for every class (BGR): clay, slate, grey, tar, brown."""
    base = np.array([(60, 80, 160), (110, 95, 85), (150, 150, 150), (55, 55, 60), (50, 75, 110)][rng.integers(5)], float)
    return np.clip(base * rng.uniform(0.8, 1.2) + rng.normal(0, 8, 3), 0, 255)


def _shade(img, x0, y0, x1, y1, colour, gain) -> None:
    cv2.rectangle(img, (x0, y0), (x1 - 1, y1 - 1), tuple(float(c) for c in np.clip(colour * gain, 0, 255)), -1)


def _draw_building(img: np.ndarray, rng: np.random.Generator, cls: int, x0: int, y0: int, w: int, h: int) -> None:
    """Draw one building filling exactly [x0, x0 + w) x [y0, y0 + h) (px)."""
    x1, y1 = x0 + w, y0 + h
    c = _roof_colour(rng)
    sun = rng.uniform(0.65, 0.8)                 # the shaded slope's brightness relative to the lit one
    if cls in (0, 1):                            # gable: the ridge along the long side
        if w >= h:
            ym = y0 + h // 2
            _shade(img, x0, y0, x1, ym, c, 1.0)
            _shade(img, x0, ym, x1, y1, c, sun)
            cv2.line(img, (x0, ym), (x1 - 1, ym), tuple(float(v) for v in c * 0.5), 1)
        else:
            xm = x0 + w // 2
            _shade(img, x0, y0, xm, y1, c, 1.0)
            _shade(img, xm, y0, x1, y1, c, sun)
            cv2.line(img, (xm, y0), (xm, y1 - 1), tuple(float(v) for v in c * 0.5), 1)
        if cls == 1:                             # two units: a party wall across the ridge
            if w >= h:
                cv2.line(img, (x0 + w // 2, y0), (x0 + w // 2, y1 - 1), (40, 40, 40), 2)
            else:
                cv2.line(img, (x0, y0 + h // 2), (x1 - 1, y0 + h // 2), (40, 40, 40), 2)
    elif cls == 2:                               # hipped block: four shaded facets around a short ridge
        _shade(img, x0, y0, x1, y1, c, 0.85)
        i = min(w, h) // 2
        top = np.array([(x0, y0), (x1 - 1, y0), (x1 - 1 - i, y0 + i), (x0 + i, y0 + i)], np.int32)
        left = np.array([(x0, y0), (x0 + i, y0 + i), (x0 + i, y1 - 1 - i), (x0, y1 - 1)], np.int32)
        cv2.fillPoly(img, [top], tuple(float(v) for v in np.clip(c * 1.05, 0, 255)))
        cv2.fillPoly(img, [left], tuple(float(v) for v in c * sun))
        cv2.line(img, (x0 + i, y0 + h // 2), (x1 - 1 - i, y0 + h // 2), tuple(float(v) for v in c * 0.5), 1)
    else:                                        # flat roof, parapet rim, plant boxes
        _shade(img, x0, y0, x1, y1, c, 0.75)
        _shade(img, x0 + 3, y0 + 3, x1 - 3, y1 - 3, c, 1.0)
        for _ in range(int(rng.integers(2, 5))):
            bw, bh = int(rng.integers(6, 14)), int(rng.integers(6, 14))
            bx, by = int(rng.integers(x0 + 5, x1 - 5 - bw)), int(rng.integers(y0 + 5, y1 - 5 - bh))
            _shade(img, bx, by, bx + bw, by + bh, np.array([200.0, 200.0, 200.0]), rng.uniform(0.6, 1.0))


def _frame(rng: np.random.Generator, classes: list[int]) -> tuple[np.ndarray, list, list]:
    """(BGR image, labels [(cls, x0, y0, w, h)], ignore boxes [(x0, y0, w, h)]) in px."""
    ground = np.array(GROUND[rng.integers(len(GROUND))], float)
    noise = cv2.GaussianBlur(rng.normal(0, 1, (SIZE, SIZE)).astype(np.float32), (0, 0), 3) * 40
    img = np.clip(ground + noise[..., None] + rng.normal(0, 6, (SIZE, SIZE, 3)), 0, 255).astype(np.uint8)
    if rng.random() < 0.7:                       # a road across the frame
        y = int(rng.integers(40, SIZE - 40))
        cv2.rectangle(img, (0, y), (SIZE - 1, y + 14), (95, 95, 95), -1)
    taken: list[tuple[int, int, int, int]] = []

    def free(x0, y0, w, h, margin=8) -> bool:
        return all(x0 + w + margin <= a or a + c + margin <= x0 or y0 + h + margin <= b or b + d + margin <= y0
                   for a, b, c, d in taken)

    labels, ignores = [], []
    for cls in classes:
        (wl, wh), (hl, hh) = CLASS_SIZE[cls]
        for _ in range(200):                     # rejection sampling of a free place
            w, h = int(rng.integers(wl, wh + 1)), int(rng.integers(hl, hh + 1))
            if rng.random() < 0.5:
                w, h = h, w
            pad = 20 if cls == 3 else 2          # a car park beside a commercial building
            x0, y0 = int(rng.integers(2 + pad, SIZE - w - 2 - pad)), int(rng.integers(2 + pad, SIZE - h - 2 - pad))
            if free(x0 - pad, y0 - pad, w + 2 * pad, h + 2 * pad):
                break
        else:
            continue
        if cls == 3:
            cv2.rectangle(img, (x0 - pad, y0 - pad), (x0 + w + pad - 1, y0 + h + pad - 1), (80, 80, 82), -1)
            for x in range(x0 - pad + 4, x0 + w + pad - 4, 9):
                cv2.line(img, (x, y0 - pad + 2), (x, y0 - 6), (230, 230, 230), 1)
        taken.append((x0 - pad, y0 - pad, w + 2 * pad, h + 2 * pad))
        _draw_building(img, rng, cls, x0, y0, w, h)
        labels.append((cls, x0, y0, w, h))
    for _ in range(2):                           # under the label rule (< 400 px): don't-care regions
        w, h = int(rng.integers(10, 16)), int(rng.integers(10, 16))
        x0, y0 = int(rng.integers(4, SIZE - w - 4)), int(rng.integers(4, SIZE - h - 4))
        if free(x0, y0, w, h):
            taken.append((x0, y0, w, h))
            _draw_building(img, rng, 0, x0, y0, w, h)
            ignores.append((x0, y0, w, h))
    for _ in range(int(rng.integers(3, 8))):     # tree crowns (clutter, never labelled)
        r = int(rng.integers(5, 12))
        x, y = int(rng.integers(r, SIZE - r)), int(rng.integers(r, SIZE - r))
        if free(x - r, y - r, 2 * r, 2 * r, margin=2):
            cv2.circle(img, (x, y), r, (40, int(rng.integers(80, 110)), 45), -1)
    return img, labels, ignores


def _yolo_line(cls: int, x0: int, y0: int, w: int, h: int) -> str:
    return f"{cls} {(x0 + w / 2) / SIZE:.6f} {(y0 + h / 2) / SIZE:.6f} {w / SIZE:.6f} {h / SIZE:.6f}"


def _write_dataset(root: Path, seed: int = 0, names=NAMES, splits: dict | None = None) -> dict:
    """The user's folder: images/<split>/*.jpg, labels/<split>/*.txt, ignore/<split>/*.txt and a
    dataset.yaml as one writes it by hand. Returns boxes per split."""
    rng = np.random.default_rng(seed)
    counts = {}
    k = 0
    for split, n in (splits or SPLITS).items():
        for sub in ("images", "labels", "ignore"):
            (root / sub / split).mkdir(parents=True, exist_ok=True)
        counts[split] = 0
        for i in range(n):
            classes = [k % 4, (k + 1) % 4] + [int(c) for c in rng.integers(0, 3, int(rng.integers(2, 5)))]
            k += 1
            img, labels, ignores = _frame(rng, classes)
            stem = f"z3_{split}_{i:03d}"
            assert cv2.imwrite(str(root / "images" / split / f"{stem}.jpg"), img, [cv2.IMWRITE_JPEG_QUALITY, 90])
            (root / "labels" / split / f"{stem}.txt").write_text("".join(_yolo_line(*b) + "\n" for b in labels))
            if ignores:
                (root / "ignore" / split / f"{stem}.txt").write_text(
                    "".join(_yolo_line(0, *b) + "\n" for b in ignores))
            counts[split] += len(labels)
    (root / "dataset.yaml").write_text(
        "# my Z3 frames, labelled by hand\n"
        "path: .\n"
        "train: images/train\n"
        "val: images/val\n"
        "test: images/test\n"
        f"nc: {len(names)}\n"
        f"names: [{', '.join(names)}]\n")
    return counts


def _cli(*args: str) -> int:
    return main(["perception", *args, "--no-progress"])


@pytest.fixture(scope="module")
def finetuned(tmp_path_factory):
    """Train once for the module: (data folder, run folder, box counts, seconds, stdout)."""
    prev = torch.get_num_threads()
    base = tmp_path_factory.mktemp("finetune")
    data, run = base / "z3", base / "run"
    counts = _write_dataset(data)
    buf = StringIO()
    t0 = time.perf_counter()
    with redirect_stdout(buf):
        rc = _cli("train", str(data), "--init", str(WEIGHTS), "--out", str(run), "--epochs", "2",
                  "--batch", "5", "--lr", "1e-3", "--val-every", "1", "--threads", "1")
    seconds = time.perf_counter() - t0
    assert torch.get_num_threads() == prev                   # train restores the process's threads
    assert rc == 0, buf.getvalue()
    return data, run, counts, seconds, buf.getvalue()


@pytest.mark.numerics
def test_train_from_the_shipped_weights_writes_a_run(finetuned):
    from perception.weights import config_differences, load_weights

    _, run, _, seconds, out = finetuned
    assert "trained 2 epochs" in out, out
    assert re.search(r"best \S+best\.pt \(mAP@0\.5 [01]\.\d{3}\)$", out.strip()), out    # :.3f, not a float repr
    for name in ("best.pt", "last.pt", "results.csv"):
        assert (run / name).is_file(), name
    rows = (run / "results.csv").read_text().strip().splitlines()
    assert len(rows) == 3 and rows[0].startswith("epoch,")             # header + one row per epoch
    assert all(r.split(",")[8] != "" for r in rows[1:])              # val mAP@0.5 each epoch (--val-every 1)

    shipped = load_weights(WEIGHTS)
    for f in ("best.pt", "last.pt"):
        wf = load_weights(run / f, expected=shipped.config, train_state=True)   # the shipped architecture
        assert config_differences(wf.config, shipped.config) == []
        assert wf.config.img_size == shipped.config.img_size == SIZE
        assert wf.class_names == NAMES
        assert wf.metadata["init"] == str(WEIGHTS) and wf.metadata["train_images"] == SPLITS["train"]
    assert load_weights(run / "last.pt", train_state=True).train_state["epoch"] == 2    # resumable
    assert load_weights(run / "best.pt", train_state=True).train_state is None          # weights only

    # training happened: the deployed (EMA) weights moved away from the init ones
    tuned = load_weights(run / "last.pt").state_dict
    moved = [k for k, v in shipped.state_dict.items() if v.is_floating_point() and not torch.allclose(v, tuned[k])]
    assert len(moved) > len(shipped.state_dict) // 4, f"only {len(moved)} tensors changed"
    conv = next(k for k in shipped.state_dict if k.endswith("weight") and shipped.state_dict[k].dim() == 4)
    assert conv in moved
    assert seconds < 120, f"2 epochs on {SPLITS['train']} frames took {seconds:.0f} s"


#: What a fine-tune must show on these 16 frames is better boxes on frames it never saw, not a
#: given recall: the private recall that 4 optimiser steps reach on 3 selection frames hangs on
#: the last bits of torch's kernels. Measured on an AMD EPYC Zen 3 (AVX2) over training seeds 0-5
#: (a far larger change than a CPU's last bits; seed 0 is the test's: under ATEN_CPU_CAPABILITY=
#: default ONEDNN_MAX_CPU_ISA=SSE41 its numbers move by < 0.006 and its calibrated threshold from
#: 0.03 to 0.02): selection private recall at the lowest threshold 0.14-0.79 (seed 0: 3 of 14;
#: the fixed target 0.5 this test had needed the 8 of 14 measured where it was written); test
#: mAP@0.5 0.31-0.66 against the shipped file's 0.37 (the +0.1 gain once asserted: 3 of 6 seeds);
#: test mAP@0.5:0.95 0.23-0.33 against 0.10, the gain asserted here (>= MIN_MAP_GAIN, 0.05: under
#: half the least measured gain, 0.13).
MIN_MAP_GAIN = 0.05


@pytest.mark.numerics
def test_calibrate_on_the_selection_split_then_eval_on_test(finetuned, tmp_path, capsys):
    """Calibrate on the fine-tuned file writes the highest threshold that reaches a target it can
    reach (the private recall it has at the grid's lowest threshold, whatever that is on this
    CPU), refuses one it cannot (one line: the target, what it reaches; nothing written); eval
    on the test split uses the written threshold; and the fine-tune found better boxes on the
    test frames than the shipped file (mAP@0.5:0.95, MIN_MAP_GAIN)."""
    from perception.data import YoloDataset
    from perception.evaluate import choose_operating_conf
    from perception.weights import load_model, load_weights, operating_conf

    data, run, counts, _, _ = finetuned
    best = run / "best.pt"
    cal = tmp_path / "z3_buildings.pt"
    model, wf0 = load_model(best)
    full = choose_operating_conf(model, wf0.config, YoloDataset(data, "val", wf0.config.img_size), 1.0)
    reach = full.private_recall                     # at the lowest threshold unless 1.0 is reached higher
    assert reach > 0, full.curve                    # seed 0 here: 3 of 14
    if not full.met:
        rc = _cli("calibrate", str(data), "--weights", str(best), "--split", "val", "--recall", "1", "--out", str(cal))
        out = capsys.readouterr()
        assert rc == 1 and "NOT reached" in out.out and not cal.exists(), out
        assert out.err == (f"scmp-sim: error: private recall target 1 not reached: {reach:.3f} at the lowest threshold "
                           f"0.01; nothing written to {cal} (--force writes it anyway)\n"), out.err
    rc = _cli("calibrate", str(data), "--weights", str(best), "--split", "val", "--recall", repr(reach), "--out", str(cal))
    out = capsys.readouterr()
    assert rc == 0 and f"operating threshold written into {cal}" in out.err, out
    wf = load_weights(cal)
    op = wf.metadata["operating"]
    assert op["met"] is True and "NOT reached" not in out.out
    assert op["target_private_recall"] == reach and op["private_recall"] >= round(reach, 4)
    # the highest threshold of the grid (0.5 down to 0.01) at which the target is reached
    assert op["conf"] == max(c for c, pr, _ in full.curve if pr >= reach) and operating_conf(wf) == op["conf"]
    assert 0.01 <= op["conf"] <= 0.5
    assert op["split"] == "val" and op["images"] == SPLITS["val"] and op["nms_iou"] == 0.5
    assert wf.sha256 == load_weights(best).sha256        # calibrate changes the header, not the tensors
    assert "operating" not in load_weights(best).metadata      # --out: the input file is left alone

    js, js0 = tmp_path / "test_metrics.json", tmp_path / "shipped_metrics.json"
    rc = _cli("eval", str(data), "--weights", str(cal), "--split", "test", "--json", str(js))
    out = capsys.readouterr()
    assert rc == 0, out.err
    assert f"at conf {op['conf']:g}" in out.out          # eval uses the file's calibrated threshold
    assert f"{SPLITS['test']} images, {counts['test']} boxes" in out.out and "ignore regions" in out.out
    assert "mAP@0.5" in out.out and "mAP@0.5:0.95" in out.out
    for name in NAMES:
        assert f"  {name:<11} AP@0.5" in out.out
    r = json.loads(js.read_text())
    assert r["n_images"] == SPLITS["test"] and r["n_targets"] == counts["test"]
    assert r["conf"] == op["conf"]
    assert 0.0 <= r["map"] <= r["map50"] <= 1.0 and math.isfinite(r["precision"])
    assert r["private_targets"] > 0 and 0.0 <= r["private_recall"] <= 1.0

    # the shipped file on the same test frames: fine-tuning found better boxes on this domain
    assert _cli("eval", str(data), "--split", "test", "--json", str(js0)) == 0
    capsys.readouterr()
    r0 = json.loads(js0.read_text())
    assert r["map"] >= r0["map"] + MIN_MAP_GAIN, (r["map"], r0["map"])


def test_a_data_set_with_other_class_names_is_refused_for_fine_tuning(tmp_path, capsys):
    """The shipped file's classes are fixed (ids 0..3 = sparse, medium, dense, commercial): a
    dataset.yaml naming them in another order, or other names, is refused before training."""
    data = tmp_path / "z3"
    _write_dataset(data, names=("commercial", "dense", "medium", "sparse"), splits=TINY)
    run = tmp_path / "run"
    rc = _cli("train", str(data), "--init", str(WEIGHTS), "--out", str(run), "--epochs", "1", "--threads", "1")
    err = capsys.readouterr().err
    assert rc == 2 and len(err.strip().splitlines()) == 1, err
    assert "differ from the config's" in err and "commercial" in err
    assert not (run / "last.pt").exists()
    y = (data / "dataset.yaml").read_text().replace("names: [commercial, dense, medium, sparse]",
                                                    "names: [house, duplex, apartments, commercial]")
    (data / "dataset.yaml").write_text(y)
    rc = _cli("train", str(data), "--init", str(WEIGHTS), "--out", str(run), "--epochs", "1", "--threads", "1")
    err = capsys.readouterr().err
    assert rc == 2 and "house" in err and len(err.strip().splitlines()) == 1, err


def test_corrupt_init_weights_are_one_line(tmp_path):
    data = tmp_path / "z3"
    _write_dataset(data, splits=TINY)
    bad = tmp_path / "buildings_truncated.pt"
    bad.write_bytes(WEIGHTS.read_bytes()[:4096])         # a download cut short
    run = tmp_path / "run"
    r = subprocess.run([sys.executable, "-m", "scmp_sim", "perception", "train", str(data), "--init", str(bad),
                        "--out", str(run), "--epochs", "1", "--threads", "1", "--no-progress"],
                       capture_output=True, text=True, cwd=ROOT, timeout=300, env=dict(os.environ), check=False)
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in r.stderr, r.stderr
    assert str(bad) in lines[0] and "cannot initialise" in lines[0]
    assert not run.exists()                              # nothing written


def test_eval_and_calibrate_refuse_a_data_set_with_other_class_names(tmp_path, capsys):
    """Class ids are positions in the names list: a data set naming them in another order would
    be scored (and a threshold chosen) with every class read as another; refuse it, one line."""
    data = tmp_path / "z3"
    _write_dataset(data, names=("commercial", "dense", "medium", "sparse"), splits=TINY)
    for args in (["eval", str(data)], ["calibrate", str(data), "--out", str(tmp_path / "cal.pt")]):
        rc = _cli(*args)
        err = capsys.readouterr().err
        assert rc == 2 and len(err.strip().splitlines()) == 1 and "commercial" in err, (args, rc, err)
        assert "differ from" in err and str(WEIGHTS) in err, err
    assert not (tmp_path / "cal.pt").exists()


def test_evaluate_model_and_choose_operating_conf_refuse_other_class_names(tmp_path):
    """The same guard for Python callers: a data set naming its classes otherwise is refused
    before any prediction; one without names (no dataset.yaml) is taken to use the model's ids."""
    from perception.data import DatasetError, YoloDataset
    from perception.evaluate import choose_operating_conf, evaluate_model
    from perception.weights import load_model

    data = tmp_path / "z3"
    _write_dataset(data, names=("commercial", "dense", "medium", "sparse"), splits=TINY)
    model, wf = load_model(WEIGHTS)
    ds = YoloDataset(data, "val", wf.config.img_size)
    for call in (lambda: evaluate_model(model, wf.config, ds), lambda: choose_operating_conf(model, wf.config, ds)):
        with pytest.raises(DatasetError, match=r"data set classes \['commercial'.*differ from the weights'") as e:
            call()
        assert "\n" not in str(e.value)
    (data / "dataset.yaml").unlink()
    r = evaluate_model(model, wf.config, YoloDataset(data, "val", wf.config.img_size))
    assert r.n_images == TINY["val"]


def test_a_split_without_any_label_file_is_refused(tmp_path, capsys):
    """Labels put beside the images (images/train/x.txt, a common export) instead of under
    labels/train/ are not found: every frame would train as background. Refuse, one line."""
    data = tmp_path / "z3"
    _write_dataset(data, splits=TINY)
    for split in TINY:
        for f in (data / "labels" / split).glob("*.txt"):
            f.rename(data / "images" / split / f.name)
    run = tmp_path / "run"
    rc = _cli("train", str(data), "--init", str(WEIGHTS), "--out", str(run), "--epochs", "1", "--threads", "1")
    err = capsys.readouterr().err
    assert rc == 2 and len(err.strip().splitlines()) == 1 and "label" in err, (rc, err)
    assert str(data / "labels" / "train") in err and "beside its image" in err, err   # where, and the hint
    assert not (run / "last.pt").exists()


def test_label_files_partly_missing_or_empty_are_frames_without_buildings(tmp_path):
    """The refusal is for a split with no label file at all: an empty .txt, or some images
    without a file, are frames without buildings; with no .txt anywhere there is no hint."""
    from perception.data import DatasetError, YoloDataset

    data = tmp_path / "z3"
    _write_dataset(data, splits={"train": 3, "val": 1, "test": 1})
    labels = sorted((data / "labels" / "train").glob("*.txt"))
    labels[0].write_text("")
    labels[1].unlink()
    ds = YoloDataset(data, "train", SIZE)
    assert [len(a) for a in ds.labels][:2] == [0, 0] and len(ds.labels[2]) > 0
    labels[2].unlink()
    labels[0].unlink()
    with pytest.raises(DatasetError, match=r"none of its 3 images has a label file") as e:
        YoloDataset(data, "train", SIZE)
    assert "beside" not in str(e.value) and "\n" not in str(e.value)


def test_detect_writes_its_default_output_into_the_current_directory(tmp_path, monkeypatch, capsys):
    """Not beside the frame: there it would join the data set's split as an unlabelled image."""
    data = tmp_path / "z3"
    _write_dataset(data, splits=TINY)
    frame = next((data / "images" / "val").glob("*.jpg"))
    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)
    assert main(["perception", "detect", str(frame)]) == 0
    err = capsys.readouterr().err
    out = work / f"{frame.stem}_boxes.png"
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and f"{frame.stem}_boxes.png" in err
    assert sorted(p.name for p in frame.parent.iterdir()) == [frame.name]


def test_calibrate_does_not_write_a_missed_target_unless_forced(tmp_path, capsys):
    """A selection split no threshold can serve: one flat grey frame labelled with one house.
    The shipped file finds nothing there at 0.01 (measured: private recall 0), so the target is
    missed; nothing is written, one line says so; --force writes the file at 0.01, exit 1."""
    from perception.weights import load_weights

    data = tmp_path / "z3"
    _write_dataset(data, splits=TINY)
    frame = next((data / "images" / "val").glob("*.jpg"))
    assert cv2.imwrite(str(frame), np.full((SIZE, SIZE, 3), 114, np.uint8))
    (data / "labels" / "val" / f"{frame.stem}.txt").write_text(_yolo_line(0, 190, 190, 36, 30) + "\n")
    cal = tmp_path / "cal.pt"
    rc = _cli("calibrate", str(data), "--recall", "0.9", "--out", str(cal))
    out = capsys.readouterr()
    assert rc == 1 and "NOT reached" in out.out, out
    lines = out.err.strip().splitlines()
    assert len(lines) == 1 and "not reached: 0.000 at the lowest threshold 0.01" in lines[0], out.err
    assert "--force" in lines[0] and not cal.exists()
    rc = _cli("calibrate", str(data), "--recall", "0.9", "--out", str(cal), "--force")
    out = capsys.readouterr()
    assert rc == 1 and f"operating threshold written into {cal}" in out.err, out
    op = load_weights(cal).metadata["operating"]
    assert op["met"] is False and op["conf"] == 0.01 and op["private_recall"] == 0.0
