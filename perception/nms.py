"""Decoding raw detector outputs into boxes, and class-aware non-maximum suppression, in torch.

* :func:`decode_predictions` turns the raw per-scale outputs of
  :class:`perception.model.YoloDetector` into (B, N, 5 + C) rows ``cx, cy, w, h, objectness,
  class probabilities`` in input pixels (the box parameterisation is described in
  :mod:`perception.model`);
* :func:`nms` is greedy NMS (highest score first; a box is dropped when its IoU with a kept
  box exceeds the threshold); :func:`batched_nms` makes it class-aware (boxes of different
  classes never suppress each other) by shifting each class's boxes to a disjoint region;
* :func:`decode` = both: per image a (n, 6) tensor ``x1, y1, x2, y2, score, cls`` with
  ``score = objectness * class probability`` of the best class, in input (letterboxed) pixels.
"""

from __future__ import annotations

import math

import torch

from perception.model import DetectorConfig, anchor_tensor


def xywh_to_xyxy(b: torch.Tensor) -> torch.Tensor:
    xy, wh = b[..., :2], b[..., 2:4] / 2
    return torch.cat((xy - wh, xy + wh), -1)


def xyxy_to_xywh(b: torch.Tensor) -> torch.Tensor:
    return torch.cat(((b[..., :2] + b[..., 2:4]) / 2, b[..., 2:4] - b[..., :2]), -1)


def box_area(b: torch.Tensor) -> torch.Tensor:
    return (b[..., 2] - b[..., 0]).clamp(min=0) * (b[..., 3] - b[..., 1]).clamp(min=0)


def box_iou(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """IoU matrix (n, m) of xyxy boxes a (n, 4) and b (m, 4)."""
    lt = torch.maximum(a[:, None, :2], b[None, :, :2])
    rb = torch.minimum(a[:, None, 2:4], b[None, :, 2:4])
    inter = (rb - lt).clamp(min=0).prod(-1)
    union = box_area(a)[:, None] + box_area(b)[None, :] - inter
    return inter / union.clamp(min=1e-9)


def nms(boxes: torch.Tensor, scores: torch.Tensor, iou_thres: float) -> torch.Tensor:
    """Greedy NMS over xyxy ``boxes`` (n, 4); indices of the kept boxes, by decreasing score.

    One pass per kept box (each computes the IoU of that box with the boxes still in play), so
    the cost is O(n * kept) and no n x n matrix is built."""
    if boxes.numel() == 0:
        return torch.empty(0, dtype=torch.long, device=boxes.device)
    order = torch.argsort(scores, descending=True, stable=True)
    b = boxes[order]
    areas = box_area(b)
    keep = []
    idx = torch.arange(len(b), device=b.device)
    while idx.numel():
        i = idx[0]
        keep.append(i)
        rest = idx[1:]
        if rest.numel() == 0:
            break
        bi, br = b[i], b[rest]
        lt = torch.maximum(bi[:2], br[:, :2])
        rb = torch.minimum(bi[2:4], br[:, 2:4])
        inter = (rb - lt).clamp(min=0).prod(-1)
        iou = inter / (areas[i] + areas[rest] - inter).clamp(min=1e-9)
        idx = rest[iou <= iou_thres]
    return order[torch.stack(keep)]


def batched_nms(boxes: torch.Tensor, scores: torch.Tensor, classes: torch.Tensor, iou_thres: float) -> torch.Tensor:
    """Class-aware NMS: like :func:`nms` but only boxes of the same class suppress each other."""
    if boxes.numel() == 0:
        return torch.empty(0, dtype=torch.long, device=boxes.device)
    span = (boxes.max() - boxes.min()).clamp(min=1) + 1
    shifted = boxes - boxes.min() + classes.to(boxes.dtype)[:, None] * span
    return nms(shifted, scores, iou_thres)


_GRIDS: dict = {}


def _grid(h: int, w: int, device: torch.device) -> torch.Tensor:
    key = (h, w, str(device))
    g = _GRIDS.get(key)
    if g is None:
        gy, gx = torch.meshgrid(torch.arange(h, device=device), torch.arange(w, device=device), indexing="ij")
        g = torch.stack((gx, gy), -1).float().view(1, 1, h, w, 2)
        if len(_GRIDS) > 64:
            _GRIDS.clear()
        _GRIDS[key] = g
    return g


def decode_predictions(outputs: list[torch.Tensor], config: DetectorConfig) -> torch.Tensor:
    """Raw per-scale outputs -> (B, N, 5 + C): cx, cy, w, h (input pixels), objectness and class
    probabilities (sigmoids); N = sum over scales of A * H * W."""
    anchors = anchor_tensor(config).to(outputs[0].device)
    rows = []
    for i, (out, stride) in enumerate(zip(outputs, config.strides)):
        b, na, h, w, no = out.shape
        y = out.float().sigmoid()
        xy = (y[..., :2] * 2 - 0.5 + _grid(h, w, out.device)) * stride
        wh = (y[..., 2:4] * 2) ** 2 * anchors[i].view(1, na, 1, 1, 2)
        rows.append(torch.cat((xy, wh, y[..., 4:]), -1).reshape(b, na * h * w, no))
    return torch.cat(rows, 1)


def decode(outputs: list[torch.Tensor], config: DetectorConfig, conf_thres: float = 0.25,
           iou_thres: float = 0.5, max_det: int = 300, max_nms: int = 10000) -> list[torch.Tensor]:
    """Raw outputs -> per image (n, 6) ``x1, y1, x2, y2, score, cls`` in input pixels, by
    decreasing score, after class-aware NMS; at most ``max_det`` per image. Candidates need
    objectness and score above ``conf_thres``; at most ``max_nms`` (the best) enter NMS.

    Only the entries whose objectness passes the threshold are decoded (the same numbers as
    :func:`decode_predictions`, a fraction of the work)."""
    if not outputs:
        return []
    bs, device = outputs[0].shape[0], outputs[0].device
    anchors = anchor_tensor(config).to(device)
    thr = math.log(conf_thres / (1 - conf_thres)) if 0 < conf_thres < 1 else (-math.inf if conf_thres <= 0 else math.inf)
    img, boxes, scores, classes = [], [], [], []
    for i, (out, stride) in enumerate(zip(outputs, config.strides)):
        mask = out[..., 4] > thr
        idx = mask.nonzero()                                   # (k, 4): image, anchor, gy, gx
        if not idx.numel():
            continue
        y = out[mask].float().sigmoid()
        gxy = idx[:, [3, 2]].to(y.dtype)
        xy = (y[:, :2] * 2 - 0.5 + gxy) * stride
        wh = (y[:, 2:4] * 2) ** 2 * anchors[i][idx[:, 1]]
        cls_conf, cls = y[:, 5:].max(1)
        score = y[:, 4] * cls_conf
        ok = score > conf_thres
        img.append(idx[ok, 0])
        boxes.append(torch.cat((xy - wh / 2, xy + wh / 2), 1)[ok])
        scores.append(score[ok])
        classes.append(cls[ok])
    result = []
    if not img:
        return [torch.zeros((0, 6), device=device) for _ in range(bs)]
    img, boxes, scores, classes = torch.cat(img), torch.cat(boxes), torch.cat(scores), torch.cat(classes)
    for b in range(bs):
        sel = (img == b).nonzero().squeeze(1)
        if not sel.numel():
            result.append(torch.zeros((0, 6), device=device))
            continue
        if len(sel) > max_nms:
            sel = sel[scores[sel].topk(max_nms).indices]
        bx, sc, cl = boxes[sel], scores[sel], classes[sel]
        keep = batched_nms(bx, sc, cl, iou_thres)[:max_det]
        result.append(torch.cat((bx[keep], sc[keep, None], cl[keep, None].float()), 1))
    return result
