"""A whole data set: render images of many sources into the YOLO layout, with a JSON sidecar.

:func:`generate_dataset` (``scmp-sim perception dataset``) renders ``n_images`` images of a list
of sources (:mod:`scmp_sim.datagen.sources`; default: :func:`default_sources` of the split) into
``out_dir`` as one split, and returns :class:`DatasetStats`. Image ``i`` comes from
``sources[i % len(sources)]`` (round robin); the images of one source are rendered together on
one :class:`~scmp_sim.datagen.source_scene.SourceScene` (a job; ``jobs`` worker processes take
one source each).

Determinism: image ``i`` of split ``split`` is a pure function of the source and its seeds: its
pose is drawn from ``default_rng([seed, crc32(split), i, 0x905E])``, its appearance from
``default_rng([appearance_seed, crc32(split), i, 0xA99E])`` (``appearance_seed`` defaults to
``seed``), and the clutter of its source scene from ``crc32(spec)``. The same arguments give the
same files for any ``jobs``.

The ``<split>.json`` sidecar: the format tag, the settings (seed, appearance seed, image size,
classes, label rule, pose ranges), the sources, the stats, and one record per image
(:func:`scmp_sim.datagen.yolo_files.write_sample`).
"""

from __future__ import annotations

import json
import sys
import time
import zlib
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from tqdm import tqdm

from scmp_sim.datagen.render import render_sample
from scmp_sim.datagen.settings import CLASSES, Appearance, LabelRule, PoseRanges
from scmp_sim.datagen.source_scene import SourceScene
from scmp_sim.datagen.sources import default_sources, load_source, load_spec_name
from scmp_sim.datagen.yolo_files import prepare_split, write_dataset_yaml, write_sample
from scmp_sim.sim.airframe import load_airframe
from scmp_sim.sim.camera import Renderer
from scmp_sim.world.city import City


@dataclass
class DatasetStats:
    """What :func:`generate_dataset` wrote: images, boxes per class name, seconds (wall),
    images per source, images without boxes, scene-load seconds, notes (e.g. the fallback)."""

    split: str
    out_dir: str
    images: int
    boxes: dict[str, int]
    seconds: float
    sources: list[str] = field(default_factory=list)
    images_per_source: dict[str, int] = field(default_factory=dict)
    empty_images: int = 0
    scene_seconds: float = 0.0
    notes: list[str] = field(default_factory=list)
    ignore_regions: int = 0

    @property
    def total_boxes(self) -> int:
        return int(sum(self.boxes.values()))

    @property
    def images_per_second(self) -> float:
        return self.images / self.seconds if self.seconds > 0 else float("inf")

    def summary(self) -> str:
        per = ", ".join(f"{c} {self.boxes.get(c, 0)}" for c in CLASSES)
        lines = [(f"{self.split}: {self.images} images, {self.total_boxes} boxes ({per}), "
                  f"{self.ignore_regions} ignore regions, {self.empty_images} without boxes, {self.seconds:.1f} s ({self.images_per_second:.1f} images/s) "
                  f"-> {self.out_dir}")]
        return "\n".join(lines + [f"note: {n}" for n in self.notes])

    def to_json(self) -> dict:
        return {"split": self.split, "out_dir": self.out_dir, "images": self.images, "boxes": dict(self.boxes),
                "seconds": round(self.seconds, 3), "images_per_second": round(self.images_per_second, 3),
                "sources": list(self.sources), "images_per_source": dict(self.images_per_source),
                "empty_images": self.empty_images, "ignore_regions": self.ignore_regions, "scene_seconds": round(self.scene_seconds, 3),
                "notes": list(self.notes)}


@dataclass(frozen=True)
class _Job:
    """One source's share of a split, as a worker process gets it (picklable: paths as str)."""

    source: str | City
    images: tuple[int, ...]
    root: str
    split: str
    name_width: int
    seed: int
    appearance_seed: int
    image_size: int
    cache_dir: str | None
    data_dir: str | None
    rule: LabelRule
    poses: PoseRanges
    app: Appearance


def _split_code(split: str) -> int:
    """The split's word in the image seeds (crc32 of its name): splits draw apart."""
    return zlib.crc32(split.encode())




def _run_job(job: _Job, progress=None) -> tuple[list[dict], float]:
    """Render and write one source's images; returns (per-image records, scene load s)."""
    src = load_source(job.source, job.data_dir)
    params = load_airframe()
    renderer = Renderer("tiny")
    root = Path(job.root)
    records = []
    with SourceScene(src, job.cache_dir, job.app) as ss:
        for i in job.images:
            pose_rng = np.random.default_rng([job.seed, _split_code(job.split), i, 0x905E])
            app_rng = np.random.default_rng([job.appearance_seed, _split_code(job.split), i, 0xA99E])
            pose = ss.sample_pose(pose_rng, job.image_size, job.poses, params)
            s = render_sample(ss, pose, app_rng, job.rule, job.app, renderer)
            records.append(write_sample(root, job.split, f"{i:0{job.name_width}d}", i, src.spec, s, job.image_size))
            if progress is not None:
                progress(1)
        load_s = ss.load_s
    return records, load_s


def generate_dataset(out_dir: str | Path, sources: Sequence[str | City] | None, n_images: int, seed: int = 0,
                     image_size: int = 416, split_name: str = "train", cache_dir: str | Path | None = None,
                     progress: bool = True, *, appearance_seed: int | None = None, data_dir: str | Path | None = None,
                     rule: LabelRule = LabelRule(), poses: PoseRanges = PoseRanges(),
                     appearance: Appearance = Appearance(), jobs: int = 1) -> DatasetStats:
    """Render ``n_images`` images of ``sources`` (None: :func:`default_sources` of the split)
    into the YOLO layout under ``out_dir`` as split ``split_name`` (see the module docstring and
    ``scmp_sim/datagen/README.md``);
    returns :class:`DatasetStats`. ``seed`` fixes the poses and (unless ``appearance_seed`` is
    given) the appearance draws; ``cache_dir``: the mesh cache (default
    :func:`~scmp_sim.world.mesh.default_cache_dir`); ``data_dir``: for world names needing
    data; ``jobs``: worker processes, one source at a time each (output identical for any
    ``jobs``). Raises WorldDataError for a source that cannot be loaded, ValueError for bad
    arguments."""
    t0 = time.perf_counter()
    n_images = int(n_images)
    if n_images < 0:
        raise ValueError(f"n_images must be >= 0, got {n_images}")
    if not (16 <= int(image_size) <= 4096):
        raise ValueError(f"image_size must be in 16..4096 px, got {image_size}")
    split = str(split_name)
    if not split or not split.replace("_", "").replace("-", "").isalnum():
        raise ValueError(f"split name must be a plain word, got {split_name!r}")
    notes: list[str] = []
    if sources is None:
        sources, note = default_sources(split, data_dir)
        if note:
            notes.append(note)
            if progress:
                print(f"note: {note}", file=sys.stderr)
    sources = list(sources)
    if not sources:
        raise ValueError("no sources given")
    root = Path(out_dir)
    prepare_split(root, split)
    width = max(5, len(str(max(n_images - 1, 0))))
    app_seed = seed if appearance_seed is None else int(appearance_seed)
    jobs_list = [_Job(s, tuple(range(k, n_images, len(sources))), str(root), split, width, int(seed), app_seed,
                      int(image_size), str(cache_dir) if cache_dir is not None else None,
                      str(data_dir) if data_dir is not None else None, rule, poses, appearance)
                 for k, s in enumerate(sources)]
    jobs_list = [j for j in jobs_list if j.images]
    bar = None
    if progress:
        bar = tqdm(total=n_images, unit="img", file=sys.stderr, dynamic_ncols=True, desc=f"dataset {split}")
    records: list[dict] = []
    scene_s = 0.0
    try:
        if jobs <= 1 or len(jobs_list) <= 1:
            for j in jobs_list:
                r, ls = _run_job(j, bar.update if bar is not None else None)
                records += r
                scene_s += ls
        else:
            # each worker's numba (the city look's pixel pass), torch and BLAS pools get its share of the cores:
            # with several workers on as many cores, more threads each only make them wait on one another
            with ProcessPoolExecutor(max_workers=int(jobs), initializer=threads.apply,
                                     initargs=(threads.share(int(jobs)),)) as ex:
                futs = [ex.submit(_run_job, j) for j in jobs_list]
                for f in as_completed(futs):
                    r, ls = f.result()
                    records += r
                    scene_s += ls
                    if bar is not None:
                        bar.update(len(r))
    finally:
        if bar is not None:
            bar.close()
    records.sort(key=lambda r: r["index"])
    boxes = {c: 0 for c in CLASSES}
    per_source: dict[str, int] = {}
    empty = 0
    for r in records:
        per_source[r["source"]] = per_source.get(r["source"], 0) + 1
        empty += not r["boxes"]
        for b in r["boxes"]:
            boxes[b["class"]] += 1
    spec_names = [load_spec_name(s) for s in sources]
    stats = DatasetStats(split, str(root.resolve()), len(records), boxes, time.perf_counter() - t0, spec_names,
                         per_source, empty, scene_s, notes, sum(len(r["ignore"]) for r in records))
    meta = {"format": "scmp-sim perception dataset v1", "split": split, "classes": list(CLASSES), "seed": int(seed),
            "appearance_seed": app_seed, "image_size": int(image_size), "sources": spec_names,
            "label_rule": {"min_pixels": rule.min_pixels, "min_fill": rule.min_fill,
                           "ignore_min_pixels": rule.ignore_min_pixels},
            "pose_ranges": {"altitude_m": list(poses.altitude_m), "pitch_deg": list(poses.pitch_deg),
                            "hfov_deg": list(poses.hfov_deg), "clearance_m": poses.clearance_m},
            "stats": stats.to_json(), "images": records}
    (root / f"{split}.json").write_text(json.dumps(meta, separators=(",", ":")))
    write_dataset_yaml(root)
    stats.seconds = time.perf_counter() - t0
    return stats
