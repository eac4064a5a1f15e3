"""The YOLO training loss: target assignment, CIoU box loss, BCE objectness and class losses.

Targets are one (n, 6) tensor for the batch, rows ``image index, class, cx, cy, w, h`` in input
pixels (what :func:`perception.data.collate_fn` gives); rows of class -1 are ignore regions
(objects too small or too hidden to label, :mod:`perception.data`).

Assignment, per scale (stride s, anchors (aw, ah) in pixels):

* a ground truth box matches every anchor of the scale whose shape ratio
  ``max(w / aw, aw / w, h / ah, ah / h)`` is below ``anchor_t`` (4: the box parameterisation of
  :mod:`perception.model` can stretch an anchor by at most 4x); in addition each box always
  matches its best anchor by shape IoU over all scales (so a box no anchor fits still trains one);
* a match makes the cell holding the box centre positive, and (``neighbours``) the two adjacent
  cells closest to the centre (left or right, up or down), whose predictions can still reach
  it because a centre offset spans (-0.5, 1.5) cells: three positives per match, faster training.

Terms, for the predicted boxes of the positive (image, anchor, cell) entries:

* box: ``1 - CIoU`` (or GIoU) with the target box, averaged over positives;
* objectness: BCE over every prediction of a scale; the target is 0 except at positives, where
  it is ``(1 - iou_ratio) + iou_ratio * IoU`` (the detached IoU of the prediction with its box, the
  largest if several boxes claim the entry); per-scale weights ``balance`` (finer scales have more
  cells, so more negatives per positive: default 4, 1, 0.4 for strides 8, 16, 32; 1, 0.4 for 16, 32);
* ignore regions: a prediction whose decoded box overlaps an ignore region with IoU >=
  ``ignore_iou`` is left out of the objectness term unless it is a positive (YOLOv3's ignore
  rule, applied to the don't-care boxes): the model is not taught to call a visible building
  background because it is a few pixels under the label rule;
* class: BCE of the class logits against one-hot targets (optionally label-smoothed), over
  positives.

Total: ``box * L_box + obj * L_obj + cls * L_cls`` (each summed over scales); every term is a
mean (over positives or over cells), so the loss does not grow with the batch size. The parts
are returned detached for logging.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import nn
import torch.nn.functional as F

from perception.model import DetectorConfig, anchor_tensor


@dataclass(frozen=True)
class LossWeights:
    box: float = 0.05
    obj: float = 1.0
    cls: float = 0.5
    anchor_t: float = 4.0
    iou_ratio: float = 1.0           # objectness target: 1 - r + r * IoU
    balance: tuple[float, ...] | None = None
    label_smoothing: float = 0.0
    box_loss: str = "ciou"           # "ciou" or "giou"
    neighbours: bool = True
    ignore_iou: float = 0.4          # see the module docstring (ignore regions)


def bbox_iou(b1: torch.Tensor, b2: torch.Tensor, kind: str = "ciou", eps: float = 1e-7) -> torch.Tensor:
    """Element-wise IoU / GIoU / CIoU of (n, 4) cx, cy, w, h boxes."""
    (x1, y1, w1, h1), (x2, y2, w2, h2) = b1.unbind(-1), b2.unbind(-1)
    b1x1, b1x2, b1y1, b1y2 = x1 - w1 / 2, x1 + w1 / 2, y1 - h1 / 2, y1 + h1 / 2
    b2x1, b2x2, b2y1, b2y2 = x2 - w2 / 2, x2 + w2 / 2, y2 - h2 / 2, y2 + h2 / 2
    inter = (torch.minimum(b1x2, b2x2) - torch.maximum(b1x1, b2x1)).clamp(min=0) * \
            (torch.minimum(b1y2, b2y2) - torch.maximum(b1y1, b2y1)).clamp(min=0)
    union = w1 * h1 + w2 * h2 - inter + eps
    iou = inter / union
    if kind == "iou":
        return iou
    cw = torch.maximum(b1x2, b2x2) - torch.minimum(b1x1, b2x1)   # enclosing box
    ch = torch.maximum(b1y2, b2y2) - torch.minimum(b1y1, b2y1)
    if kind == "giou":
        c_area = cw * ch + eps
        return iou - (c_area - union) / c_area
    if kind != "ciou":
        raise ValueError(f"bbox_iou: kind must be iou, giou or ciou, got {kind!r}")
    c2 = cw ** 2 + ch ** 2 + eps                                   # enclosing diagonal squared
    rho2 = (x2 - x1) ** 2 + (y2 - y1) ** 2                         # centre distance squared
    v = (4 / math.pi ** 2) * (torch.atan(w2 / (h2 + eps)) - torch.atan(w1 / (h1 + eps))) ** 2
    with torch.no_grad():
        alpha = v / (v - iou + (1 + eps))
    return iou - (rho2 / c2 + v * alpha)


def _shape_iou(wh: torch.Tensor, anchors: torch.Tensor) -> torch.Tensor:
    """(n, k) IoU of centred boxes (n, 2) and anchors (k, 2)."""
    inter = torch.minimum(wh[:, None], anchors[None]).prod(-1)
    return inter / (wh.prod(-1)[:, None] + anchors.prod(-1)[None] - inter)


class YoloLoss(nn.Module):
    """``loss(outputs, targets) -> (total, {"box", "obj", "cls"})``; see the module docstring."""

    def __init__(self, config: DetectorConfig, weights: LossWeights | None = None):
        super().__init__()
        self.config = config
        self.w = weights or LossWeights()
        nl = len(config.strides)
        default_balance = {3: (4.0, 1.0, 0.4), 2: (1.0, 0.4)}[nl]
        self.balance = tuple(self.w.balance) if self.w.balance is not None else default_balance
        if len(self.balance) != nl:
            raise ValueError(f"YoloLoss: {len(self.balance)} balance weights for {nl} scales")
        self.register_buffer("anchors", anchor_tensor(config), persistent=False)   # (nl, na, 2) px

    def build_targets(self, outputs: list[torch.Tensor], targets: torch.Tensor):
        """Per scale: (image, anchor, gy, gx) index tensors, target boxes (cx, cy, w, h) relative
        to their cell in grid units, anchors in grid units, classes."""
        cfg, w = self.config, self.w
        na = cfg.num_anchors
        device = targets.device
        n = targets.shape[0]
        # best anchor by shape over all scales, per target
        flat = self.anchors.view(-1, 2).to(device)
        best = _shape_iou(targets[:, 4:6], flat).argmax(1) if n else torch.zeros(0, dtype=torch.long, device=device)
        result = []
        for i, (out, stride) in enumerate(zip(outputs, cfg.strides)):
            _, _, h, wd, _ = out.shape
            anchors = self.anchors[i].to(device)
            if n == 0:
                e = torch.zeros(0, dtype=torch.long, device=device)
                result.append(((e, e, e, e), torch.zeros(0, 4, device=device), torch.zeros(0, 2, device=device), e))
                continue
            r = targets[None, :, 4:6] / anchors[:, None]                       # (na, n, 2)
            match = torch.maximum(r, 1 / r).max(2).values < w.anchor_t           # (na, n)
            forced = best - i * na
            ok = (forced >= 0) & (forced < na)
            match[forced[ok], torch.nonzero(ok).squeeze(1)] = True
            a_idx, t_idx = torch.nonzero(match, as_tuple=True)
            t = targets[t_idx]
            gxy = t[:, 2:4] / stride                                             # grid units
            gwh = t[:, 4:6] / stride
            cells = [gxy.floor()]
            keep = [torch.ones(len(t), dtype=torch.bool, device=device)]
            if w.neighbours:
                frac = gxy - gxy.floor()
                lim = torch.tensor([wd, h], device=device, dtype=gxy.dtype)
                for dim in (0, 1):
                    lo = frac[:, dim] < 0.5                     # the nearer neighbour: left/up
                    step = torch.where(lo, -1.0, 1.0)
                    c = gxy.floor().clone()
                    c[:, dim] += step
                    cells.append(c)
                    keep.append((c[:, dim] >= 0) & (c[:, dim] < lim[dim]))
            cell = torch.cat(cells)
            sel = torch.cat(keep)
            reps = len(cells)
            a_all = a_idx.repeat(reps)[sel]
            t_all = t.repeat(reps, 1)[sel]
            gxy_all = gxy.repeat(reps, 1)[sel]
            gwh_all = gwh.repeat(reps, 1)[sel]
            cell = cell[sel]
            gx = cell[:, 0].long().clamp_(0, wd - 1)
            gy = cell[:, 1].long().clamp_(0, h - 1)
            box = torch.cat((gxy_all - cell, gwh_all), 1)
            result.append(((t_all[:, 0].long(), a_all, gy, gx), box, anchors[a_all] / stride, t_all[:, 1].long()))
        return result

    def _ignore_mask(self, out: torch.Tensor, level: int, ignore: torch.Tensor) -> torch.Tensor | None:
        """(B, A, H, W) bool: predictions of scale ``level`` over an ignore region (IoU >=
        ``ignore_iou`` of the decoded box with one of its image's ignore boxes), or None."""
        if not ignore.numel():
            return None
        stride = self.config.strides[level]
        bs, na, h, wd, _ = out.shape
        with torch.no_grad():
            y = out[..., :4].detach().float().sigmoid()
            gy, gx = torch.meshgrid(torch.arange(h, device=out.device), torch.arange(wd, device=out.device), indexing="ij")
            grid = torch.stack((gx, gy), -1).to(y.dtype)
            xy = (y[..., :2] * 2 - 0.5 + grid) * stride
            wh = (y[..., 2:4] * 2) ** 2 * self.anchors[level].to(out.device).view(1, na, 1, 1, 2)
            p1, p2 = xy - wh / 2, xy + wh / 2                                   # (B, A, H, W, 2)
            mask = torch.zeros(out.shape[:4], dtype=torch.bool, device=out.device)
            img = ignore[:, 0].long()
            for b in img.unique().tolist():
                g = ignore[img == b, 2:6]
                g1, g2 = g[:, :2] - g[:, 2:] / 2, g[:, :2] + g[:, 2:] / 2       # (k, 2)
                a1, a2 = p1[b].reshape(-1, 1, 2), p2[b].reshape(-1, 1, 2)
                inter = (torch.minimum(a2, g2) - torch.maximum(a1, g1)).clamp(min=0).prod(-1)
                area_p = (a2 - a1).prod(-1)
                area_g = (g2 - g1).prod(-1)
                iou = inter / (area_p + area_g - inter + 1e-9)
                mask[b] = (iou.max(1).values >= self.w.ignore_iou).view(na, h, wd)
        return mask

    def forward(self, outputs: list[torch.Tensor], targets: torch.Tensor):
        cfg, w = self.config, self.w
        device = outputs[0].device
        targets = targets.to(device=device, dtype=torch.float32)
        ignore = targets[targets[:, 1] < 0]
        targets = targets[targets[:, 1] >= 0]
        lbox = torch.zeros((), device=device)
        lobj = torch.zeros((), device=device)
        lcls = torch.zeros((), device=device)
        nc = cfg.num_classes
        pos_t, neg_t = 1.0 - 0.5 * w.label_smoothing, 0.5 * w.label_smoothing
        for i, (out, (idx, tbox, anc, tcls)) in enumerate(zip(outputs, self.build_targets(outputs, targets))):
            b, a, gy, gx = idx
            tobj = torch.zeros(out.shape[:4], device=device, dtype=out.dtype)
            if b.numel():
                ps = out[b, a, gy, gx]                                           # (m, 5 + C)
                pxy = ps[:, :2].sigmoid() * 2 - 0.5
                pwh = (ps[:, 2:4].sigmoid() * 2) ** 2 * anc
                iou = bbox_iou(torch.cat((pxy, pwh), 1), tbox, w.box_loss)
                lbox = lbox + (1.0 - iou).mean()
                score = iou.detach().clamp(min=0).to(tobj.dtype)
                score = (1.0 - w.iou_ratio) + w.iou_ratio * score
                flat_idx = ((b * tobj.shape[1] + a) * tobj.shape[2] + gy) * tobj.shape[3] + gx
                tobj.view(-1).scatter_reduce_(0, flat_idx, score, reduce="amax")
                if nc > 1:
                    tc = torch.full_like(ps[:, 5:], neg_t)
                    tc[torch.arange(len(tcls), device=device), tcls] = pos_t
                    lcls = lcls + F.binary_cross_entropy_with_logits(ps[:, 5:], tc)
            mask = self._ignore_mask(out, i, ignore)
            if mask is None:
                lobj = lobj + F.binary_cross_entropy_with_logits(out[..., 4], tobj) * self.balance[i]
            else:
                keep = (~mask | (tobj > 0)).to(out.dtype)
                lobj = lobj + F.binary_cross_entropy_with_logits(out[..., 4], tobj, weight=keep) * self.balance[i]
        lbox, lobj, lcls = lbox * w.box, lobj * w.obj, lcls * w.cls
        total = lbox + lobj + lcls
        return total, {"box": lbox.detach(), "obj": lobj.detach(), "cls": lcls.detach()}
