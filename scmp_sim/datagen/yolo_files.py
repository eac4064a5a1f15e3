"""The files of a data set on disk: the YOLO / Ultralytics layout and the per-image sidecar records.

Under the data set's root (see ``scmp_sim/datagen/README.md`` for the whole contract):

* ``images/<split>/00000.jpg``, ``labels/<split>/00000.txt`` (``cls cx cy w h``, normalised to
  [0, 1], one line per box; an empty file for an image without boxes) and
  ``ignore/<split>/00000.txt`` (the image's ignore regions in the label format):
  :func:`write_sample`, which also returns the image's sidecar record;
* ``dataset.yaml`` (:func:`write_dataset_yaml`, read back by :func:`read_dataset_yaml`): ``path``
  (absolute), one entry per split present under ``images/``, ``nc``, ``names``.

:func:`prepare_split` empties a split's files before it is written again, so a call for a split
already there replaces it, and another split in the same root is left alone (dataset.yaml then
lists both). Imports cv2 at the top (the JPEG encoding): rendering commands only.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

import cv2
import numpy as np

from scmp_sim.datagen.labels import Box
from scmp_sim.datagen.render import Sample
from scmp_sim.datagen.settings import CLASSES

#: The order of the usual splits in dataset.yaml (any other split follows them, by name).
SPLIT_ORDER = ("train", "val", "test")
#: The per-split folders under the root, and the files of a split in each.
_SPLIT_FILES = (("images", "*.jpg"), ("labels", "*.txt"), ("ignore", "*.txt"))


def encode_jpeg(rgb: np.ndarray, quality: int) -> bytes:
    """JPEG bytes of an RGB uint8 image at ``quality`` (0-100, OpenCV's encoder)."""
    ok, buf = cv2.imencode(".jpg", np.ascontiguousarray(rgb[..., ::-1]), [int(cv2.IMWRITE_JPEG_QUALITY), int(quality)])
    if not ok:
        raise RuntimeError("JPEG encoding failed")
    return buf.tobytes()


def yolo_lines(boxes: Iterable[Box], image_w: int, image_h: int) -> str:
    """The YOLO label file text: one 'cls cx cy w h' line per box."""
    return "".join(f"{b.cls} " + " ".join(f"{v:.6f}" for v in b.yolo(image_w, image_h)) + "\n" for b in boxes)


def prepare_split(root: Path, split: str) -> None:
    """Create the split's folders under ``root`` and remove the split's old files (images,
    labels, ignore regions, the Ultralytics label cache, the JSON sidecar)."""
    for sub, _ in _SPLIT_FILES:
        (root / sub / split).mkdir(parents=True, exist_ok=True)
    for sub, pat in _SPLIT_FILES:
        for f in (root / sub / split).glob(pat):
            f.unlink()
    for f in (root / "labels" / f"{split}.cache", root / f"{split}.json"):
        if f.exists():
            f.unlink()


def write_sample(root: Path, split: str, name: str, index: int, source: str, s: Sample, image_size: int) -> dict:
    """Write image ``name`` of ``split`` (JPEG at the drawn quality, labels, ignore regions);
    returns its sidecar record: file, source, camera pose, appearance draws, and per box class,
    building index into the source city's ``buildings``, source id, pixel box ``[x0, y0, x1, y1]``
    (inclusive), visible pixels, ``truncated``, YOLO numbers; and its ignore regions (class,
    building, pixel box, visible pixels)."""
    (root / "images" / split / f"{name}.jpg").write_bytes(encode_jpeg(s.rgb, s.appearance["jpeg_quality"]))
    w = h = image_size
    (root / "labels" / split / f"{name}.txt").write_text(yolo_lines(s.boxes, w, h))
    (root / "ignore" / split / f"{name}.txt").write_text(yolo_lines(s.ignored, w, h))
    return {
        "index": index, "image": f"images/{split}/{name}.jpg", "label": f"labels/{split}/{name}.txt",
        "source": source, "camera": s.pose.to_json(), "appearance": s.appearance,
        "boxes": [{"cls": b.cls, "class": CLASSES[b.cls], "building": b.building, "source_id": b.source_id,
                   "bbox_px": [b.x0, b.y0, b.x1, b.y1], "pixels": b.pixels,
                   "truncated": b.truncated(w, h), "yolo": [round(v, 6) for v in b.yolo(w, h)]}
                  for b in s.boxes],
        "ignore": [{"cls": b.cls, "building": b.building, "bbox_px": [b.x0, b.y0, b.x1, b.y1],
                    "pixels": b.pixels} for b in s.ignored]}


def read_dataset_yaml(path: str | Path) -> dict:
    """A tiny reader for the dataset.yaml this module writes (``key: value`` lines, flow lists
    ``[a, b]``, ints, ``#`` comments); not a general YAML parser."""
    out: dict = {}
    for line in Path(path).read_text().splitlines():
        s = line.strip()
        if not s or s.startswith("#") or ":" not in s:
            continue
        key, val = (x.strip() for x in s.split(":", 1))

        def atom(x: str):
            x = x.strip().strip("'\"")
            return int(x) if x.lstrip("-").isdigit() else x

        if val.startswith("[") and val.endswith("]"):
            out[key] = [atom(x) for x in val[1:-1].split(",") if x.strip()]
        else:
            out[key] = atom(val)
    return out


def write_dataset_yaml(out_dir: str | Path) -> Path:
    """(Re)write ``out_dir/dataset.yaml`` for the splits present under ``out_dir/images/``."""
    root = Path(out_dir).resolve()
    present = [d.name for d in sorted((root / "images").iterdir()) if d.is_dir()] if (root / "images").is_dir() else []
    splits = [s for s in SPLIT_ORDER if s in present] + [s for s in present if s not in SPLIT_ORDER]
    lines = ["# YOLO dataset written by scmp_sim.datagen.dataset (simulator images, one box per visible building)",
             f"path: {root}"]
    lines += [f"{s}: images/{s}" for s in splits]
    lines += [f"nc: {len(CLASSES)}", f"names: [{', '.join(CLASSES)}]"]
    path = root / "dataset.yaml"
    path.write_text("\n".join(lines) + "\n")
    return path
