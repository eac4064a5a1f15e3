"""The plain-torch YOLO building detector (perception/): model shapes, loss, decode + NMS, the
evaluator on known cases, the data pipeline, weights files, training (loss goes down, resume) and
the Detector. A tiny synthetic data set (coloured rectangles of four kinds on a noisy background)
is drawn with OpenCV in a temporary folder; training runs at 96 px for a handful of steps."""

from __future__ import annotations

import csv
import math
import time
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

from perception.data import (Augment, DatasetError, YoloDataset, collate_fn, image_size, label_path, letterbox,
                             parse_simple_yaml, read_dataset_yaml, read_labels, resolve_dataset, unletterbox_boxes)
from perception.detector import Detection, Detector, benchmark
from perception.evaluate import evaluate, evaluate_model
from perception.loss import YoloLoss, bbox_iou
from perception.model import (ConfigError, DetectorConfig, anchor_fit, build_model, count_parameters,
                              kmeans_anchors, kmeans_wh)
from perception.nms import batched_nms, box_iou, decode, decode_predictions, nms
from perception.train import TrainError, train
from perception.weights import MAGIC, WeightsError, load_model, load_weights, save_weights, tensor_sha256

NAMES = ("sparse", "medium", "dense", "commercial")
#: torch's kernels: .ci/run runs these again as a plainer CPU computes (pyproject.toml).
pytestmark = pytest.mark.numerics
# per class: BGR colour and side range in pixels (at 96 px images)
KINDS = (((60, 60, 210), (6, 10)), ((60, 190, 60), (10, 16)), ((210, 90, 40), (16, 26)), ((40, 200, 230), (26, 40)))


def make_dataset(root: Path, n_train: int = 8, n_val: int = 4, size: int = 96, seed: int = 0) -> Path:
    rng = np.random.default_rng(seed)
    for split, n in (("train", n_train), ("val", n_val)):
        (root / "images" / split).mkdir(parents=True, exist_ok=True)
        (root / "labels" / split).mkdir(parents=True, exist_ok=True)
        for i in range(n):
            img = cv2.GaussianBlur(rng.normal(110, 18, (size, size, 3)).clip(0, 255).astype(np.uint8), (3, 3), 0)
            lines, placed = [], []
            for _ in range(int(rng.integers(2, 6))):
                c = int(rng.integers(0, 4))
                colour, (lo, hi) = KINDS[c]
                for _try in range(20):
                    w, h = (int(v) for v in rng.integers(lo, hi + 1, 2))
                    x, y = int(rng.integers(0, size - w)), int(rng.integers(0, size - h))
                    if all(x + w < a or a + aw < x or y + h < b or b + bh < y for a, b, aw, bh in placed):
                        break
                else:
                    continue
                placed.append((x, y, w, h))
                cv2.rectangle(img, (x, y), (x + w - 1, y + h - 1), colour, -1)
                lines.append(f"{c} {(x + w / 2) / size:.6f} {(y + h / 2) / size:.6f} {w / size:.6f} {h / size:.6f}")
            cv2.imwrite(str(root / "images" / split / f"{i:03d}.png"), img)
            (root / "labels" / split / f"{i:03d}.txt").write_text("\n".join(lines) + "\n")
    (root / "dataset.yaml").write_text("# synthetic\npath: .\ntrain: images/train\nval: images/val\n"
                                       "names:\n  0: sparse\n  1: medium\n  2: dense\n  3: commercial\n")
    return root


@pytest.fixture(scope="module")
def data(tmp_path_factory) -> Path:
    return make_dataset(tmp_path_factory.mktemp("synthetic"))


@pytest.fixture(scope="module")
def small_config(data) -> DetectorConfig:
    anchors = kmeans_anchors(data, k=9, img_size=96)
    return DetectorConfig(img_size=96, width=0.5).with_anchors(anchors)


@pytest.fixture(autouse=True)
def one_thread():
    prev = torch.get_num_threads()
    torch.set_num_threads(1)        # predictable on a shared 2-core machine
    yield
    torch.set_num_threads(prev)


# ---------------------------------------------------------------------------------------------
# config and model

def test_config_json_round_trip_and_validation():
    c = DetectorConfig()
    assert DetectorConfig.from_json(c.to_json()) == c
    assert c.num_classes == 4 and c.num_outputs == 9 and c.num_anchors == 3
    two = DetectorConfig(strides=(16, 32), neck="pan", act="silu", width=0.75)
    assert DetectorConfig.from_json(two.to_json()) == two and len(two.anchors) == 2
    for bad in ({"strides": [8, 16]}, {"img_size": 100}, {"act": "relu6"}, {"neck": "bifpn"}, {"names": []},
                {"anchors": [[[10, 10]]] * 2}, {"width": 0}, {"colour": 1}, {"names": ["a", "a"]}):
        with pytest.raises(ConfigError):
            DetectorConfig.from_dict({**c.to_dict(), **bad})
    with pytest.raises(ConfigError):
        DetectorConfig.from_json("{not json")


def test_model_output_shapes_and_size():
    torch.manual_seed(0)
    c = DetectorConfig()
    m = build_model(c).eval()
    n = count_parameters(m)
    print(f"\ndefault detector: {n} parameters")
    assert 300_000 <= n <= 1_000_000
    x = torch.rand(2, 3, 416, 416)
    out = m(x)
    assert [tuple(o.shape) for o in out] == [(2, 3, 52, 52, 9), (2, 3, 26, 26, 9), (2, 3, 13, 13, 9)]
    # BatchNorm folding keeps the outputs
    with torch.no_grad():
        ref = [o.clone() for o in m(x)]
        m.fuse()
        for a, b in zip(ref, m(x)):
            assert torch.allclose(a, b, atol=1e-4, rtol=1e-4)
    # other input sizes (multiples of 32) and the two-scale / PAN variants
    two = build_model(DetectorConfig(strides=(16, 32), neck="pan")).eval()
    assert [tuple(o.shape) for o in two(torch.rand(1, 3, 320, 320))] == [(1, 3, 20, 20, 9), (1, 3, 10, 10, 9)]
    five = build_model(DetectorConfig(names=("a", "b", "c", "d", "e"), width=0.5)).eval()
    assert five(torch.rand(1, 3, 128, 128))[0].shape == (1, 3, 16, 16, 10)


def test_kmeans_anchors(data):
    rng = np.random.default_rng(1)
    centres = np.array([[10, 10], [30, 20], [80, 90]])
    wh = np.concatenate([c * rng.uniform(0.95, 1.05, (50, 2)) for c in centres])
    a = kmeans_wh(wh, k=3)
    assert np.allclose(a, centres, rtol=0.06)
    anchors = kmeans_anchors(data, k=9, img_size=96)
    assert len(anchors) == 9 and all(w > 0 and h > 0 for w, h in anchors)
    assert [w * h for w, h in anchors] == sorted(w * h for w, h in anchors)
    cfg = DetectorConfig(img_size=96).with_anchors(anchors)
    from perception.data import label_box_sizes
    sizes = label_box_sizes(data, "train", 96)
    assert anchor_fit(cfg, sizes) == 1.0 and len(sizes) > 10


# ---------------------------------------------------------------------------------------------
# loss

def test_ciou_and_giou():
    a = torch.tensor([[50.0, 50.0, 20.0, 20.0]])
    assert torch.allclose(bbox_iou(a, a, "ciou"), torch.ones(1), atol=1e-5)
    b = torch.tensor([[60.0, 50.0, 20.0, 20.0]])                 # half overlap: IoU 1/3
    assert torch.allclose(bbox_iou(a, b, "iou"), torch.tensor([1 / 3]), atol=1e-5)
    far = torch.tensor([[150.0, 50.0, 20.0, 20.0]])
    assert bbox_iou(a, far, "giou").item() < 0 and bbox_iou(a, far, "ciou").item() < 0


def test_target_assignment():
    c = DetectorConfig(img_size=128)
    loss = YoloLoss(c)
    outs = [torch.zeros(1, 3, 128 // s, 128 // s, 9) for s in c.strides]
    # a 20 x 18 box centred at (37.0, 45.0) px: near-cell neighbours left (x frac .625 -> right) etc.
    t = torch.tensor([[0, 2, 37.0, 45.0, 20.0, 18.0]])
    per_scale = loss.build_targets(outs, t)
    (b, a, gy, gx), box, anc, cls = per_scale[0]                   # stride 8: gx 4.625, gy 5.625
    assert len(b) > 0 and (cls == 2).all()
    cells = set(zip(gx.tolist(), gy.tolist()))
    assert cells == {(4, 5), (5, 5), (4, 6)}                       # centre + nearest x + nearest y neighbour
    assert ((box[:, :2] > -0.5) & (box[:, :2] < 1.5)).all()
    # a huge box far beyond every anchor's 4x range still gets its best anchor
    big = torch.tensor([[0, 1, 64.0, 64.0, 127.0, 20.0]])
    assert sum(len(s[0][0]) for s in loss.build_targets(outs, big)) > 0
    total, parts = loss(outs, t)
    assert torch.isfinite(total) and set(parts) == {"box", "obj", "cls"}
    empty, parts = loss(outs, torch.zeros(0, 6))
    assert torch.isfinite(empty) and parts["box"] == 0


def test_ignore_regions_leave_objectness_alone():
    """A prediction lying on an ignore region (class -1 row) gets no objectness gradient; the
    same prediction elsewhere, and every other cell, is pushed towards background as before."""
    c = DetectorConfig(img_size=128)
    loss = YoloLoss(c)
    outs = [torch.zeros(1, 3, 128 // s, 128 // s, 9, requires_grad=True) for s in c.strides]
    # at zero logits a stride-8 prediction of anchor 0 is the anchor's box at its cell centre + 0.5
    from perception.model import anchor_tensor
    aw, ah = anchor_tensor(c)[0, 0].tolist()
    gx, gy = 10, 6
    cx, cy = (gx + 0.5) * 8, (gy + 0.5) * 8
    ign = torch.tensor([[0, -1, cx, cy, float(aw), float(ah)]])
    real = torch.tensor([[0, 1, 100.0, 100.0, 30.0, 30.0]])
    total, _ = loss(outs, torch.cat([real, ign]))
    total.backward()
    g = outs[0].grad[0, :, :, :, 4]
    assert g[0, gy, gx] == 0                       # the prediction on the ignore region
    assert g[0, gy, gx + 4] != 0 and g[0, 2, 2] != 0          # the rest still learn background
    # without the ignore row: the same cell is a negative like any other
    outs2 = [o.detach().clone().requires_grad_(True) for o in outs]
    loss(outs2, real)[0].backward()
    assert outs2[0].grad[0, 0, gy, gx, 4] != 0
    # ignore rows never become positives (no box or class loss from them)
    only_ign, parts = loss([o.detach() for o in outs], ign)
    assert parts["box"] == 0 and parts["cls"] == 0 and torch.isfinite(only_ign)


def test_loss_goes_down_on_a_batch(data, small_config):
    torch.manual_seed(0)
    ds = YoloDataset(data, "train", 96)
    imgs, targets, _ = collate_fn([ds[i] for i in range(8)])
    x = imgs.float() / 255
    model = build_model(small_config)
    crit = YoloLoss(small_config)
    opt = torch.optim.AdamW(model.parameters(), lr=3e-3)
    losses = []
    for _ in range(25):
        loss, _ = crit(model(x), targets)
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(loss.item())
    assert losses[-1] < 0.75 * losses[0], losses


# ---------------------------------------------------------------------------------------------
# NMS and decoding

def test_nms_per_class():
    boxes = torch.tensor([[0, 0, 10, 10], [1, 1, 11, 11], [50, 50, 60, 60], [0, 0, 10, 10.0]])
    scores = torch.tensor([0.9, 0.8, 0.7, 0.6])
    assert box_iou(boxes[:1], boxes[1:2]).item() == pytest.approx(81 / 119)
    assert nms(boxes, scores, 0.5).tolist() == [0, 2]              # 1 and 3 overlap 0 (same class)
    assert nms(boxes, scores, 0.9).tolist() == [0, 1, 2]           # 3 duplicates 0 exactly
    classes = torch.tensor([0, 0, 0, 1])
    assert sorted(batched_nms(boxes, scores, classes, 0.5).tolist()) == [0, 2, 3]   # other class kept
    classes = torch.tensor([0, 1, 0, 1])
    assert sorted(batched_nms(boxes, scores, classes, 0.5).tolist()) == [0, 1, 2]   # 3 suppressed by 1
    assert nms(torch.zeros(0, 4), torch.zeros(0), 0.5).numel() == 0
    # order: by decreasing score, whatever the input order
    perm = torch.tensor([2, 0, 3, 1])
    assert perm[nms(boxes[perm], scores[perm], 0.5)].tolist() == [0, 2]


def _logit(p: float) -> float:
    return math.log(p / (1 - p))


def test_decode_hand_made_outputs():
    c = DetectorConfig(img_size=128)
    outs = [torch.full((1, 3, 128 // s, 128 // s, 9), -12.0) for s in c.strides]
    # stride 16, anchor 1 (60 x 62), cell (gx 3, gy 2): sigmoid(t) = 0.5 -> centre offset 0.5, size 1x anchor
    outs[1][0, 1, 2, 3, :4] = 0.0
    outs[1][0, 1, 2, 3, 4] = _logit(0.9)
    outs[1][0, 1, 2, 3, 5 + 2] = _logit(0.8)                       # class 2
    # the neighbouring cell predicts nearly the same box, same class, lower score: suppressed
    outs[1][0, 1, 2, 4, :4] = torch.tensor([_logit(0.25), 0.0, 0.0, 0.0])   # centre offset 0 -> x 64 (vs 56)
    outs[1][0, 1, 2, 4, 4] = _logit(0.7)
    outs[1][0, 1, 2, 4, 5 + 2] = _logit(0.8)
    # the same box with another class: kept (class-aware NMS)
    outs[1][0, 2, 2, 3, :4] = torch.tensor([0.0, 0.0, _logit(0.5 * math.sqrt(60 / 88)), _logit(0.5 * math.sqrt(62 / 80))])
    outs[1][0, 2, 2, 3, 4] = _logit(0.6)
    outs[1][0, 2, 2, 3, 5 + 0] = _logit(0.9)
    pred = decode_predictions(outs, c)
    assert pred.shape == (1, 3 * (16 * 16 + 8 * 8 + 4 * 4), 9)
    det = decode(outs, c, conf_thres=0.25, iou_thres=0.5)
    assert len(det) == 1
    d = det[0]
    assert d.shape == (2, 6)
    assert torch.allclose(d[0, :4], torch.tensor([56 - 30, 40 - 31, 56 + 30, 40 + 31.0]), atol=1e-3)
    assert d[0, 4].item() == pytest.approx(0.9 * 0.8, abs=1e-4) and d[0, 5].item() == 2
    assert torch.allclose(d[1, :4], d[0, :4], atol=1e-3) and d[1, 5].item() == 0
    assert d[1, 4].item() == pytest.approx(0.6 * 0.9, abs=1e-4)
    assert len(decode(outs, c, conf_thres=0.6)[0]) == 1          # threshold on score = obj x cls
    assert len(decode(outs, c, max_det=1)[0]) == 1
    assert decode([o[:0] for o in outs], c) == []                  # empty batch
    none = decode([torch.full_like(o, -12.0) for o in outs], c)
    assert none[0].shape == (0, 6)


def test_decode_matches_the_dense_decoding():
    """decode() decodes only entries past the objectness threshold; the result must be what
    thresholding + NMS of the full decode_predictions() table gives."""
    c = DetectorConfig(img_size=128)
    g = torch.Generator().manual_seed(0)
    outs = [torch.randn(2, 3, 128 // s, 128 // s, 9, generator=g) * 2 for s in c.strides]
    fast = decode(outs, c, conf_thres=0.3, iou_thres=0.45)
    pred = decode_predictions(outs, c)
    for b, got in enumerate(fast):
        p = pred[b]
        conf, cls = p[:, 5:].max(1)
        score = p[:, 4] * conf
        ok = (p[:, 4] > 0.3) & (score > 0.3)
        xy, wh = p[ok, :2], p[ok, 2:4]
        boxes = torch.cat((xy - wh / 2, xy + wh / 2), 1)
        keep = batched_nms(boxes, score[ok], cls[ok], 0.45)[:300]
        want = torch.cat((boxes[keep], score[ok][keep, None], cls[ok][keep, None].float()), 1)
        assert len(got) > 5 and got.shape == want.shape
        assert torch.allclose(got, want, atol=1e-4)


# ---------------------------------------------------------------------------------------------
# evaluation

def test_evaluator_known_cases():
    gt = [np.array([[0, 10, 10, 110, 110.0]])]
    perfect = evaluate([np.array([[10, 10, 110, 110, 0.9, 0]])], gt, NAMES)
    assert perfect.map50 == pytest.approx(1.0) and perfect.map == pytest.approx(1.0)
    assert perfect.precision == 1.0 and perfect.recall == 1.0
    assert math.isnan(perfect.ap50["medium"])                      # no ground truth of that class
    # shifted by 20 px: IoU 80 / 120 = 2/3 -> passes the thresholds 0.50 .. 0.65: 4 of 10
    shifted = evaluate([np.array([[30, 10, 130, 110, 0.9, 0]])], gt, NAMES)
    assert shifted.map50 == pytest.approx(1.0) and shifted.map == pytest.approx(0.4)
    # wrong class: a miss and a false positive
    wrong = evaluate([np.array([[10, 10, 110, 110, 0.9, 1]])], gt, NAMES)
    assert wrong.map50 == 0.0 and wrong.recall == 0.0 and wrong.precision == 0.0
    # one of two objects missed: recall 1/2, COCO's 101-point AP 51/101
    gt2 = [np.array([[0, 10, 10, 110, 110.0], [0, 200, 200, 240, 260]])]
    missed = evaluate([np.array([[10, 10, 110, 110, 0.9, 0]])], gt2, NAMES)
    assert missed.recall == 0.5 and missed.precision == 1.0
    assert missed.map50 == pytest.approx(51 / 101, abs=1e-6)
    # a low-scoring extra box: no effect on AP (ranked last), counted as FP only above conf
    extra = [np.array([[10, 10, 110, 110, 0.9, 0], [300, 300, 320, 320, 0.1, 0]])]
    e = evaluate(extra, gt, NAMES, conf=0.25)
    assert e.map50 == pytest.approx(1.0) and e.precision == 1.0
    assert evaluate(extra, gt, NAMES, conf=0.05).precision == 0.5
    # two images, one empty; nothing detected at all
    two = evaluate([np.zeros((0, 6)), np.array([[10, 10, 110, 110, 0.9, 0]])],
                   [np.zeros((0, 5)), gt[0]], NAMES)
    assert two.map50 == pytest.approx(1.0) and two.n_images == 2
    nothing = evaluate([np.zeros((0, 6))], gt, NAMES)
    assert nothing.map50 == 0.0 and nothing.recall == 0.0
    assert "mAP@0.5" in perfect.summary() and perfect.to_dict()["ap50"]["medium"] is None


def test_evaluator_ignore_regions():
    """A detection inside an ignore region counts neither way (any class); one mostly outside
    is still a false alarm; recall and true hits are unchanged."""
    gt = [np.array([[0, 10, 10, 110, 110.0]])]
    ign = [np.array([[200, 200, 230, 230.0]])]
    dets = [np.array([[10, 10, 110, 110, 0.5, 0], [201, 199, 231, 229, 0.9, 2]])]   # on the ignore box, another class
    plain = evaluate(dets, gt, NAMES, conf=0.25)
    assert plain.precision == 0.5 and plain.map50 < 1.0                            # the FP ranks first
    with_ign = evaluate(dets, gt, NAMES, conf=0.25, ignore=ign)
    assert with_ign.precision == 1.0 and with_ign.recall == 1.0
    assert with_ign.map50 == pytest.approx(1.0) and with_ign.per_class["dense"]["fp"] == 0
    # (k, 5) rows with a class column are accepted too
    assert evaluate(dets, gt, NAMES, ignore=[np.array([[3, 200, 200, 230, 230.0]])]).precision == 1.0
    # mostly outside the region (intersection over the detection 0.3): still a false alarm
    off = [np.array([[10, 10, 110, 110, 0.5, 0], [221, 200, 251, 230, 0.9, 0]])]
    r = evaluate(off, gt, NAMES, conf=0.25, ignore=ign)
    assert r.precision == 0.5 and r.map50 < 1.0
    # an ignore region is never a target: a detection matching a real box still counts as a hit
    both = evaluate([np.array([[10, 10, 110, 110, 0.9, 0]])], gt, NAMES, ignore=[np.array([[10, 10, 110, 110.0]])])
    assert both.recall == 1.0 and both.map50 == pytest.approx(1.0)
    with pytest.raises(ValueError, match="ignore"):
        evaluate(dets, gt, NAMES, ignore=[np.zeros((1, 3))])


def test_private_recall_known_cases():
    from perception.evaluate import private_recall
    gt = [np.array([[0, 0, 0, 10, 10.0], [1, 20, 20, 30, 30], [2, 40, 40, 50, 50], [3, 60, 60, 70, 70]])]
    dets = [np.array([[0, 0, 10, 10, 0.9, 0],       # sparse as sparse
                      [20, 20, 30, 30, 0.8, 0],     # medium found as sparse: private, wrong density
                      [40, 40, 50, 50, 0.1, 2],     # dense below the operating threshold
                      [60, 60, 70, 70, 0.9, 1]])]   # commercial (not private) called medium: no effect
    any_, own, n = private_recall(dets, gt, NAMES, conf=0.25)
    assert n == 3 and any_ == pytest.approx(2 / 3) and own == pytest.approx(1 / 3)
    assert private_recall(dets, gt, NAMES, conf=0.05)[:2] == (pytest.approx(1.0), pytest.approx(2 / 3))
    # one detection finds one box only; a commercial detection finds no private box
    two = [np.array([[0, 0, 0, 10, 10.0], [0, 1, 1, 11, 11]])]
    assert private_recall([np.array([[0, 0, 10, 10, 0.9, 0]])], two, NAMES)[0] == 0.5
    assert private_recall([np.array([[0, 0, 10, 10, 0.9, 3]])], two, NAMES)[0] == 0.0
    r = evaluate(dets, gt, NAMES)
    assert r.private_targets == 3 and r.private_recall == pytest.approx(2 / 3)
    assert "private regions" in r.summary()


def test_confusion_matrix_known_cases():
    from perception.evaluate import confusion_matrix, confusion_text
    gt = [np.array([[0, 0, 0, 10, 10.0], [1, 20, 20, 30, 30], [2, 40, 40, 50, 50], [3, 60, 60, 70, 70]])]
    dets = [np.array([[0, 0, 10, 10, 0.9, 0],       # sparse as sparse
                      [20, 20, 30, 30, 0.8, 0],     # medium found as sparse
                      [40, 40, 50, 50, 0.1, 2],     # dense below the threshold: missed
                      [60, 60, 70, 70, 0.9, 1],     # commercial called medium
                      [90, 90, 99, 99, 0.9, 3],     # a commercial box on background
                      [200, 200, 210, 210, 0.9, 0]])]   # inside an ignore region: not counted
    ign = [np.array([[195, 195, 215, 215.0]])]
    m = confusion_matrix(dets, gt, 4, conf=0.25, ignore=ign)
    want = np.zeros((5, 5), int)
    want[0, 0] = want[1, 0] = want[2, 4] = want[3, 1] = want[4, 3] = 1
    assert (m == want).all()
    # every box lands in exactly one cell of its row; the conf threshold moves the dense box
    assert m[:4].sum() == 4 and confusion_matrix(dets, gt, 4, conf=0.05, ignore=ign)[2, 2] == 1
    r = evaluate(dets, gt, NAMES, ignore=ign)
    assert (np.array(r.confusion) == want).all()
    txt = confusion_text(m, NAMES)
    assert txt.splitlines()[0].split()[-1] == "missed" and txt.splitlines()[-1].startswith("background")


# ---------------------------------------------------------------------------------------------
# data

def test_yaml_parsing(tmp_path):
    text = ("path: .  # root\ntrain: images/train\nval: [images/val]\nnc: 2\n"
            "names:\n  - 'house'\n  - shop # comment\n")
    d = parse_simple_yaml(text)
    assert d == {"path": ".", "train": "images/train", "val": ["images/val"], "nc": 2, "names": ["house", "shop"]}
    (tmp_path / "d.yaml").write_text(text)
    assert read_dataset_yaml(tmp_path / "d.yaml") == d             # PyYAML, where installed, agrees
    assert parse_simple_yaml("names:\n  0: a\n  1: b\n")["names"] == {0: "a", 1: "b"}
    with pytest.raises(DatasetError):
        parse_simple_yaml("  indented: first\n")


def test_dataset_layout_and_labels(data, tmp_path):
    spec = resolve_dataset(data)
    assert spec.names == NAMES and set(spec.splits) == {"train", "val"}
    assert resolve_dataset(data / "dataset.yaml").splits == spec.splits
    img = data / "images" / "train" / "000.png"
    assert label_path(img) == data / "labels" / "train" / "000.txt"
    assert image_size(img) == (96, 96)
    jpg = tmp_path / "x.jpg"
    cv2.imwrite(str(jpg), np.zeros((37, 53, 3), np.uint8))
    assert image_size(jpg) == (53, 37)
    bad = tmp_path / "bad.txt"
    bad.write_text("0 0.5 0.5 0.1 0.1\n7 0.5 0.5 0.1 0.1\n")
    with pytest.raises(DatasetError, match=r"bad.txt:2: class 7"):
        read_labels(bad, 4)
    bad.write_text("0 0.5 0.5 0.1\n")
    with pytest.raises(DatasetError, match="bad.txt:1"):
        read_labels(bad, 4)
    bad.write_text("1 0.1 0.1 0.3 0.1 0.3 0.4\n")                   # a segment -> its box
    assert np.allclose(read_labels(bad, 4), [[1, 0.2, 0.25, 0.2, 0.3]])
    assert read_labels(tmp_path / "missing.txt").shape == (0, 5)
    with pytest.raises(DatasetError, match="no such data set"):
        resolve_dataset(tmp_path / "nowhere")
    with pytest.raises(DatasetError, match="no split"):
        YoloDataset(data, "test", 96)


def test_dataset_reads_ignore_regions(data, tmp_path):
    """ignore/<split>/x.txt rows arrive as class -1 targets (through the augmentation too);
    evaluate_model drops them from the targets and uses them as ignore regions."""
    import shutil
    d = tmp_path / "d"
    shutil.copytree(data, d)
    (d / "ignore" / "val").mkdir(parents=True)
    files = sorted((d / "images" / "val").glob("*.png"))
    (d / "ignore" / "val" / (files[0].stem + ".txt")).write_text("2 0.2 0.2 0.1 0.1\n")
    ds = YoloDataset(d, "val", 96)
    assert ds.ignores is not None and len(ds.ignores[0]) == 1 and all(len(a) == 0 for a in ds.ignores[1:])
    _, t, _ = ds[0]
    assert (t[:, 0] == -1).sum() == 1 and torch.allclose(t[t[:, 0] == -1, 1:], torch.tensor([[19.2, 19.2, 9.6, 9.6]]))
    assert len(t) == len(YoloDataset(data, "val", 96)[0][1]) + 1
    assert not (YoloDataset(d, "val", 96, ignore_regions=False)[0][1][:, 0] < 0).any()
    aug = YoloDataset(d, "val", 96, augment=True, aug=Augment(scale=0.0, translate=0.0, hflip=1.0))
    ta = aug[0][1]
    assert torch.allclose(ta[ta[:, 0] == -1, 1:], torch.tensor([[96 - 19.2, 19.2, 9.6, 9.6]]), atol=1e-4)
    from perception.evaluate import predict_dataset
    model = build_model(DetectorConfig(img_size=96))
    dets, tgts, igns = predict_dataset(model, model.config, ds, return_ignore=True)
    assert all((t[:, 0] >= 0).all() for t in tgts) and igns[0].shape == (1, 4) and igns[1].shape == (0, 4)
    assert np.allclose(igns[0], [[14.4, 14.4, 24.0, 24.0]])


def test_letterbox_round_trip():
    img = np.zeros((150, 300, 3), np.uint8)
    out, r, pad = letterbox(img, 96)
    assert out.shape == (96, 96, 3) and r == pytest.approx(0.32) and pad == (0, 24)
    boxes = np.array([[30.0, 15.0, 120.0, 90.0]])
    lb = boxes * r + np.array([pad[0], pad[1], pad[0], pad[1]])
    assert np.allclose(unletterbox_boxes(lb, r, pad, (150, 300)), boxes, atol=1e-4)


def test_augmentation_keeps_boxes_on_their_objects(data):
    aug = Augment(scale=0.3, translate=0.15, hsv_h=0, hsv_s=0, hsv_v=0, hflip=0.5, vflip=0.5, rot90=0.5)
    ds = YoloDataset(data, "train", 96, augment=True, aug=aug, seed=3)
    checked = 0
    for epoch in range(3):
        ds.set_epoch(epoch)
        for i in range(len(ds)):
            img, t, _ = ds[i]
            a, b = ds[i][0], ds[i][1]
            assert torch.equal(a, img) and torch.equal(b, t)       # deterministic per (seed, epoch, item)
            rgb = img.permute(1, 2, 0).numpy()
            for c, cx, cy, w, h in t.tolist():
                if min(w, h) < 4:
                    continue
                px = rgb[int(cy), int(cx)][::-1].astype(int)           # back to BGR
                assert np.abs(px - np.array(KINDS[int(c)][0])).max() < 60, (epoch, i, c, px)
                checked += 1
    assert checked > 20
    ds.set_epoch(0)
    assert not torch.equal(ds[0][0], YoloDataset(data, "train", 96, augment=True, aug=aug, seed=4)[0][0])


# ---------------------------------------------------------------------------------------------
# weights files

def test_weights_round_trip(tmp_path, small_config):
    torch.manual_seed(0)
    model = build_model(small_config).eval()
    p = save_weights(tmp_path / "w.pt", model, small_config, {"epoch": 3, "note": "test", "t": torch.__version__})
    wf = load_weights(p, expected=small_config)
    assert wf.config == small_config and wf.class_names == NAMES
    assert wf.metadata == {"epoch": 3, "note": "test", "t": str(torch.__version__)}
    assert wf.sha256 == tensor_sha256(model.state_dict())
    loaded, _ = load_model(p)
    x = torch.rand(2, 3, 96, 96)
    with torch.no_grad():
        for a, b in zip(model(x), loaded(x)):
            assert torch.equal(a, b)
    with pytest.raises(ValueError):
        save_weights(tmp_path / "f.pt", build_model(small_config).fuse(), small_config)


def _expect_one_line(path, match):
    with pytest.raises(WeightsError) as e:
        load_weights(path)
    msg = str(e.value)
    assert "\n" not in msg and str(path) in msg and len(msg) < 400, msg
    assert match in msg, msg
    ctx = e.value.__context__
    assert e.value.__cause__ is None and (ctx is None or e.value.__suppress_context__)   # no torch traceback
    return msg


def test_bad_weights_files(tmp_path, small_config):
    model = build_model(small_config)
    good = save_weights(tmp_path / "good.pt", model, small_config)
    raw = good.read_bytes()
    (tmp_path / "truncated.pt").write_bytes(raw[: len(raw) // 2])
    _expect_one_line(tmp_path / "truncated.pt", "not a readable weights file")
    # flip bytes inside a tensor's data: the zip still reads, the checksum does not match
    sd_bytes = model.state_dict()["stage32.0.conv.weight"].numpy().tobytes()
    at = raw.find(sd_bytes[:64])
    assert at > 0
    corrupt = bytearray(raw)
    for k in range(at + 100, at + 140):
        corrupt[k] ^= 0xFF
    (tmp_path / "corrupt.pt").write_bytes(bytes(corrupt))
    msg = _expect_one_line(tmp_path / "corrupt.pt", "")
    assert "checksum" in msg or "not a readable" in msg
    (tmp_path / "text.pt").write_text("hello, not weights\n")
    _expect_one_line(tmp_path / "text.pt", "not a readable weights file")
    torch.save(model.state_dict(), tmp_path / "plain.pt")          # a bare state_dict
    _expect_one_line(tmp_path / "plain.pt", "not a detector weights file")
    _expect_one_line(tmp_path / "missing.pt", "no such file")
    obj = torch.load(good, weights_only=True)
    obj["format_version"] = 99
    torch.save(obj, tmp_path / "future.pt")
    _expect_one_line(tmp_path / "future.pt", "format version 99")
    # wrong architecture: tensors of a wider model under this config (checksum made consistent)
    wide = build_model(replace(small_config, width=1.0)).state_dict()
    obj = torch.load(good, weights_only=True)
    obj["state_dict"], obj["header"]["sha256"] = wide, tensor_sha256(wide)
    torch.save(obj, tmp_path / "arch.pt")
    _expect_one_line(tmp_path / "arch.pt", "do not fit the architecture")
    obj = torch.load(good, weights_only=True)
    obj["header"]["config"] = obj["header"]["config"].replace('"neck": "fpn"', '"neck": "unet"')
    torch.save(obj, tmp_path / "badcfg.pt")
    _expect_one_line(tmp_path / "badcfg.pt", "bad config")
    # a pickle with arbitrary objects is refused by weights_only loading, not executed
    torch.save({"magic": MAGIC, "x": Path("/")}, tmp_path / "pickle.pt")
    _expect_one_line(tmp_path / "pickle.pt", "not a readable weights file")
    # a good file of another architecture than the expected one
    with pytest.raises(WeightsError, match="wrong architecture: width"):
        load_weights(good, expected=replace(small_config, width=1.0))


# ---------------------------------------------------------------------------------------------
# training

def test_train_smoke_and_outputs(data, small_config, tmp_path):
    t0 = time.perf_counter()
    res = train(data, tmp_path / "run", epochs=6, batch=4, config=small_config, lr=3e-3, seed=0,
                progress=False, threads=1, warmup_epochs=0.5)
    dt = time.perf_counter() - t0
    print(f"\ntrain smoke: 6 epochs x 2 batches of 4 at 96 px in {dt:.1f} s ({res.images_per_s:.1f} images/s)")
    assert res.epochs == 6 and res.start_epoch == 0 and len(res.history) == 6
    losses = [r["loss"] for r in res.history]
    assert losses[-1] < losses[0], losses
    assert res.last.exists() and res.best is not None and res.best.exists()
    with open(tmp_path / "run" / "results.csv") as f:
        rows = list(csv.DictReader(f))
    assert [int(r["epoch"]) for r in rows] == [1, 2, 3, 4, 5, 6] and all(r["val_map50"] != "" for r in rows)
    assert float(rows[-1]["loss"]) == pytest.approx(losses[-1], rel=1e-4)
    wf = load_weights(res.last, train_state=True)
    wf_last_sha = wf.sha256
    assert wf.metadata["epoch"] == 6 and wf.train_state["epoch"] == 6 and wf.config == small_config
    assert "model" in wf.train_state and "optimizer" in wf.train_state
    best = load_weights(res.best, train_state=True)
    assert best.train_state is None and best.metadata["kind"] == "best"
    # the best file holds the weights that scored its epoch's val mAP
    model, wf = load_model(res.best)
    again = evaluate_model(model, wf.config, YoloDataset(data, "val", 96))
    assert again.map50 == pytest.approx(wf.metadata["val_map50"], abs=1e-9)
    assert again.map50 == pytest.approx(max(r["val_map50"] for r in res.history), abs=1e-9)
    # the operating threshold for a private-recall target: the highest threshold reaching it,
    # recall falls as the threshold rises, and the calibrate command writes it into the file
    from perception.evaluate import choose_operating_conf, private_recall
    val = YoloDataset(data, "val", 96)
    op = choose_operating_conf(model, wf.config, val, 0.5)
    confs = [c for c, _, _ in op.curve]
    recalls = [r for _, r, _ in op.curve]
    assert confs == sorted(confs, reverse=True) and recalls == sorted(recalls)
    if op.met:
        assert op.private_recall >= 0.5 and all(r < 0.5 for c, r, _ in op.curve if c > op.conf + 1e-9)
    else:
        assert op.conf == pytest.approx(0.01) and op.private_recall < 0.5
    from perception.evaluate import predict_dataset
    _, t, ops = predict_dataset(model, wf.config, val, operating=(op.conf, 0.5))
    assert private_recall(ops, t, list(wf.config.names), op.conf)[0] == pytest.approx(op.private_recall)
    from scmp_sim.cli import main
    out = tmp_path / "cal.pt"
    rc = main(["perception", "calibrate", str(data), "--weights", str(res.best), "--recall", "0.5", "--out", str(out),
               "--no-progress", "--force"])
    assert rc == (0 if op.met else 1)
    cal = load_weights(out)
    assert cal.metadata["operating"]["conf"] == op.conf and cal.metadata["operating"]["target_private_recall"] == 0.5
    assert Detector(out, jit=False).conf == op.conf and cal.sha256 == load_weights(res.best).sha256
    # in place on a run's last.pt: the training state survives (the run stays resumable)
    import shutil
    last = tmp_path / "last_copy.pt"
    shutil.copy(res.last, last)
    main(["perception", "calibrate", str(data), "--weights", str(last), "--recall", "0.5", "--no-progress", "--force"])
    kept = load_weights(last, train_state=True)
    assert 0.0 < kept.metadata["operating"]["conf"] <= 0.5
    assert kept.train_state is not None and kept.train_state["epoch"] == 6 and kept.sha256 == wf_last_sha
    # an existing run is not overwritten; nothing to resume is an error
    with pytest.raises(TrainError, match="holds a run"):
        train(data, tmp_path / "run", epochs=1, config=small_config, progress=False)
    with pytest.raises(TrainError, match="nothing to resume"):
        train(data, tmp_path / "other", epochs=1, config=small_config, progress=False, resume=True)


def test_init_starts_a_fresh_run_from_weights(data, small_config, tmp_path):
    """``init``: fine-tuning starts from a weights file's config and weights (fresh optimiser)."""
    src = train(data, tmp_path / "a", epochs=1, batch=4, config=small_config, progress=False, threads=1,
                max_batches=1)
    seen = {}
    res = train(data, tmp_path / "b", epochs=1, batch=4, lr=0.0, progress=False, threads=1, max_batches=1,
                init=src.last, ema=False, callback=lambda row: seen.update(row))
    a, b = load_weights(src.last), load_weights(res.last)
    assert b.config == a.config and b.metadata["init"] == str(src.last)
    raw = load_weights(src.last, train_state=True).train_state["model"]
    # lr 0: the weights stay those of the init file's deployable (EMA) state; BN stats move
    for k, v in a.state_dict.items():
        if "running" not in k and "num_batches" not in k:
            assert torch.equal(b.state_dict[k], v), k
    assert raw is not None and seen["epoch"] == 1
    with pytest.raises(TrainError, match="cannot initialise"):
        train(data, tmp_path / "c", epochs=1, progress=False, init=tmp_path / "missing.pt")


def test_resume_continues_from_the_saved_epoch(data, small_config, tmp_path):
    kw = dict(epochs=3, batch=4, config=small_config, lr=3e-3, seed=1, progress=False, threads=1, max_batches=1,
              val_every=3)
    full = train(data, tmp_path / "full", **kw)

    class Stop(Exception):
        pass

    def stop_after_two(row):
        if row["epoch"] == 2:
            raise Stop

    with pytest.raises(Stop):
        train(data, tmp_path / "cut", callback=stop_after_two, **kw)
    assert load_weights(tmp_path / "cut" / "last.pt", train_state=True).train_state["epoch"] == 2
    res = train(data, tmp_path / "cut", resume=True, **kw)
    assert res.start_epoch == 2 and res.epochs == 3 and len(res.history) == 3
    assert [r["epoch"] for r in res.history] == [1, 2, 3]
    a = load_weights(full.last, train_state=True)
    b = load_weights(res.last, train_state=True)
    for k, v in a.state_dict.items():                              # the same run, interrupted or not
        assert torch.equal(v, b.state_dict[k]), k
    assert a.train_state["step"] == b.train_state["step"] == 3
    # resuming a finished run does nothing; more epochs continue it
    again = train(data, tmp_path / "cut", resume=True, **kw)
    assert again.start_epoch == 3 and len(again.history) == 3
    more = train(data, tmp_path / "cut", resume=True, **{**kw, "epochs": 4})
    assert more.start_epoch == 3 and len(more.history) == 4
    with pytest.raises(TrainError, match="config differs"):
        train(data, tmp_path / "cut", resume=True, **{**kw, "epochs": 5, "config": replace(small_config, width=1.0)})


# ---------------------------------------------------------------------------------------------
# the Detector

class _StubModel(torch.nn.Module):
    """Raw outputs with one confident box at a given input-pixel position (stride 16 scale)."""

    def __init__(self, config):
        super().__init__()
        self.config = config

    def fuse(self):
        return self

    def forward(self, x):
        c = self.config
        outs = [torch.full((x.shape[0], 3, x.shape[2] // s, x.shape[3] // s, c.num_outputs), -12.0) for s in c.strides]
        outs[1][:, 1, 2, 3, :4] = 0.0                               # box centre (56, 40), 60 x 62 px
        outs[1][:, 1, 2, 3, 4] = 5.0
        outs[1][:, 1, 2, 3, 5 + 3] = 5.0
        return outs


def test_detector_maps_boxes_back_and_draws():
    cfg = DetectorConfig(img_size=128)
    det = Detector(model=_StubModel(cfg), config=cfg, conf=0.25, threads=1)
    img = np.full((64, 256, 3), 90, np.uint8)                      # ratio 0.5, pad (0, 48)
    found = det.detect(img)
    assert len(found) == 1 and isinstance(found[0], Detection)
    d = found[0]
    assert d.cls == 3 and d.name == "commercial" and d.score > 0.9
    # input box (26, 9, 86, 71) -> minus pad (0, 48), / 0.5, clipped to the image
    assert (d.x1, d.x2) == (pytest.approx(52, abs=1e-3), pytest.approx(172, abs=1e-3))
    assert (d.y1, d.y2) == (pytest.approx(0.0, abs=1e-3), pytest.approx(46.0, abs=1e-3))
    assert det.detect(img, channels="rgb")[0].box == d.box
    drawn = det.draw(img, found)
    assert drawn.shape == img.shape and (drawn != img).any() and (img == 90).all()
    with pytest.raises(ValueError):
        det.detect(np.zeros((10, 10), np.uint8))
    with pytest.raises(ValueError):
        Detector()


def test_detector_from_weights_and_timing(tmp_path):
    torch.manual_seed(0)
    cfg = DetectorConfig()
    model = build_model(cfg)
    p = save_weights(tmp_path / "d.pt", model, cfg)
    det = Detector(p, conf=0.25, threads=1)
    assert det.names == NAMES and det.weights.path == p
    frame = np.random.default_rng(0).integers(0, 255, (480, 640, 3), dtype=np.uint8)
    found = det.detect(frame)
    assert isinstance(found, list)
    # the Detector never changes the caller's model
    Detector(model=model, config=cfg)
    assert any(isinstance(m, torch.nn.BatchNorm2d) for m in model.modules())
    b = benchmark(det, runs=20, warmup=3)
    print(f"\ninference at 416 x 416, {b['threads']} thread: model {b['model_ms_median']:.2f} ms median "
          f"({b['model_ms_min']:.2f} min), detect() {b['detect_ms_median']:.2f} ms median; "
          f"{count_parameters(model)} parameters")


def test_operating_threshold_comes_from_the_weights_file(tmp_path):
    from perception.weights import DEFAULT_CONF, operating_conf
    cfg = DetectorConfig()
    model = build_model(cfg)
    plain = save_weights(tmp_path / "a.pt", model, cfg)
    tuned = save_weights(tmp_path / "b.pt", model, cfg, {"operating": {"conf": 0.12, "why": "test"}})
    assert operating_conf(load_weights(plain)) == DEFAULT_CONF == 0.25
    assert operating_conf(load_weights(tuned)) == 0.12
    assert Detector(plain, jit=False).conf == 0.25 and Detector(tuned, jit=False).conf == 0.12
    assert Detector(tuned, conf=0.4, jit=False).conf == 0.4
    bad = save_weights(tmp_path / "c.pt", model, cfg, {"operating": {"conf": "high"}})
    assert operating_conf(load_weights(bad)) == 0.25
    from perception.api import DetectorPerception
    from perception.localise import GridFrame
    grid = GridFrame(0.0, 0.0, 10.0, (10, 10, 10))
    assert DetectorPerception(Detector(tuned, jit=False), grid).min_score == 0.12    # fuses what the detector keeps
    assert DetectorPerception(Detector(tuned, jit=False), grid, min_score=0.3).min_score == 0.3


def test_traced_detector_matches_the_eager_one():
    """Detector(jit=True) (the default) runs a frozen trace for the one input shape it feeds;
    its boxes are the eager model's."""
    path = Path(__file__).resolve().parents[1] / "perception" / "weights" / "buildings.pt"
    img = cv2.GaussianBlur(np.random.default_rng(3).integers(0, 255, (300, 400, 3), dtype=np.uint8), (9, 9), 3)
    fast, slow = Detector(path, conf=0.01), Detector(path, conf=0.01, jit=False)
    assert fast._traced is not None and slow._traced is None
    a, b = fast.detect(img), slow.detect(img)
    assert len(a) == len(b)
    for x, y in zip(a, b):
        assert x.cls == y.cls and abs(x.score - y.score) < 1e-4
        assert max(abs(x.x1 - y.x1), abs(x.y1 - y.y1), abs(x.x2 - y.x2), abs(x.y2 - y.y2)) < 1e-2
