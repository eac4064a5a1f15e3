"""Data sets in the YOLO layout, letterboxing and training augmentation.

Layout (the usual one)::

    DATA/dataset.yaml            train: images/train   val: images/val   names: [...]
    DATA/images/<split>/*.jpg|png
    DATA/labels/<split>/*.txt    one object per line: "cls cx cy w h", normalised to [0, 1]

``dataset.yaml`` (or ``data.yaml``) is optional: without it the splits are the folders under
``images/``. Its keys: ``path`` (root, relative to the yaml's folder; default that folder),
``train`` / ``val`` / ``test`` (an image folder or a list of them, relative to the root, or a
split name under ``images/``), ``names`` (a list, or a mapping index -> name) and ``nc``. It is
read with PyYAML when that is installed, else by :func:`parse_simple_yaml` (the flat subset
above). A label line with more than 5 numbers is a YOLO segment (polygon) and becomes its box; a
missing label file is an image without objects, but a split none of whose images has a label
file is refused (:class:`YoloDataset`): that is labels in the wrong place (say ``x.txt`` beside
``images/train/x.jpg``, a common export), which would otherwise train as all background. An
image without objects in a labelled split has an empty ``.txt`` (as the simulator writes).

Ignore regions ("don't care" boxes: objects that are there but too small or too hidden to be
labelled; :class:`scmp_sim.datagen.settings.LabelRule`) live in ``DATA/ignore/<split>/*.txt`` in
the label format (a folder other YOLO tools skip); a missing file or folder means none. They
travel with the targets as rows of class -1 (through the same augmentation): the loss does not
push objectness to 0 on predictions over them, and the evaluation counts a detection on one
neither as a hit nor as a false alarm (COCO's crowd rule).

:class:`YoloDataset` items are ``(image, targets, info)``: the image letterboxed to the model
size as a uint8 (3, S, S) RGB tensor (divide by 255 for the model), targets (n, 5) float
``cls, cx, cy, w, h`` in the letterboxed image's pixels (class -1: an ignore region), and info ``{"path", "shape" (h, w of
the original), "ratio", "pad" (x, y)}``; :func:`collate_fn` batches them (targets gain the
image index as their first column). Training augmentation (:class:`Augment`): random scale and
translation (one resize + paste), HSV jitter, horizontal flips; vertical flips and 90 degree
rotations are off by default (valid for nadir frames, not for the oblique gimbal views). The
random draws of item ``i`` in epoch ``e`` come from ``numpy.random.default_rng((seed, e, i))``,
so a run is reproducible and a resumed run sees the same augmentations as an uninterrupted one.
"""

from __future__ import annotations

import re
import struct
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import cv2
import numpy as np
import torch
from torch.utils.data import Dataset
from .errors import PerceptionError

IMAGE_EXTS = (".jpg", ".jpeg", ".png", ".bmp", ".tif", ".tiff", ".webp")
PAD_VALUE = 114


class DatasetError(PerceptionError, ValueError):
    """A data set that cannot be read: missing folder, bad yaml, malformed label line (one line,
    naming the file)."""


# ---------------------------------------------------------------------------------------------
# dataset.yaml

def _scalar(v: str):
    v = v.strip()
    if len(v) >= 2 and v[0] == v[-1] and v[0] in "'\"":
        return v[1:-1]
    if re.fullmatch(r"[-+]?\d+", v):
        return int(v)
    if re.fullmatch(r"[-+]?(\d+\.\d*|\.\d+|\d+)([eE][-+]?\d+)?", v):
        return float(v)
    if v in ("null", "~", ""):
        return None
    if v in ("true", "True"):
        return True
    if v in ("false", "False"):
        return False
    return v


def _strip_comment(line: str) -> str:
    out, quote = [], None
    for i, ch in enumerate(line):
        if quote:
            if ch == quote:
                quote = None
        elif ch in "'\"":
            quote = ch
        elif ch == "#" and (i == 0 or line[i - 1].isspace()):
            break
        out.append(ch)
    return "".join(out).rstrip()


def _flow_list(v: str) -> list:
    inner = v.strip()[1:-1].strip()
    return [_scalar(x) for x in inner.split(",")] if inner else []


def parse_simple_yaml(text: str, source: str = "yaml") -> dict:
    """The YAML subset of data set files: top-level ``key: value`` lines, ``[a, b]`` flow lists,
    and one level of block lists (``- item``) or mappings (``0: name``) under a key."""
    result: dict = {}
    key = None
    for lineno, raw in enumerate(text.splitlines(), 1):
        line = _strip_comment(raw)
        if not line.strip() or line.strip() == "---":
            continue
        indented = line[0] in " \t"
        s = line.strip()
        if not indented:
            m = re.fullmatch(r"([^:]+?)\s*:\s*(.*)", s)
            if not m:
                raise DatasetError(f"{source}:{lineno}: expected 'key: value', got {s!r}")
            key, v = m.group(1).strip().strip("'\""), m.group(2)
            if v.startswith("["):
                if not v.endswith("]"):
                    raise DatasetError(f"{source}:{lineno}: unterminated list")
                result[key] = _flow_list(v)
            else:
                result[key] = _scalar(v) if v else None
            continue
        if key is None:
            raise DatasetError(f"{source}:{lineno}: indented line before any key")
        cur = result.get(key)
        if s.startswith("- ") or s == "-":
            if cur is None:
                cur = result[key] = []
            if not isinstance(cur, list):
                raise DatasetError(f"{source}:{lineno}: list item under a non-list key {key!r}")
            cur.append(_scalar(s[1:]))
        else:
            m = re.fullmatch(r"([^:]+?)\s*:\s*(.*)", s)
            if not m:
                raise DatasetError(f"{source}:{lineno}: expected 'key: value' under {key!r}, got {s!r}")
            if cur is None:
                cur = result[key] = {}
            if not isinstance(cur, dict):
                raise DatasetError(f"{source}:{lineno}: mapping entry under a non-mapping key {key!r}")
            cur[_scalar(m.group(1))] = _scalar(m.group(2))
    return result


def read_dataset_yaml(path: str | Path) -> dict:
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as e:
        raise DatasetError(f"{path}: cannot read ({e.strerror or e})") from None
    try:
        import yaml  # lazy: PyYAML is optional (else the built-in parser below)
    except ImportError:
        return parse_simple_yaml(text, str(path))
    try:
        d = yaml.safe_load(text)
    except yaml.YAMLError as e:
        raise DatasetError(f"{path}: not valid YAML ({str(e).splitlines()[0]})") from None
    if not isinstance(d, dict):
        raise DatasetError(f"{path}: expected a mapping at the top level")
    return d


@dataclass(frozen=True)
class DatasetSpec:
    root: Path
    yaml: Path | None
    splits: dict            # split name -> list of image folders
    names: tuple[str, ...] | None


def _names(v, source) -> tuple[str, ...] | None:
    if v is None:
        return None
    if isinstance(v, dict):
        try:
            keys = sorted(int(k) for k in v)
        except (TypeError, ValueError):
            raise DatasetError(f"{source}: names mapping needs integer keys") from None
        if keys != list(range(len(keys))):
            raise DatasetError(f"{source}: names mapping keys must be 0..{len(keys) - 1}")
        return tuple(str(v[k] if k in v else v[str(k)]) for k in keys)
    if isinstance(v, (list, tuple)):
        return tuple(str(x) for x in v)
    raise DatasetError(f"{source}: names must be a list or a mapping")


def resolve_dataset(data: str | Path) -> DatasetSpec:
    """The splits and class names of a data set directory or of its yaml file."""
    data = Path(data)
    if not data.exists():
        raise DatasetError(f"{data}: no such data set (directory or yaml file)")
    yml = None
    if data.is_dir():
        for name in ("dataset.yaml", "data.yaml", "dataset.yml", "data.yml"):
            if (data / name).is_file():
                yml = data / name
                break
        root = data
    else:
        yml = data
        root = data.parent
    splits: dict = {}
    names = None
    if yml is not None:
        d = read_dataset_yaml(yml)
        if d.get("path"):
            p = Path(str(d["path"]))
            root = p if p.is_absolute() else (yml.parent / p)
        names = _names(d.get("names"), yml)
        nc = d.get("nc")
        if names is not None and nc is not None and int(nc) != len(names):
            raise DatasetError(f"{yml}: nc {nc} but {len(names)} names")
        for split in ("train", "val", "test"):
            v = d.get(split)
            if v is None:
                continue
            dirs = []
            for item in (v if isinstance(v, list) else [v]):
                p = Path(str(item))
                cand = [p] if p.is_absolute() else [root / p, root / "images" / p]
                found = next((c for c in cand if c.is_dir()), None)
                if found is None:
                    raise DatasetError(f"{yml}: {split} folder {item} not found under {root}")
                dirs.append(found)
            splits[split] = dirs
    else:
        img = root / "images"
        if not img.is_dir():
            raise DatasetError(f"{root}: no dataset.yaml and no images/ folder")
        for sub in sorted(img.iterdir()):
            if sub.is_dir():
                splits[sub.name] = [sub]
        if not splits:
            raise DatasetError(f"{root}: images/ has no split folders (images/train, images/val)")
    return DatasetSpec(root=root, yaml=yml, splits=splits, names=names)


def image_files(folders: Sequence[Path]) -> list[Path]:
    files = []
    for f in folders:
        files.extend(p for p in Path(f).rglob("*") if p.suffix.lower() in IMAGE_EXTS and p.is_file())
    return sorted(files)


def _beside_images(image: Path, folder: str, fallback_suffix: str) -> Path:
    """images/.../x.jpg -> <folder>/.../x.txt (the last 'images' component replaced)."""
    parts = list(image.parts)
    for i in range(len(parts) - 2, -1, -1):
        if parts[i] == "images":
            parts[i] = folder
            return Path(*parts).with_suffix(".txt")
    return image.with_suffix(fallback_suffix)


def label_path(image: Path) -> Path:
    """images/.../x.jpg -> labels/.../x.txt (the last 'images' component becomes 'labels')."""
    return _beside_images(image, "labels", ".txt")


def ignore_path(image: Path) -> Path:
    """images/.../x.jpg -> ignore/.../x.txt (the ignore regions' file; see the module docstring)."""
    return _beside_images(image, "ignore", ".ignore.txt")


def read_labels(path: Path, num_classes: int | None = None) -> np.ndarray:
    """(n, 5) float32 ``cls, cx, cy, w, h`` (normalised); a missing file gives (0, 5)."""
    path = Path(path)
    if not path.exists():
        return np.zeros((0, 5), np.float32)
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as e:
        raise DatasetError(f"{path}: cannot read label file ({type(e).__name__})") from None
    rows = []
    for lineno, line in enumerate(text.splitlines(), 1):
        s = line.split()
        if not s:
            continue
        try:
            v = [float(x) for x in s]
        except ValueError:
            raise DatasetError(f"{path}:{lineno}: not numbers: {line.strip()[:60]!r}") from None
        if not all(np.isfinite(v)):
            raise DatasetError(f"{path}:{lineno}: non-finite value")
        if len(v) == 5:
            c, cx, cy, w, h = v
        elif len(v) >= 7 and len(v) % 2 == 1:           # segment: cls x1 y1 x2 y2 ...
            xy = np.array(v[1:]).reshape(-1, 2)
            lo, hi = xy.min(0), xy.max(0)
            c, (cx, cy), (w, h) = v[0], (lo + hi) / 2, hi - lo
        else:
            raise DatasetError(f"{path}:{lineno}: expected 'cls cx cy w h', got {len(v)} numbers")
        if c != int(c) or c < 0 or (num_classes is not None and c >= num_classes):
            raise DatasetError(f"{path}:{lineno}: class {s[0]} not in 0..{(num_classes or 1) - 1}")
        if w <= 0 or h <= 0 or min(cx, cy) < -0.01 or max(cx, cy) > 1.01 or max(w, h) > 1.02:
            raise DatasetError(f"{path}:{lineno}: box outside [0, 1] or empty: {line.strip()[:60]!r}")
        rows.append((c, cx, cy, w, h))
    return np.array(rows, np.float32).reshape(-1, 5)


def image_size(path: Path) -> tuple[int, int]:
    """(width, height) from a PNG or JPEG header without decoding; other formats are decoded."""
    path = Path(path)
    try:
        with open(path, "rb") as f:
            head = f.read(26)
            if head[:8] == b"\x89PNG\r\n\x1a\n" and head[12:16] == b"IHDR":
                w, h = struct.unpack(">II", head[16:24])
                return int(w), int(h)
            if head[:2] == b"\xff\xd8":
                f.seek(2)
                while True:
                    b = f.read(1)
                    while b and b != b"\xff":
                        b = f.read(1)
                    while b == b"\xff":
                        b = f.read(1)
                    if not b:
                        break
                    marker = b[0]
                    if marker in (0xD8, 0x01) or 0xD0 <= marker <= 0xD7:
                        continue
                    seg = f.read(2)
                    if len(seg) < 2:
                        break
                    length = struct.unpack(">H", seg)[0]
                    if 0xC0 <= marker <= 0xCF and marker not in (0xC4, 0xC8, 0xCC):
                        data = f.read(5)
                        h, w = struct.unpack(">HH", data[1:5])
                        return int(w), int(h)
                    f.seek(length - 2, 1)
    except (OSError, struct.error):
        pass
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise DatasetError(f"{path}: cannot read image")
    return int(img.shape[1]), int(img.shape[0])


def label_box_sizes(data: str | Path, split: str = "train", img_size: int = 416) -> np.ndarray:
    """(n, 2) pixel sizes of the labelled boxes of a split after letterboxing to ``img_size``."""
    spec = resolve_dataset(data)
    if split not in spec.splits:
        raise DatasetError(f"{data}: no split {split!r} (have {sorted(spec.splits)})")
    out = []
    for img in image_files(spec.splits[split]):
        lab = read_labels(label_path(img))
        if len(lab):
            w, h = image_size(img)
            r = img_size / max(w, h)
            out.append(lab[:, 3:5] * np.array([w, h]) * r)
    return np.concatenate(out) if out else np.zeros((0, 2))


# ---------------------------------------------------------------------------------------------
# geometry

def place(img: np.ndarray, size: int, ratio: float, offset: tuple[float, float]) -> np.ndarray:
    """Resize ``img`` by ``ratio`` and paste it at ``offset`` (x, y; rounded) onto a size x size
    canvas of PAD_VALUE, cropping what falls outside."""
    h0, w0 = img.shape[:2]
    nw, nh = max(1, int(round(w0 * ratio))), max(1, int(round(h0 * ratio)))
    if (nw, nh) != (w0, h0):
        # area averaging only where linear would alias badly (it costs ~6x more)
        interp = cv2.INTER_AREA if ratio < 0.5 else cv2.INTER_LINEAR
        img = cv2.resize(img, (nw, nh), interpolation=interp)
    canvas = np.full((size, size, img.shape[2]), PAD_VALUE, np.uint8)
    ox, oy = int(round(offset[0])), int(round(offset[1]))
    x0, y0 = max(ox, 0), max(oy, 0)
    x1, y1 = min(ox + nw, size), min(oy + nh, size)
    if x1 > x0 and y1 > y0:
        canvas[y0:y1, x0:x1] = img[y0 - oy:y1 - oy, x0 - ox:x1 - ox]
    return canvas


def letterbox(img: np.ndarray, size: int) -> tuple[np.ndarray, float, tuple[int, int]]:
    """Scale the long side to ``size`` and centre on a square PAD_VALUE canvas.
    Returns (image, ratio, (pad_x, pad_y)): input pixel = original pixel * ratio + pad."""
    h0, w0 = img.shape[:2]
    r = size / max(h0, w0)
    pad = ((size - int(round(w0 * r))) // 2, (size - int(round(h0 * r))) // 2)
    return place(img, size, r, pad), r, pad


def unletterbox_boxes(boxes: np.ndarray | torch.Tensor, ratio: float, pad: tuple[float, float],
                      shape: tuple[int, int]):
    """xyxy boxes in letterboxed pixels -> original image pixels (clipped to ``shape`` = (h, w))."""
    b = boxes.clone() if isinstance(boxes, torch.Tensor) else np.array(boxes, dtype=np.float32, copy=True)
    b[..., [0, 2]] = (b[..., [0, 2]] - pad[0]) / ratio
    b[..., [1, 3]] = (b[..., [1, 3]] - pad[1]) / ratio
    h, w = shape
    if isinstance(b, torch.Tensor):
        b[..., [0, 2]] = b[..., [0, 2]].clamp(0, w)
        b[..., [1, 3]] = b[..., [1, 3]].clamp(0, h)
    else:
        b[..., [0, 2]] = b[..., [0, 2]].clip(0, w)
        b[..., [1, 3]] = b[..., [1, 3]].clip(0, h)
    return b


# ---------------------------------------------------------------------------------------------
# the data set

@dataclass(frozen=True)
class Augment:
    """Training augmentation; probabilities and ranges. ``Augment.none()`` switches all off."""

    scale: float = 0.25        # size factor in [1 - scale, 1 + scale]
    translate: float = 0.1     # shift up to this fraction of the input size, each axis
    hsv_h: float = 0.015       # hue gain range (fraction of the hue circle)
    hsv_s: float = 0.5         # saturation gain range
    hsv_v: float = 0.3         # value gain range
    hflip: float = 0.5
    vflip: float = 0.0         # nadir-only
    rot90: float = 0.0         # nadir-only
    min_visible: float = 0.3   # a box cut by the border is kept if this share of it is visible

    @staticmethod
    def none() -> "Augment":
        return Augment(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


def hsv_jitter(img: np.ndarray, rng: np.random.Generator, h: float, s: float, v: float) -> np.ndarray:
    if h == s == v == 0:
        return img
    g = rng.uniform(-1, 1, 3) * (h, s, v) + 1
    hue, sat, val = cv2.split(cv2.cvtColor(img, cv2.COLOR_BGR2HSV))
    x = np.arange(256, dtype=np.float32)
    lut_h = ((x * g[0]) % 180).astype(np.uint8)
    lut_s = np.clip(x * g[1], 0, 255).astype(np.uint8)
    lut_v = np.clip(x * g[2], 0, 255).astype(np.uint8)
    hsv = cv2.merge((cv2.LUT(hue, lut_h), cv2.LUT(sat, lut_s), cv2.LUT(val, lut_v)))
    return cv2.cvtColor(hsv, cv2.COLOR_HSV2BGR)


class YoloDataset(Dataset):
    """One split of a YOLO-layout data set; see the module docstring for items and layout."""

    def __init__(self, data: str | Path, split: str = "train", img_size: int = 416, augment: bool = False,
                 aug: Augment | None = None, seed: int = 0, num_classes: int | None = None,
                 ignore_regions: bool = True):
        self.spec = resolve_dataset(data)
        if split not in self.spec.splits:
            raise DatasetError(f"{data}: no split {split!r} (have {sorted(self.spec.splits) or 'none'})")
        self.split = split
        self.img_size = int(img_size)
        self.augment = augment
        self.aug = aug or Augment()
        self.seed = int(seed)
        self.epoch = 0
        nc = num_classes if num_classes is not None else (len(self.spec.names) if self.spec.names else None)
        self.files = image_files(self.spec.splits[split])
        if not self.files:
            raise DatasetError(f"{data}: split {split!r} has no images")
        self._check_labels_found(data, split)
        self.labels = [read_labels(label_path(f), nc) for f in self.files]
        # ignore regions as class -1 rows (None: the data set has none)
        self.ignores = [read_labels(ignore_path(f), nc) for f in self.files] if ignore_regions else None
        if self.ignores is not None:
            for a in self.ignores:
                a[:, 0] = -1.0

    def _check_labels_found(self, data, split: str) -> None:
        """One-line DatasetError when not one image of the split has a label file: the labels
        are elsewhere (every frame would be read as background), not a split of empty frames."""
        expected = [label_path(f) for f in self.files]
        if any(p.is_file() for p in expected):
            return
        beside = next((f.with_suffix(".txt") for f in self.files if f.with_suffix(".txt").is_file()), None)
        hint = (f"; {beside.name} lies beside its image: move the .txt files to {expected[0].parent}"
                if beside is not None and beside != expected[0] else "")
        raise DatasetError(f"{data}: split {split!r}: none of its {len(self.files)} images has a label file "
                           f"(expected e.g. {expected[0]}; a frame without buildings needs an empty .txt){hint}")

    @property
    def names(self) -> tuple[str, ...] | None:
        return self.spec.names

    def set_epoch(self, epoch: int) -> None:
        self.epoch = int(epoch)

    def __len__(self) -> int:
        return len(self.files)

    def load_image(self, i: int) -> np.ndarray:
        img = cv2.imread(str(self.files[i]), cv2.IMREAD_COLOR)
        if img is None:
            raise DatasetError(f"{self.files[i]}: cannot read image")
        return img

    def __getitem__(self, i: int):
        img = self.load_image(i)
        h0, w0 = img.shape[:2]
        lab = self.labels[i]
        if self.ignores is not None and len(self.ignores[i]):
            lab = np.concatenate([lab, self.ignores[i]], 0)
        S = self.img_size
        # normalised cxcywh -> original-pixel xyxy
        boxes = np.stack([(lab[:, 1] - lab[:, 3] / 2) * w0, (lab[:, 2] - lab[:, 4] / 2) * h0,
                          (lab[:, 1] + lab[:, 3] / 2) * w0, (lab[:, 2] + lab[:, 4] / 2) * h0], 1)
        cls = lab[:, 0].copy()
        if self.augment:
            a = self.aug
            rng = np.random.default_rng((self.seed, self.epoch, i))
            r = S / max(h0, w0) * rng.uniform(1 - a.scale, 1 + a.scale)
            ox = (S - w0 * r) / 2 + rng.uniform(-a.translate, a.translate) * S
            oy = (S - h0 * r) / 2 + rng.uniform(-a.translate, a.translate) * S
            ox, oy = round(ox), round(oy)
            out = place(img, S, r, (ox, oy))
            boxes = boxes * r + np.array([ox, oy, ox, oy], np.float32)
            area0 = (boxes[:, 2] - boxes[:, 0]) * (boxes[:, 3] - boxes[:, 1])
            boxes = boxes.clip(0, S)
            area1 = (boxes[:, 2] - boxes[:, 0]) * (boxes[:, 3] - boxes[:, 1])
            ok = ((boxes[:, 2] - boxes[:, 0]) >= 2) & ((boxes[:, 3] - boxes[:, 1]) >= 2) & \
                 (area1 >= a.min_visible * np.maximum(area0, 1e-9))
            boxes, cls = boxes[ok], cls[ok]
            out = hsv_jitter(out, rng, a.hsv_h, a.hsv_s, a.hsv_v)
            if rng.random() < a.hflip:
                out = out[:, ::-1]
                boxes = np.stack([S - boxes[:, 2], boxes[:, 1], S - boxes[:, 0], boxes[:, 3]], 1)
            if rng.random() < a.vflip:
                out = out[::-1]
                boxes = np.stack([boxes[:, 0], S - boxes[:, 3], boxes[:, 2], S - boxes[:, 1]], 1)
            if rng.random() < a.rot90:
                for _ in range(int(rng.integers(1, 4))):       # counter-clockwise quarter turns
                    out = np.rot90(out)
                    boxes = np.stack([boxes[:, 1], S - boxes[:, 2], boxes[:, 3], S - boxes[:, 0]], 1)
            ratio, pad = r, (ox, oy)
        else:
            out, ratio, pad = letterbox(img, S)
            boxes = boxes * ratio + np.array([pad[0], pad[1], pad[0], pad[1]], np.float32)
        boxes = boxes.astype(np.float32).reshape(-1, 4)
        targets = np.concatenate([cls.reshape(-1, 1).astype(np.float32),
                                  (boxes[:, :2] + boxes[:, 2:]) / 2, boxes[:, 2:] - boxes[:, :2]], 1)
        chw = np.ascontiguousarray(out[..., ::-1].transpose(2, 0, 1))          # BGR -> RGB, CHW
        info = {"path": str(self.files[i]), "shape": (h0, w0), "ratio": float(ratio), "pad": tuple(map(float, pad))}
        return torch.from_numpy(chw), torch.from_numpy(targets), info


def collate_fn(batch):
    """-> images (B, 3, S, S) uint8, targets (n, 6) ``image index, cls, cx, cy, w, h``, infos."""
    imgs, targets, infos = zip(*batch)
    t = [torch.cat((torch.full((len(x), 1), float(i)), x), 1) for i, x in enumerate(targets)]
    return torch.stack(imgs), torch.cat(t) if t else torch.zeros((0, 6)), list(infos)


def worker_init(_: int) -> None:
    """DataLoader worker setup: one OpenCV and one torch thread per worker."""
    cv2.setNumThreads(1)
    torch.set_num_threads(1)
