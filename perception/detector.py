"""Run a trained detector on camera frames: ``Detector(weights).detect(image) -> [Detection]``.

``detect`` letterboxes a uint8 H x W x 3 frame to the model's input size, runs the (BatchNorm-
fused, channels-last) model under ``torch.inference_mode``, decodes with class-aware NMS and maps
the boxes back to the frame's pixels. Frames are BGR by default (OpenCV's order, what
``cv2.imread`` gives); pass ``channels="rgb"`` for RGB frames such as the simulator's
``CameraFrame.rgb``. ``threads`` sets torch's intra-op thread count, which is process-wide.
"""

from __future__ import annotations

import copy
import time
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import cv2
import numpy as np
import torch

from perception.data import letterbox, unletterbox_boxes
from perception.model import DetectorConfig, YoloDetector
from perception.nms import decode
from perception.weights import WeightsFile, load_model, operating_conf

# BGR drawing colours per class index (sparse, medium, dense, commercial, then cycling)
_COLOURS = ((80, 200, 80), (0, 200, 255), (40, 40, 230), (230, 120, 30), (200, 80, 200), (160, 160, 160))


@dataclass(frozen=True)
class Detection:
    x1: float
    y1: float
    x2: float
    y2: float
    score: float
    cls: int
    name: str

    @property
    def box(self) -> tuple[float, float, float, float]:
        return (self.x1, self.y1, self.x2, self.y2)

    @property
    def center(self) -> tuple[float, float]:
        return ((self.x1 + self.x2) / 2, (self.y1 + self.y2) / 2)

    @property
    def width(self) -> float:
        return self.x2 - self.x1

    @property
    def height(self) -> float:
        return self.y2 - self.y1


class Detector:
    """``Detector(weights_path)`` or ``Detector(model=m, config=c)``; see the module docstring.

    ``conf``: the score threshold (objectness x class probability; default the weights file's
    operating threshold, :func:`perception.weights.operating_conf`, else 0.25); ``iou``: the NMS overlap
    threshold; ``max_det``: detections per frame at most; ``jit``: run the single-frame input
    through a frozen TorchScript trace of the fused model (checked against the eager model at
    load; the eager ``model`` otherwise, and for any other input shape)."""

    def __init__(self, weights: str | Path | None = None, *, model: YoloDetector | None = None,
                 config: DetectorConfig | None = None, conf: float | None = None, iou: float = 0.5,
                 threads: int | None = 1, max_det: int = 300, channels: str = "bgr", jit: bool = True):
        if (weights is None) == (model is None):
            raise ValueError("Detector: give either a weights path or a model (with its config)")
        self.weights: WeightsFile | None = None
        if weights is not None:
            model, self.weights = load_model(weights)
            config = self.weights.config
        else:
            config = config or getattr(model, "config", None)
            if config is None:
                raise ValueError("Detector: a model needs its DetectorConfig")
            model = copy.deepcopy(model)            # never fuse or move the caller's model
        if channels not in ("bgr", "rgb"):
            raise ValueError(f"Detector: channels must be 'bgr' or 'rgb', got {channels!r}")
        self.config = config
        conf = operating_conf(self.weights) if conf is None else conf
        self.conf, self.iou, self.max_det, self.channels = float(conf), float(iou), int(max_det), channels
        if threads is not None:
            torch.set_num_threads(int(threads))
        self.model = model.cpu().eval().fuse().to(memory_format=torch.channels_last)
        self._traced = None
        if jit:      # a frozen TorchScript trace for the one input shape detect() uses: ~20 % faster
            try:
                ex = torch.zeros(1, 3, config.img_size, config.img_size).contiguous(memory_format=torch.channels_last)
                with warnings.catch_warnings(), torch.inference_mode(False), torch.no_grad():
                    warnings.simplefilter("ignore")
                    self._traced = torch.jit.freeze(torch.jit.trace(self.model, ex))
                    ref, got = self.model(ex), self._traced(ex)
                if len(ref) != len(got) or not all(torch.allclose(a, b, atol=1e-4) for a, b in zip(ref, got)):
                    self._traced = None
            except Exception:       # tracing is an optimisation only
                self._traced = None
        self.last_timing: dict = {}

    @property
    def names(self) -> tuple[str, ...]:
        return self.config.names

    def preprocess(self, image: np.ndarray, channels: str | None = None):
        """-> (input (1, 3, S, S) float channels-last RGB, ratio, pad)."""
        if not isinstance(image, np.ndarray) or image.ndim != 3 or image.shape[2] not in (3, 4) \
                or image.dtype != np.uint8 or min(image.shape[:2]) < 1:
            raise ValueError("Detector: expected a uint8 H x W x 3 image, got "
                             f"{getattr(image, 'dtype', type(image).__name__)} {getattr(image, 'shape', '')}")
        image = image[..., :3]
        lb, ratio, pad = letterbox(np.ascontiguousarray(image), self.config.img_size)
        if (channels or self.channels) == "bgr":
            lb = cv2.cvtColor(lb, cv2.COLOR_BGR2RGB)
        x = torch.from_numpy(lb).permute(2, 0, 1)[None]          # a channels-last view, no copy
        return x.float().mul_(1 / 255), ratio, pad

    def detect(self, image: np.ndarray, channels: str | None = None) -> list[Detection]:
        """Detections in ``image`` pixels, by decreasing score."""
        t0 = time.perf_counter()
        x, ratio, pad = self.preprocess(image, channels)
        t1 = time.perf_counter()
        with torch.inference_mode():
            fast = self._traced is not None and x.shape[0] == 1 and x.shape[2:] == (self.config.img_size,) * 2
            out = list(self._traced(x)) if fast else self.model(x)
            t2 = time.perf_counter()
            d = decode(out, self.config, self.conf, self.iou, self.max_det)[0]
        boxes = unletterbox_boxes(d[:, :4], ratio, pad, image.shape[:2]).tolist()
        scores, classes = d[:, 4].tolist(), d[:, 5].long().tolist()
        names = self.config.names
        dets = [Detection(b[0], b[1], b[2], b[3], s, c, names[c] if 0 <= c < len(names) else str(c))
                for b, s, c in zip(boxes, scores, classes)]
        t3 = time.perf_counter()
        self.last_timing = {"preprocess_ms": (t1 - t0) * 1e3, "model_ms": (t2 - t1) * 1e3,
                            "postprocess_ms": (t3 - t2) * 1e3, "total_ms": (t3 - t0) * 1e3}
        return dets

    __call__ = detect

    def draw(self, image: np.ndarray, detections: Sequence[Detection], thickness: int = 2,
             labels: bool = True) -> np.ndarray:
        """A copy of ``image`` with the boxes and ``name score`` labels (Hershey font). Colours are
        BGR; they are the same whichever order the image is in (only the hues swap)."""
        out = np.ascontiguousarray(image[..., :3]).copy()
        h, w = out.shape[:2]
        font, scale = cv2.FONT_HERSHEY_SIMPLEX, max(0.35, min(h, w) / 1200)
        for d in detections:
            c = _COLOURS[d.cls % len(_COLOURS)]
            p1 = (int(round(d.x1)), int(round(d.y1)))
            p2 = (int(round(d.x2)), int(round(d.y2)))
            cv2.rectangle(out, p1, p2, c, thickness, cv2.LINE_AA)
            if labels:
                text = f"{d.name} {d.score:.2f}"
                (tw, th), base = cv2.getTextSize(text, font, scale, 1)
                top = p1[1] - th - base - 2
                if top < 0:                                   # no room above: label inside the box
                    top = p1[1]
                cv2.rectangle(out, (p1[0], top), (p1[0] + tw + 2, top + th + base + 2), c, -1)
                cv2.putText(out, text, (p1[0] + 1, top + th + 1), font, scale, (255, 255, 255), 1, cv2.LINE_AA)
        return out


def benchmark(detector: Detector, image: np.ndarray | None = None, runs: int = 50, warmup: int = 5) -> dict:
    """Median / min milliseconds of the model alone and of the whole ``detect`` call."""
    if image is None:
        image = np.random.default_rng(0).integers(0, 255, (detector.config.img_size, detector.config.img_size, 3), dtype=np.uint8)
    model_ms, total_ms = [], []
    for i in range(warmup + runs):
        detector.detect(image)
        if i >= warmup:
            model_ms.append(detector.last_timing["model_ms"])
            total_ms.append(detector.last_timing["total_ms"])
    return {"model_ms_median": float(np.median(model_ms)), "model_ms_min": float(np.min(model_ms)),
            "detect_ms_median": float(np.median(total_ms)), "detect_ms_min": float(np.min(total_ms)),
            "threads": torch.get_num_threads(), "img_size": detector.config.img_size}
