"""A compact single-stage YOLO-style detector for buildings in aerial frames, in plain torch.

Architecture (``width`` = 1, ``depth`` = 1; channels scale with ``width``, rounded to 8):

* backbone: a 6x6 stride-4 conv stem (16 ch), then stride-2 stages at strides 8, 16, 32
  (32, 64, 160 ch), each a 3x3 stride-2 conv-BN-act followed by a CSP block of ``depth``
  residual bottlenecks; spatial pyramid pooling (max-pools 5/9/13 as three chained 5x5 pools)
  on the stride-32 map;
* neck: a feature pyramid (top-down, nearest up-sampling, one CSP block per merge), optionally
  with a path-aggregation bottom-up pass (``neck="pan"``, about 1.5 ms more per 416 px frame);
* heads: one 1x1 conv per scale giving, for each of the 3 anchors of that scale, 5 + C numbers:
  ``tx, ty, tw, th, objectness, class logits``.

Sized for one CPU thread: the high-resolution layers (where eager torch spends its time) are
few and narrow; LeakyReLU is the default activation (SiLU costs ~2.5x more per element on CPU).
Run it channels-last (:mod:`perception.detector` does) for the fastest convolutions.

Box parameterisation (bounded, so that an anchor only ever explains boxes within 4x its shape,
which is what the target assignment of :mod:`perception.loss` relies on), for the cell (gx, gy)
of a scale with stride s and an anchor (aw, ah) in input pixels::

    cx = (2 sigmoid(tx) - 0.5 + gx) s      cy = (2 sigmoid(ty) - 0.5 + gy) s
    w  = (2 sigmoid(tw))^2 aw              h  = (2 sigmoid(th))^2 ah

Raw outputs: a list (one per scale, finest first) of tensors (B, A, H, W, 5 + C).
:meth:`YoloDetector.fuse` folds every BatchNorm into its conv for inference.

:class:`DetectorConfig` holds everything that fixes the architecture and its interpretation and
round-trips through JSON (:meth:`DetectorConfig.to_json` / :meth:`DetectorConfig.from_json`).
:func:`kmeans_anchors` fits anchors to the boxes of a YOLO-layout label set.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np
import torch
from torch import nn

from perception.data import label_box_sizes
from perception.types import CLASS_NAMES
from .errors import PerceptionError

# Anchors (w, h) in pixels of a 416 px input, per scale (stride 8, 16, 32), 3 each: detached
# houses are about 10-40 px across at survey altitude, row houses and small apartment blocks
# 40-100 px, apartment and commercial blocks up to ~200 px. A geometric progression from 11 to
# 215 px with mild aspect variation; refit to a data set with :func:`kmeans_anchors`.
DEFAULT_ANCHORS = (
    ((12, 11), (18, 20), (28, 26)),
    ((42, 38), (60, 62), (88, 80)),
    ((124, 116), (170, 150), (220, 210)),
)
# the same range over two scales (strides 16, 32)
DEFAULT_ANCHORS_2 = (
    ((12, 11), (22, 22), (40, 36)),
    ((70, 66), (120, 110), (200, 190)),
)


def default_anchors(strides: Sequence[int]) -> tuple:
    return DEFAULT_ANCHORS if len(strides) == 3 else DEFAULT_ANCHORS_2


class ConfigError(PerceptionError, ValueError):
    """A DetectorConfig that cannot describe a model (one line)."""


@dataclass(frozen=True)
class DetectorConfig:
    """Architecture and interpretation of a detector; JSON-serialisable.

    ``anchors[i]`` are the (w, h) pixel anchors of the scale with stride ``strides[i]`` at the
    input size ``img_size``; ``names`` the class names (their count is the class count).
    """

    names: tuple[str, ...] = CLASS_NAMES
    img_size: int = 416
    width: float = 1.0          # channel multiplier
    depth: int = 1              # residual bottlenecks per CSP block
    strides: tuple[int, ...] = (8, 16, 32)
    anchors: tuple[tuple[tuple[float, float], ...], ...] | None = None  # None: default_anchors(strides)
    act: str = "leaky"          # "leaky" (LeakyReLU 0.1, fastest on CPU) or "silu"
    neck: str = "fpn"           # "fpn" (top-down only, as YOLOv3) or "pan" (FPN + bottom-up path)
    spp: bool = True            # spatial pyramid pooling on the stride-32 features
    base_channels: tuple[int, ...] = (16, 32, 64, 160)  # stride 4 (stem), 8, 16, 32 at width 1

    def __post_init__(self) -> None:
        # normalise containers (JSON gives lists) so that equality and hashing work
        if isinstance(self.names, str):
            raise ConfigError("config: names must be a list of class names, not one string")
        try:
            object.__setattr__(self, "names", tuple(str(n) for n in self.names))
            object.__setattr__(self, "strides", tuple(int(s) for s in self.strides))
            for f, typ in (("img_size", int), ("width", float), ("depth", int)):
                v = getattr(self, f)
                if isinstance(v, bool) or typ(v) != v:
                    raise ValueError(f"{f} {v!r} is not a number of the right kind")
                object.__setattr__(self, f, typ(v))
        except (TypeError, ValueError) as e:
            raise ConfigError(f"config: {e}") from None
        anchors = default_anchors(self.strides) if self.anchors is None else self.anchors
        try:
            anchors = tuple(tuple((float(w), float(h)) for w, h in a) for a in anchors)
        except (TypeError, ValueError):
            raise ConfigError("config: anchors must be lists of (w, h) pairs per scale") from None
        object.__setattr__(self, "anchors", anchors)
        object.__setattr__(self, "base_channels", tuple(int(c) for c in self.base_channels))
        self.validate()

    @property
    def num_classes(self) -> int:
        return len(self.names)

    @property
    def num_anchors(self) -> int:
        return len(self.anchors[0])

    @property
    def num_outputs(self) -> int:
        """Numbers per anchor: 4 box + 1 objectness + C classes."""
        return 5 + self.num_classes

    def validate(self) -> None:
        if not self.names:
            raise ConfigError("config: at least one class name is needed")
        if len(set(self.names)) != len(self.names):
            raise ConfigError(f"config: duplicate class names {list(self.names)}")
        if self.strides not in ((8, 16, 32), (16, 32)):
            raise ConfigError(f"config: strides must be (8, 16, 32) or (16, 32), got {list(self.strides)}")
        if len(self.anchors) != len(self.strides):
            raise ConfigError(f"config: {len(self.anchors)} anchor sets for {len(self.strides)} strides")
        na = {len(a) for a in self.anchors}
        if len(na) != 1 or 0 in na:
            raise ConfigError("config: every scale needs the same (non-zero) number of anchors")
        if any(w <= 0 or h <= 0 or not math.isfinite(w * h) for a in self.anchors for w, h in a):
            raise ConfigError("config: anchors must be positive")
        if self.img_size < 32 or self.img_size % 32:
            raise ConfigError(f"config: img_size must be a multiple of 32 (>= 32), got {self.img_size}")
        if not (0.0 < self.width <= 8.0) or not (1 <= self.depth <= 8):
            raise ConfigError(f"config: width in (0, 8] and depth in 1..8 needed, got {self.width}, {self.depth}")
        if self.act not in ("silu", "leaky"):
            raise ConfigError(f"config: act must be 'silu' or 'leaky', got {self.act!r}")
        if self.neck not in ("fpn", "pan"):
            raise ConfigError(f"config: neck must be 'fpn' or 'pan', got {self.neck!r}")
        if not isinstance(self.spp, bool):
            raise ConfigError(f"config: spp must be true or false, got {self.spp!r}")
        if len(self.base_channels) != 4 or min(self.base_channels) < 1:
            raise ConfigError("config: base_channels needs 4 positive numbers (strides 4, 8, 16, 32)")

    def channels(self) -> tuple[int, ...]:
        """Channels at strides 4, 8, 16, 32 after the width multiplier (multiples of 8)."""
        return tuple(max(8, int(round(c * self.width / 8)) * 8) for c in self.base_channels)

    def to_dict(self) -> dict:
        d = asdict(self)
        d["names"] = list(self.names)
        d["strides"] = list(self.strides)
        d["anchors"] = [[list(wh) for wh in a] for a in self.anchors]
        d["base_channels"] = list(self.base_channels)
        return d

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), sort_keys=True)

    @classmethod
    def from_dict(cls, d: dict) -> "DetectorConfig":
        if not isinstance(d, dict):
            raise ConfigError(f"config: expected a JSON object, got {type(d).__name__}")
        known = set(cls.__dataclass_fields__)
        unknown = sorted(set(d) - known)
        if unknown:
            raise ConfigError(f"config: unknown keys {unknown}")
        try:
            return cls(**d)
        except ConfigError:
            raise
        except (TypeError, ValueError) as e:
            raise ConfigError(f"config: {str(e).splitlines()[0] if str(e) else type(e).__name__}") from None

    @classmethod
    def from_json(cls, text: str) -> "DetectorConfig":
        try:
            d = json.loads(text)
        except (json.JSONDecodeError, TypeError) as e:
            raise ConfigError(f"config: not valid JSON ({e})") from None
        return cls.from_dict(d)

    def with_anchors(self, anchors: Sequence[Sequence[float]]) -> "DetectorConfig":
        """A copy with a flat list of (w, h) anchors (sorted by area) split across the scales."""
        na, nl = self.num_anchors, len(self.strides)
        a = sorted((tuple(map(float, wh)) for wh in anchors), key=lambda wh: wh[0] * wh[1])
        if len(a) != na * nl:
            raise ConfigError(f"config: need {na * nl} anchors, got {len(a)}")
        return replace(self, anchors=tuple(tuple(a[i * na:(i + 1) * na]) for i in range(nl)))


# ---------------------------------------------------------------------------------------------
# building blocks

def _act(name: str) -> nn.Module:
    return nn.SiLU(inplace=True) if name == "silu" else nn.LeakyReLU(0.1, inplace=True)


class ConvBNAct(nn.Module):
    """Conv (no bias) + BatchNorm + activation; :meth:`fuse` folds the BN into the conv."""

    def __init__(self, c_in: int, c_out: int, k: int = 1, s: int = 1, act: str = "leaky", p: int | None = None):
        super().__init__()
        self.conv = nn.Conv2d(c_in, c_out, k, s, k // 2 if p is None else p, bias=False)
        self.bn = nn.BatchNorm2d(c_out, eps=1e-3, momentum=0.03)
        self.act = _act(act)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.act(self.bn(self.conv(x)))

    @torch.no_grad()
    def fuse(self) -> None:
        if isinstance(self.bn, nn.Identity):
            return
        conv, bn = self.conv, self.bn
        std = (bn.running_var + bn.eps).sqrt()
        scale = bn.weight / std
        fused = nn.Conv2d(conv.in_channels, conv.out_channels, conv.kernel_size, conv.stride,
                          conv.padding, bias=True).to(conv.weight.device)
        fused.weight.copy_(conv.weight * scale.reshape(-1, 1, 1, 1))
        fused.bias.copy_(bn.bias - bn.running_mean * scale)
        self.conv, self.bn = fused, nn.Identity()


class Bottleneck(nn.Module):
    def __init__(self, c: int, act: str, shortcut: bool = True):
        super().__init__()
        self.cv1 = ConvBNAct(c, c, 1, 1, act)
        self.cv2 = ConvBNAct(c, c, 3, 1, act)
        self.shortcut = shortcut

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = self.cv2(self.cv1(x))
        return x + y if self.shortcut else y


class CSPBlock(nn.Module):
    """Cross-stage partial block: half the channels go through ``n`` bottlenecks, half bypass;
    the two halves are concatenated and mixed by a 1x1 conv."""

    def __init__(self, c_in: int, c_out: int, n: int, act: str, shortcut: bool = True):
        super().__init__()
        h = max(8, c_out // 2)
        self.cv1 = ConvBNAct(c_in, h, 1, 1, act)
        self.cv2 = ConvBNAct(c_in, h, 1, 1, act)
        self.m = nn.Sequential(*(Bottleneck(h, act, shortcut) for _ in range(n)))
        self.cv3 = ConvBNAct(2 * h, c_out, 1, 1, act)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.cv3(torch.cat((self.m(self.cv1(x)), self.cv2(x)), 1))


class SPP(nn.Module):
    """Spatial pyramid pooling: max-pools 5, 9, 13 (as three chained 5x5 pools), concatenated."""

    def __init__(self, c_in: int, c_out: int, act: str):
        super().__init__()
        h = c_in // 2
        self.cv1 = ConvBNAct(c_in, h, 1, 1, act)
        self.pool = nn.MaxPool2d(5, 1, 2)
        self.cv2 = ConvBNAct(4 * h, c_out, 1, 1, act)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = self.cv1(x)
        p1 = self.pool(x)
        p2 = self.pool(p1)
        return self.cv2(torch.cat((x, p1, p2, self.pool(p2)), 1))


# ---------------------------------------------------------------------------------------------
# the detector

class YoloDetector(nn.Module):
    """Backbone + FPN (or FPN/PAN) neck + one 1x1 head per scale. ``forward(x)`` with x
    (B, 3, S, S) float RGB in [0, 1] (S a multiple of 32) returns a list of raw outputs
    (B, A, S/s, S/s, 5 + C), one per stride in ``config.strides`` (finest first)."""

    def __init__(self, config: DetectorConfig | None = None):
        super().__init__()
        cfg = config or DetectorConfig()
        self.config = cfg
        c0, c1, c2, c3 = cfg.channels()
        n, a = cfg.depth, cfg.act
        self.stem = ConvBNAct(3, c0, 6, 4, a, p=1)                                         # /4
        self.stage8 = nn.Sequential(ConvBNAct(c0, c1, 3, 2, a), CSPBlock(c1, c1, n, a))    # /8
        self.stage16 = nn.Sequential(ConvBNAct(c1, c2, 3, 2, a), CSPBlock(c2, c2, n, a))   # /16
        self.stage32 = nn.Sequential(ConvBNAct(c2, c3, 3, 2, a), CSPBlock(c3, c3, n, a),
                                     *([SPP(c3, c3, a)] if cfg.spp else []))             # /32
        self.up = nn.Upsample(scale_factor=2, mode="nearest")
        self.three = len(cfg.strides) == 3
        self.pan = cfg.neck == "pan"
        # FPN, top-down
        self.lat5 = ConvBNAct(c3, c2, 1, 1, a)
        self.td4 = CSPBlock(2 * c2, c2, n, a, shortcut=False)
        if self.three:
            self.lat4 = ConvBNAct(c2, c1, 1, 1, a)
            self.td3 = CSPBlock(2 * c1, c1, n, a, shortcut=False)
        # PAN, bottom-up
        if self.pan:
            if self.three:
                self.down3 = ConvBNAct(c1, c1, 3, 2, a)
                self.bu4 = CSPBlock(2 * c1, c2, n, a, shortcut=False)
            self.down4 = ConvBNAct(c2, c2, 3, 2, a)
            self.bu5 = CSPBlock(2 * c2, c3, n, a, shortcut=False)
        head_in = ([c1] if self.three else []) + [c2, c3]
        no = cfg.num_anchors * cfg.num_outputs
        self.heads = nn.ModuleList(nn.Conv2d(c, no, 1) for c in head_in)
        self._init_heads()

    def _init_heads(self) -> None:
        cfg = self.config
        with torch.no_grad():
            for head, s in zip(self.heads, cfg.strides):
                # priors: about 8 objects per image at each scale, classes uniform
                b = head.bias.view(cfg.num_anchors, cfg.num_outputs)
                b[:, 4] = math.log(8 / (cfg.num_anchors * (cfg.img_size / s) ** 2))
                b[:, 5:] = math.log(1.0 / max(cfg.num_classes, 2))

    def forward(self, x: torch.Tensor) -> list[torch.Tensor]:
        f3 = self.stage8(self.stem(x))
        f4 = self.stage16(f3)
        f5 = self.stage32(f4)
        l5 = self.lat5(f5)
        p4 = self.td4(torch.cat((self.up(l5), f4), 1))
        if self.three:
            l4 = self.lat4(p4)
            p3 = self.td3(torch.cat((self.up(l4), f3), 1))
            if self.pan:
                n4 = self.bu4(torch.cat((self.down3(p3), l4), 1))
                feats = [p3, n4, self.bu5(torch.cat((self.down4(n4), l5), 1))]
            else:
                feats = [p3, p4, f5]
        elif self.pan:
            feats = [p4, self.bu5(torch.cat((self.down4(p4), l5), 1))]
        else:
            feats = [p4, f5]
        na, no = self.config.num_anchors, self.config.num_outputs
        out = []
        for f, head in zip(feats, self.heads):
            y = head(f)
            b, _, h, w = y.shape
            out.append(y.view(b, na, no, h, w).permute(0, 1, 3, 4, 2).contiguous())
        return out

    def fuse(self) -> "YoloDetector":
        """Fold BatchNorm into the convs, in place (inference only: do not train it after)."""
        for m in self.modules():
            if isinstance(m, ConvBNAct):
                m.fuse()
        self.fused = True
        return self


def build_model(config: DetectorConfig | None = None) -> YoloDetector:
    return YoloDetector(config or DetectorConfig())


def count_parameters(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())


def anchor_tensor(config: DetectorConfig) -> torch.Tensor:
    """(nl, na, 2) anchors in pixels."""
    return torch.tensor(config.anchors, dtype=torch.float32)


# ---------------------------------------------------------------------------------------------
# anchors from data

def _wh_iou(wh: np.ndarray, anchors: np.ndarray) -> np.ndarray:
    """IoU of (n, 2) boxes and (k, 2) anchors sharing a centre."""
    inter = np.minimum(wh[:, None, 0], anchors[None, :, 0]) * np.minimum(wh[:, None, 1], anchors[None, :, 1])
    return inter / (wh[:, None].prod(-1) + anchors[None].prod(-1) - inter)


def kmeans_wh(wh: np.ndarray, k: int = 9, iters: int = 300, seed: int = 0) -> np.ndarray:
    """k-means (YOLOv2 style, distance 1 - IoU, k-means++ seeding) of (n, 2) box sizes; returns
    (k, 2) centres sorted by area. Fewer distinct boxes than k: the sizes are repeated."""
    wh = np.asarray(wh, dtype=np.float64).reshape(-1, 2)
    wh = wh[(wh > 0).all(1)]
    if len(wh) == 0:
        raise ValueError("kmeans_wh: no boxes")
    rng = np.random.default_rng(seed)
    if len(np.unique(wh, axis=0)) < k:
        c = np.resize(np.unique(wh, axis=0), (k, 2))
        return c[np.argsort(c.prod(1), kind="stable")]
    centres = [wh[rng.integers(len(wh))]]
    for _ in range(1, k):
        d = (1 - _wh_iou(wh, np.array(centres))).min(1) ** 2
        centres.append(wh[rng.choice(len(wh), p=d / d.sum())] if d.sum() > 0 else wh[rng.integers(len(wh))])
    c = np.array(centres)
    assign = None
    for _ in range(iters):
        new = _wh_iou(wh, c).argmax(1)
        if assign is not None and (new == assign).all():
            break
        assign = new
        for j in range(k):
            if (assign == j).any():
                c[j] = np.median(wh[assign == j], axis=0)
    return c[np.argsort(c.prod(1), kind="stable")]


def kmeans_anchors(data: str | Path | Iterable[tuple[float, float]], k: int = 9, img_size: int = 416,
                   split: str = "train", seed: int = 0) -> list[tuple[float, float]]:
    """Anchors (w, h) in pixels of an ``img_size`` letterboxed input, by k-means over a YOLO
    data set's label files (``data``: the data set directory or its dataset.yaml; the images'
    sizes are read from their headers) or over an iterable of (w, h) pixel sizes.
    Use with :meth:`DetectorConfig.with_anchors`."""
    if isinstance(data, (str, Path)):
        wh = label_box_sizes(data, split=split, img_size=img_size)
    else:
        wh = np.asarray(list(data), dtype=np.float64).reshape(-1, 2)
    c = kmeans_wh(wh, k=k, seed=seed)
    return [(round(float(w), 1), round(float(h), 1)) for w, h in c]


def anchor_fit(config: DetectorConfig, wh: np.ndarray, thr: float = 4.0) -> float:
    """Share of (n, 2) pixel box sizes that some anchor can explain (shape ratio < ``thr``)."""
    wh = np.asarray(wh, dtype=np.float64).reshape(-1, 2)
    if len(wh) == 0:
        return 1.0
    a = np.array([wh_ for s in config.anchors for wh_ in s])
    r = wh[:, None] / a[None]
    worst = np.maximum(r, 1 / r).max(2)
    return float((worst.min(1) < thr).mean())
