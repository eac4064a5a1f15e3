"""Detection metrics: COCO mAP@0.5 and mAP@0.5:0.95 (pycocotools), per-class AP, and precision /
recall at an operating threshold.

* :func:`evaluate` takes, per image, detections (n, 6) ``x1, y1, x2, y2, score, cls`` and ground
  truth (m, 5) ``cls, x1, y1, x2, y2`` (any one pixel frame per image) and returns an
  :class:`EvalResult`. The COCO numbers come from ``COCOeval`` on in-memory COCO dicts (its
  prints are captured); up to ``max_det`` detections per image count (COCO's default is 100,
  too few for a dense city block). The mean AP is over the classes that have ground truth;
  a class without any is NaN in the per-class tables.
* Precision / recall / F1 at ``conf`` (the operating threshold of a deployed detector): the
  detections scoring at least ``conf`` are matched greedily by score to the unmatched ground
  truth box of the same class with the highest IoU >= ``iou`` (COCO's rule).
* Ignore regions (optional, per image (k, 4) ``x1, y1, x2, y2`` or (k, 5) with a class column
  first, which is not used): buildings that are there but under the label rule
  (:mod:`perception.data`). A detection that matches no ground truth box but lies mostly inside
  one (intersection over the detection's area >= ``iou``) counts neither as a hit nor as a false
  alarm, for every class (COCO's crowd rule, class-agnostic as KITTI's DontCare): for mAP they
  enter pycocotools as crowd annotations of every class, at the operating point such a
  detection is dropped before counting. Recall is unchanged (ignore regions are not targets).
* Recall of private regions (:func:`private_recall`): the ground truth of the private classes
  (sparse, medium, dense) found at the operating point by a private-class detection, and by
  one of its own class.
* :func:`evaluate_model` runs a model over a :class:`perception.data.YoloDataset` split
  (letterboxed frames, no augmentation) and evaluates it.
"""

from __future__ import annotations

import contextlib
import io
import math
from dataclasses import dataclass, field
from typing import Collection, Sequence

import numpy as np
import torch
from torch.utils.data import DataLoader
from tqdm import tqdm

from perception.data import DatasetError, collate_fn
from perception.model import DetectorConfig
from perception.nms import decode, xywh_to_xyxy
from perception.types import PRIVATE_CLASSES


@dataclass
class EvalResult:
    map50: float
    map: float                      # mAP@0.5:0.95
    ap50: dict                      # class name -> AP@0.5 (NaN: no ground truth of the class)
    ap: dict                        # class name -> AP@0.5:0.95
    precision: float                # at (conf, iou)
    recall: float
    f1: float
    conf: float
    iou: float
    n_images: int
    n_targets: int
    n_detections: int
    per_class: dict = field(default_factory=dict)   # name -> {"targets", "tp", "fp", "precision", "recall"}
    private_recall: float = float("nan")        # private GT found by a private-class detection (see below)
    private_recall_exact: float = float("nan")  # private GT found by a detection of its own class
    private_targets: int = 0
    confusion: list = field(default_factory=list)   # (C+1) x (C+1): rows true class + background, columns predicted + missed

    def to_dict(self) -> dict:
        def clean(v):
            if isinstance(v, float) and math.isnan(v):
                return None
            if isinstance(v, dict):
                return {k: clean(x) for k, x in v.items()}
            return v
        return {k: clean(v) for k, v in self.__dict__.items()}

    def summary(self) -> str:
        lines = [f"mAP@0.5 {self.map50:.4f}  mAP@0.5:0.95 {self.map:.4f}  "
                 f"P {self.precision:.3f} R {self.recall:.3f} F1 {self.f1:.3f} at conf {self.conf:g} "
                 f"({self.n_images} images, {self.n_targets} objects, {self.n_detections} detections)"]
        if self.private_targets:
            lines.append(f"  private regions ({self.private_targets}): recall {self.private_recall:.3f} "
                         f"(as any private class), {self.private_recall_exact:.3f} (own class)")
        for name in self.ap50:
            pc = self.per_class.get(name, {})
            lines.append(f"  {name:12s} AP50 {self.ap50[name]:.4f}  AP {self.ap[name]:.4f}  "
                         f"targets {pc.get('targets', 0)}  P {pc.get('precision', float('nan')):.3f} "
                         f"R {pc.get('recall', float('nan')):.3f}")
        return "\n".join(lines)


def _as_np(x, cols: int) -> np.ndarray:
    if isinstance(x, torch.Tensor):
        x = x.detach().cpu().numpy()
    a = np.asarray(x, dtype=np.float64)
    if a.size == 0:
        return np.zeros((0, cols))
    if a.ndim != 2 or a.shape[1] < cols:
        raise ValueError(f"evaluate: expected (n, {cols}) rows, got shape {a.shape}")
    return a[:, :cols]


def _iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    lt = np.maximum(a[:, None, :2], b[None, :, :2])
    rb = np.minimum(a[:, None, 2:4], b[None, :, 2:4])
    inter = np.clip(rb - lt, 0, None).prod(-1)
    area = lambda x: np.clip(x[:, 2] - x[:, 0], 0, None) * np.clip(x[:, 3] - x[:, 1], 0, None)
    return inter / np.maximum(area(a)[:, None] + area(b)[None] - inter, 1e-12)


def _ignore_boxes(ignore, n: int) -> list[np.ndarray]:
    """Per image (k, 4) xyxy ignore boxes (accepts None, (k, 4) or (k, 5) with a class column)."""
    if ignore is None:
        return [np.zeros((0, 4)) for _ in range(n)]
    if len(ignore) != n:
        raise ValueError(f"evaluate: {len(ignore)} ignore lists for {n} images")
    out = []
    for g in ignore:
        if isinstance(g, torch.Tensor):
            g = g.detach().cpu().numpy()
        g = np.asarray(g, dtype=np.float64)
        if g.size == 0:
            out.append(np.zeros((0, 4)))
            continue
        if g.ndim != 2 or g.shape[1] not in (4, 5):
            raise ValueError(f"evaluate: ignore boxes must be (k, 4) or (k, 5), got shape {g.shape}")
        out.append(g[:, -4:])
    return out


def _in_ignore(d: np.ndarray, g: np.ndarray, thr: float) -> np.ndarray:
    """Per detection row of ``d`` (xyxy first): lies inside an ignore box of ``g`` (intersection
    over the detection's area >= thr)."""
    if not len(d) or not len(g):
        return np.zeros(len(d), bool)
    lt = np.maximum(d[:, None, :2], g[None, :, :2])
    rb = np.minimum(d[:, None, 2:4], g[None, :, 2:4])
    inter = np.clip(rb - lt, 0, None).prod(-1)
    area = np.clip(d[:, 2] - d[:, 0], 0, None) * np.clip(d[:, 3] - d[:, 1], 0, None)
    return (inter / np.maximum(area, 1e-12)[:, None]).max(1) >= thr


def coco_map(detections: Sequence[np.ndarray], targets: Sequence[np.ndarray], num_classes: int,
             max_det: int = 300, ignore: Sequence[np.ndarray] | None = None) -> tuple[float, float, np.ndarray, np.ndarray]:
    """(mAP@0.5, mAP@0.5:0.95, AP@0.5 per class, AP@0.5:0.95 per class) by pycocotools;
    ``ignore``: per image ignore boxes (crowd annotations of every class)."""
    ign = _ignore_boxes(ignore, len(targets))
    # pycocotools: only the mAP needs it (~0.1 s to import)
    from pycocotools.coco import COCO
    from pycocotools.cocoeval import COCOeval

    images, anns, dets, crowd = [], [], [], []
    for img_id, (d, t) in enumerate(zip(detections, targets), 1):
        images.append({"id": img_id})
        for c, x1, y1, x2, y2 in t:
            w, h = max(x2 - x1, 0.0), max(y2 - y1, 0.0)
            anns.append({"id": len(anns) + 1, "image_id": img_id, "category_id": int(c) + 1,
                         "bbox": [float(x1), float(y1), float(w), float(h)], "area": float(w * h), "iscrowd": 0})
        for x1, y1, x2, y2 in ign[img_id - 1]:
            w, h = max(x2 - x1, 0.0), max(y2 - y1, 0.0)
            for k in range(num_classes):
                crowd.append({"id": 0, "image_id": img_id, "category_id": k + 1,
                              "bbox": [float(x1), float(y1), float(w), float(h)], "area": float(w * h), "iscrowd": 1})
        for x1, y1, x2, y2, s, c in d:
            dets.append({"image_id": img_id, "category_id": int(c) + 1,
                         "bbox": [float(x1), float(y1), float(max(x2 - x1, 0.0)), float(max(y2 - y1, 0.0))],
                         "score": float(s)})
    nan = np.full(num_classes, np.nan)
    has_gt = np.zeros(num_classes, bool)
    for a in anns:
        if a["category_id"] - 1 < num_classes:
            has_gt[a["category_id"] - 1] = True
    if not anns:
        return float("nan"), float("nan"), nan.copy(), nan.copy()
    for a in crowd:
        a["id"] = len(anns) + 1
        anns.append(a)
    if not dets:
        z = np.where(has_gt, 0.0, np.nan)
        return 0.0, 0.0, z, z.copy()
    sink = io.StringIO()
    with contextlib.redirect_stdout(sink):
        gt = COCO()
        gt.dataset = {"images": images, "annotations": anns,
                      "categories": [{"id": k + 1, "name": str(k)} for k in range(num_classes)]}
        gt.createIndex()
        dt = gt.loadRes(dets)
        ev = COCOeval(gt, dt, "bbox")
        ev.params.imgIds = [im["id"] for im in images]
        ev.params.catIds = list(range(1, num_classes + 1))
        ev.params.maxDets = [1, 10, int(max_det)]
        ev.evaluate()
        ev.accumulate()
    prec = ev.eval["precision"]              # (T iou thresholds, R recalls, K classes, A areas, M maxdets)
    p = prec[:, :, :, 0, -1]                 # area "all", max_det
    ap = np.full((p.shape[0], num_classes), np.nan)
    for k in range(num_classes):
        for t in range(p.shape[0]):
            v = p[t, :, k]
            if (v > -1).any():
                ap[t, k] = v[v > -1].mean()
    ok = has_gt & np.isfinite(ap).all(0)
    ap50 = np.where(ok, ap[0], np.nan)
    ap_all = np.array([ap[:, k].mean() if ok[k] else np.nan for k in range(num_classes)])
    if not ok.any():
        return float("nan"), float("nan"), ap50, ap_all
    return float(ap50[ok].mean()), float(ap_all[ok].mean()), ap50, ap_all


def precision_recall(detections: Sequence[np.ndarray], targets: Sequence[np.ndarray], num_classes: int,
                     conf: float = 0.25, iou: float = 0.5, ignore: Sequence[np.ndarray] | None = None) -> dict:
    """Greedy matching at an operating point; per class and overall tp / fp / targets counts,
    and ``ignored``: unmatched detections inside an ignore region (not counted as fp)."""
    tp = np.zeros(num_classes, int)
    fp = np.zeros(num_classes, int)
    nt = np.zeros(num_classes, int)
    ig = np.zeros(num_classes, int)
    for d, t, g in zip(detections, targets, _ignore_boxes(ignore, len(targets))):
        for k in range(num_classes):
            tk = t[t[:, 0] == k, 1:5]
            dk = d[(d[:, 5] == k) & (d[:, 4] >= conf)]
            nt[k] += len(tk)
            if not len(dk):
                continue
            dk = dk[np.argsort(-dk[:, 4], kind="stable")]
            hit = np.zeros(len(dk), bool)
            if len(tk):
                m = _iou(dk[:, :4], tk)
                used = np.zeros(len(tk), bool)
                for j, row in enumerate(m):
                    cand = np.where(~used & (row >= iou))[0]
                    if len(cand):
                        used[cand[np.argmax(row[cand])]] = True
                        hit[j] = True
            skip = ~hit & _in_ignore(dk, g, iou)
            tp[k] += int(hit.sum())
            ig[k] += int(skip.sum())
            fp[k] += int((~hit & ~skip).sum())
    return {"tp": tp, "fp": fp, "targets": nt, "ignored": ig}


def confusion_matrix(detections: Sequence[np.ndarray], targets: Sequence[np.ndarray], num_classes: int,
                     conf: float = 0.25, iou: float = 0.5, ignore: Sequence[np.ndarray] | None = None) -> np.ndarray:
    """Class confusion at an operating point, int (C+1, C+1): entry [t, p] counts ground-truth
    boxes of class t matched by a detection of class p (any class: detections scoring >= ``conf``,
    greedily by score, to the unmatched box of highest IoU >= ``iou``, class-agnostic); column C
    the boxes of class t that no detection matched (missed); row C the detections of class p that
    matched no box and lie in no ignore region (false alarms on background). The diagonal is
    each class found as itself; a private box in another private class's column is a private
    region found at the wrong density."""
    c = int(num_classes)
    out = np.zeros((c + 1, c + 1), dtype=np.int64)
    for d, t, g in zip(detections, targets, _ignore_boxes(ignore, len(targets))):
        dk = d[d[:, 4] >= conf]
        dk = dk[np.argsort(-dk[:, 4], kind="stable")]
        used = np.zeros(len(t), bool)
        hit = np.zeros(len(dk), bool)
        if len(dk) and len(t):
            m = _iou(dk[:, :4], t[:, 1:5])
            for j, row in enumerate(m):
                cand = np.where(~used & (row >= iou))[0]
                if len(cand):
                    b = cand[np.argmax(row[cand])]
                    used[b] = True
                    hit[j] = True
                    out[int(t[b, 0]), int(dk[j, 5])] += 1
        for b in np.where(~used)[0]:
            out[int(t[b, 0]), c] += 1
        if len(dk):
            stray = ~hit & ~_in_ignore(dk, g, iou)
            for j in np.where(stray)[0]:
                out[c, int(dk[j, 5])] += 1
    return out


def confusion_text(matrix, names: Sequence[str]) -> str:
    """The confusion matrix as aligned text (rows: true class, then 'background'; columns:
    predicted class, then 'missed')."""
    m = np.asarray(matrix)
    cols = list(names) + ["missed"]
    rows = list(names) + ["background"]
    w = max(11, max(len(x) for x in cols + rows) + 1)
    out = ["true \\ predicted".ljust(w) + "".join(c.rjust(w) for c in cols)]
    for i, r in enumerate(rows):
        out.append(r.ljust(w) + "".join((str(int(v)) if not (i == len(rows) - 1 and j == len(cols) - 1) else "-").rjust(w)
                                        for j, v in enumerate(m[i])))
    return "\n".join(out)


def private_recall(detections: Sequence[np.ndarray], targets: Sequence[np.ndarray], names: Sequence[str],
                   conf: float = 0.25, iou: float = 0.5, private: Collection[str] = PRIVATE_CLASSES) -> tuple[float, float, int]:
    """(recall as any private class, recall as the own class, private targets) at an operating
    point: the ground-truth boxes of the ``private`` classes, matched greedily by score (one
    detection per box) to detections scoring >= ``conf`` with IoU >= ``iou`` whose class is
    any private class (first figure: a private region found as private, whichever density),
    or the box's own class (second figure: the per-class recall, pooled)."""
    pid = [k for k, n in enumerate(names) if n in private]
    found_any = found_own = total = 0
    for d, t in zip(detections, targets):
        tp = t[np.isin(t[:, 0], pid)]
        total += len(tp)
        dp = d[np.isin(d[:, 5], pid) & (d[:, 4] >= conf)]
        if not len(tp) or not len(dp):
            continue
        dp = dp[np.argsort(-dp[:, 4], kind="stable")]
        m = _iou(dp[:, :4], tp[:, 1:5])
        for own, counter in ((False, "any"), (True, "own")):
            used = np.zeros(len(tp), bool)
            for j, row in enumerate(m):
                ok = ~used & (row >= iou)
                if own:
                    ok &= tp[:, 0] == dp[j, 5]
                cand = np.where(ok)[0]
                if len(cand):
                    used[cand[np.argmax(row[cand])]] = True
            if own:
                found_own += int(used.sum())
            else:
                found_any += int(used.sum())
    nan = float("nan")
    return (found_any / total if total else nan, found_own / total if total else nan, total)


def _operating_point(dets, tgts, names, conf, iou, ignore=None):
    nc = len(names)
    pr = precision_recall(dets, tgts, nc, conf, iou, ignore)
    tp, fp, nt = pr["tp"].sum(), pr["fp"].sum(), pr["targets"].sum()
    precision = tp / (tp + fp) if tp + fp else (1.0 if nt == 0 else 0.0)
    recall = tp / nt if nt else float("nan")
    f1 = 2 * precision * recall / (precision + recall) if nt and precision + recall > 0 else 0.0
    per_class = {}
    for k, n in enumerate(names):
        ptp, pfp, pnt = int(pr["tp"][k]), int(pr["fp"][k]), int(pr["targets"][k])
        per_class[n] = {"targets": pnt, "tp": ptp, "fp": pfp,
                        "precision": ptp / (ptp + pfp) if ptp + pfp else float("nan"),
                        "recall": ptp / pnt if pnt else float("nan")}
    return float(precision), float(recall), float(f1), per_class, int(nt)


def evaluate(detections: Sequence, targets: Sequence, names: Sequence[str] | int, conf: float = 0.25,
             iou: float = 0.5, max_det: int = 300, ignore: Sequence | None = None) -> EvalResult:
    """Metrics over images; see the module docstring for the formats (``ignore``: per image
    ignore boxes, or None)."""
    names = [str(i) for i in range(names)] if isinstance(names, int) else [str(n) for n in names]
    nc = len(names)
    if len(detections) != len(targets):
        raise ValueError(f"evaluate: {len(detections)} detection lists for {len(targets)} images")
    dets = [_as_np(d, 6) for d in detections]
    tgts = [_as_np(t, 5) for t in targets]
    ign = _ignore_boxes(ignore, len(tgts))
    map50, map_, ap50, ap = coco_map(dets, tgts, nc, max_det, ign)
    precision, recall, f1, per_class, nt = _operating_point(dets, tgts, names, conf, iou, ign)
    pr_any, pr_own, pn = private_recall(dets, tgts, names, conf, iou)
    cm = confusion_matrix(dets, tgts, nc, conf, iou, ign)
    return EvalResult(confusion=cm.tolist(), map50=map50, map=map_, ap50=dict(zip(names, map(float, ap50))), ap=dict(zip(names, map(float, ap))),
                      precision=precision, recall=recall, f1=f1, conf=conf, iou=iou,
                      n_images=len(dets), n_targets=nt, n_detections=int(sum(len(d) for d in dets)),
                      per_class=per_class, private_recall=pr_any, private_recall_exact=pr_own, private_targets=pn)


@torch.no_grad()
def predict_dataset(model: torch.nn.Module, config: DetectorConfig, dataset, batch: int = 8,
                    conf_thres: float = 0.001, iou_thres: float = 0.5, max_det: int = 300,
                    progress: bool = False, device: str | torch.device = "cpu",
                    operating: tuple[float, float] | None = None, return_ignore: bool = False):
    """Run ``model`` over ``dataset`` (letterboxed, in input pixels); returns (detections,
    targets) lists in :func:`evaluate`'s formats, with ``operating = (conf, nms_iou)`` also
    the detections decoded at that operating point (a third list), and with ``return_ignore``
    the per-image ignore boxes (k, 4) xyxy (the targets' class -1 rows; last list)."""
    was_training = model.training
    model.eval()
    aug = getattr(dataset, "augment", False)
    if aug:
        dataset.augment = False
    dets, tgts, ops, igns = [], [], [], []
    try:
        loader = DataLoader(dataset, batch_size=batch, shuffle=False, collate_fn=collate_fn)
        for imgs, targets, _ in tqdm(loader, desc="val", leave=False, disable=not progress):
            x = imgs.to(device).float().div_(255)
            raw = model(x)
            out = decode(raw, config, conf_thres, iou_thres, max_det)
            op = decode(raw, config, operating[0], operating[1], max_det) if operating else out
            for i, d in enumerate(out):
                t = targets[targets[:, 0] == i]
                igns.append(xywh_to_xyxy(t[t[:, 1] < 0, 2:6]).numpy())
                t = t[t[:, 1] >= 0]
                tgts.append(torch.cat((t[:, 1:2], xywh_to_xyxy(t[:, 2:6])), 1).numpy())
                dets.append(d.cpu().numpy())
                ops.append(op[i].cpu().numpy())
    finally:
        if aug:
            dataset.augment = True
        model.train(was_training)
    out = (dets, tgts, ops) if operating else (dets, tgts)
    return out + (igns,) if return_ignore else out


def check_class_names(config: DetectorConfig, dataset) -> None:
    """One-line DatasetError when ``dataset`` names its classes (``.names``, not None) other than
    ``config`` does: class ids are positions in the names list, so a data set listing the same
    classes in another order would be scored (or a threshold chosen) with each class read as another."""
    names = getattr(dataset, "names", None)
    if names is not None and tuple(names) != tuple(config.names):
        raise DatasetError(f"data set classes {list(names)} differ from the weights' {list(config.names)}")


def evaluate_model(model: torch.nn.Module, config: DetectorConfig, dataset, batch: int = 8,
                   conf_thres: float = 0.001, iou_thres: float | None = None, conf: float = 0.25, iou: float = 0.5,
                   nms_iou: float = 0.5, max_det: int = 300, progress: bool = False,
                   device: str | torch.device = "cpu", use_ignore: bool = True) -> EvalResult:
    """mAP over detections down to ``conf_thres`` (NMS at ``iou_thres``; default ``nms_iou``,
    the deployed detector's NMS), and precision / recall of the detections a deployed detector
    gives (score >= ``conf``, NMS at ``nms_iou``), matched at IoU ``iou``; the data set's ignore
    regions count (see the module docstring) unless ``use_ignore`` is False. A data set whose
    class names differ from ``config.names`` is refused (:func:`check_class_names`)."""
    check_class_names(config, dataset)
    iou_thres = nms_iou if iou_thres is None else iou_thres
    dets, tgts, ops, igns = predict_dataset(model, config, dataset, batch, conf_thres, iou_thres, max_det, progress,
                                            device, operating=(conf, nms_iou), return_ignore=True)
    return evaluate_predictions(dets, tgts, ops, config.names, conf, iou, max_det, igns if use_ignore else None)


def evaluate_predictions(dets, tgts, ops, names: Sequence[str], conf: float = 0.25, iou: float = 0.5,
                         max_det: int = 300, ignore: Sequence | None = None) -> EvalResult:
    """:func:`evaluate_model`'s metrics from :func:`predict_dataset`'s lists: mAP over ``dets``,
    precision / recall and private recall over ``ops`` (the deployed detector's boxes);
    ``ignore``: per-image ignore boxes or None. Evaluating one prediction run several ways
    (with and without ignore regions) needs the model only once."""
    names = list(names)
    res = evaluate(dets, tgts, names, conf=conf, iou=iou, max_det=max_det, ignore=ignore)
    ops = [_as_np(d, 6) for d in ops]
    tgts = [_as_np(t, 5) for t in tgts]
    res.precision, res.recall, res.f1, res.per_class, _ = _operating_point(ops, tgts, names, conf, iou, ignore)
    res.private_recall, res.private_recall_exact, res.private_targets = private_recall(ops, tgts, names, conf, iou)
    return res


@dataclass
class OperatingPoint:
    """The operating score threshold chosen for a private-region recall target on a split, and
    what the deployed detector does there (see :func:`choose_operating_conf`)."""

    conf: float
    target_recall: float
    private_recall: float
    private_recall_exact: float
    precision: float                 # all classes, ignore regions honoured
    recall: float                    # all classes, own class
    met: bool                        # the target is reachable at conf >= the lowest tried
    curve: list = field(default_factory=list)   # (conf, private recall, precision) per tried threshold

    def to_dict(self) -> dict:
        return dict(self.__dict__)


def choose_operating_conf(model: torch.nn.Module, config: DetectorConfig, dataset, target_recall: float = 0.95,
                          nms_iou: float = 0.5, iou: float = 0.5, lowest: float = 0.01, step: float = 0.01,
                          batch: int = 8, progress: bool = False, device: str | torch.device = "cpu") -> OperatingPoint:
    """The highest score threshold (on a ``step`` grid from 0.5 down to ``lowest``) at which the
    deployed detector (NMS ``nms_iou``) finds at least ``target_recall`` of the private regions
    of ``dataset`` (:func:`private_recall`): a privacy planner would rather see a false house
    than miss a real one, so the threshold is set by the recall it must reach, on a split
    that is not the one the figures are reported on. Filtering after NMS at ``lowest`` equals
    running NMS at each threshold (a box is only suppressed by higher-scoring ones). When the
    target is out of reach the lowest threshold is returned with ``met`` False. A data set whose
    class names differ from ``config.names`` is refused (:func:`check_class_names`)."""
    if not 0.0 < target_recall <= 1.0:
        raise ValueError(f"target recall must be in (0, 1], got {target_recall}")
    check_class_names(config, dataset)
    ops, tgts, igns = predict_dataset(model, config, dataset, batch, lowest, nms_iou, 300, progress, device,
                                      return_ignore=True)
    ops = [_as_np(d, 6) for d in ops]
    tgts = [_as_np(t, 5) for t in tgts]
    names = list(config.names)
    points = []                                  # (conf, private recall, own-class, precision, recall)
    for c in np.round(np.arange(0.5, lowest - 1e-9, -step), 6):
        pr_any, pr_own, _ = private_recall(ops, tgts, names, float(c), iou)
        precision, recall, _, _, _ = _operating_point(ops, tgts, names, float(c), iou, igns)
        points.append((float(c), pr_any, pr_own, precision, recall))
    reached = [p for p in points if p[1] >= target_recall]
    met = bool(reached)
    c, pr_any, pr_own, precision, recall = reached[0] if met else points[-1]
    curve = [(p[0], float(p[1]), float(p[3])) for p in points]
    return OperatingPoint(conf=c, target_recall=float(target_recall), private_recall=float(pr_any),
                          private_recall_exact=float(pr_own), precision=float(precision), recall=float(recall),
                          met=met, curve=curve)
