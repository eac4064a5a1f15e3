"""The import loop shared by the readers: source files -> :class:`RawFeature`\\ s -> one :class:`City`.

A reader (:mod:`.osm`, :mod:`.geojson`) knows only its format: given one file and that file's
:class:`FileLog` it returns the file's building features (rings in lon/lat) and, for a file that
yields none, a phrase saying what it held instead; a feature it cannot read it skips with
:meth:`FileLog.skip`. :func:`load_files` does the rest, the same way for every format: file
labels and source ids, the default frame, footprints (:mod:`.footprints`), classes and heights
(:mod:`.mapping`), the warning lines and the one-line :class:`WorldDataError`\\ s.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import shapely.errors

from .city import Building, City, WorldDataError
from .footprints import FeatureError, RawFeature, default_frame, footprint
from .geo import GeoFrame
from .mapping import TagMapping, parse_ele

__all__ = ["FileLog", "PathLike", "Reader", "as_paths", "build_city", "load_files", "source_ids",
           "unique_labels"]

PathLike = str | os.PathLike


@dataclass
class FileLog:
    """One source file's part of the import warnings, handed to its reader.

    label: the file's name in warning lines; warnings: the import's list of lines (shared by all
    files, in order); skipped / first_skip: how many features the reader skipped, and the first
    one as ``'<fid>: <why>'``."""

    label: str
    warnings: list[str]
    skipped: int = 0
    first_skip: str = ""

    def skip(self, fid: str, why: str) -> None:
        """Skip one feature: the warning line ``'<file> <fid>: <why> (skipped)'``."""
        self.skipped += 1
        self.first_skip = self.first_skip or f"{fid}: {why}"
        self.warnings.append(f"{self.label} {fid}: {why} (skipped)")


#: A format's reader: (path, its FileLog) -> (building features, what the file held when none).
Reader = Callable[[PathLike, FileLog], tuple[list[RawFeature], str]]


def load_files(paths: PathLike | Iterable[PathLike], read: Reader, *, frame: GeoFrame | None,
               mapping: TagMapping, name: str | None) -> City:
    """One or more source files, each read by ``read``, as one City (see :func:`build_city`).

    name: the City's name, default the file stems joined with '+' (the first stem and '+<n>'
    beyond four files)."""
    plist = as_paths(paths)
    labels, stems = unique_labels(plist)
    warnings: list[str] = []
    feats: list[RawFeature] = []
    detail: dict[str, str] = {}
    for p, label in zip(plist, labels):
        f, held = read(p, FileLog(label, warnings))
        feats.extend(f)
        if not f:
            detail[label] = held
    if name is None:
        s = list(stems.values())
        name = "+".join(Path(x).name for x in s) if len(s) <= 4 else f"{Path(s[0]).name}+{len(s) - 1}"
    return build_city(feats, frame=frame, mapping=mapping, name=name, source=";".join(str(p) for p in plist),
                      warnings=warnings, files=labels, stems=stems, empty_detail=detail)


def as_paths(paths: Any) -> list:
    """A single path or an iterable of paths -> list."""
    if isinstance(paths, (str, bytes, os.PathLike)):
        return [paths]
    try:
        out = list(paths)
    except TypeError:
        raise WorldDataError(f"expected a path or a list of paths, got {type(paths).__name__}") from None
    if not out:
        raise WorldDataError("no input files given")
    return out


def unique_labels(paths: Iterable) -> tuple[list[str], dict[str, str]]:
    """File labels for warnings (the base name, or the full path when names repeat) and stems."""
    ps = [Path(p) for p in paths]
    names = [p.name for p in ps]
    labels = names if len(set(names)) == len(names) else [str(p) for p in ps]
    if len(set(labels)) != len(labels):
        dup = next(x for x in labels if labels.count(x) > 1)
        raise WorldDataError(f"{dup}: file given twice")
    stems = {}
    for lab, p in zip(labels, ps):
        s = p.name
        for suf in (".osm.pbf", ".osm.xml", ".osm.gz", ".osm.bz2", ".geojson", ".json", ".osm", ".pbf", ".xml"):
            if s.lower().endswith(suf):
                s = s[: -len(suf)]
                break
        stems[lab] = s if lab == p.name else str(p.with_name(s))
    return labels, stems


def source_ids(feats: Sequence[RawFeature], stems: Mapping[str, str], warnings: list[str] | None = None) -> None:
    """Set ``source_id``: the plain fid, or '<file stem>:<fid>' for every feature when ids collide
    across files (``stems``: file label -> stem). An id repeated inside one file gets '~2', '~3'...
    (with a warning line)."""
    seen: dict[str, str] = {}
    collide = False
    for f in feats:
        if seen.setdefault(f.fid, f.file) != f.file:
            collide = True
            break
    count: dict[str, int] = {}
    for f in feats:
        sid = f"{stems[f.file]}:{f.fid}" if collide else f.fid
        count[sid] = count.get(sid, 0) + 1
        if count[sid] > 1:
            if warnings is not None:
                warnings.append(f"{f.file} {f.fid}: id repeated in the file, imported as {sid}~{count[sid]}")
            sid = f"{sid}~{count[sid]}"
        f.source_id = sid


def build_city(feats: Sequence[RawFeature], *, frame: GeoFrame | None, mapping: TagMapping, name: str,
               source: str, warnings: list[str], files: Sequence[str], stems: Mapping[str, str] | None = None,
               empty_detail: Mapping[str, str] | None = None) -> City:
    """Project, validate and classify raw features into a City; WorldDataError when none is left.

    ``warnings`` (lines already collected by the reader) is extended with one line per skipped or
    repaired feature, a line per file that holds no building, and per file one summary line for
    class-default heights and one for unusable height values. ``files``: the file labels in
    order; ``stems``: label -> stem for prefixed source ids; ``empty_detail``: per file, what it
    held instead of buildings (e.g. '12 nodes, 3 ways, no building tags').
    """
    stems = dict(stems or {f: f for f in files})
    empty_detail = dict(empty_detail or {})
    label = " + ".join(files) if len(files) <= 3 else f"{files[0]} + {len(files) - 1} more files"
    feats = [f for f in feats if f.parts]
    _check_not_empty(feats, files, source, label, empty_detail, warnings)
    if frame is None:
        alt = 0.0
        if mapping.use_ele:
            eles = [e for e in (parse_ele(f.tags.get(mapping.ele_key)) for f in feats) if e is not None]
            alt = float(min(eles)) if eles else 0.0
        frame = default_frame(feats, alt)
    _check_span(feats, frame, label, warnings)
    source_ids(feats, stems, warnings)
    stats = {fl: _FileStats() for fl in files}
    buildings: list[Building] = []
    for f in feats:
        b = _building(f, frame, mapping, warnings)
        if b is not None:
            stats.setdefault(f.file, _FileStats()).add(f, b, mapping)
            buildings.append(b)
    for fl, st in stats.items():
        warnings.extend(st.summary(fl))
    if not buildings:
        first = next((w for w in warnings if w.endswith(" (skipped)")), "")
        where = source if len(files) == 1 else label
        raise WorldDataError(f"{where}: no buildings imported ({len(feats)} building features, all skipped"
                             + (f"; first: {first}" if first else "") + ")")
    return City(name=name, frame=frame, buildings=tuple(buildings), source=source, warnings=tuple(warnings))


def _check_not_empty(feats: Sequence[RawFeature], files: Sequence[str], source: str, label: str,
                     empty_detail: Mapping[str, str], warnings: list[str]) -> None:
    """WorldDataError when no file has a building feature; else a warning line per file without."""
    if not feats:
        if len(files) == 1:
            d = empty_detail.get(files[0], "")
            raise WorldDataError(f"{source}: no buildings" + (f" ({d})" if d else ""))
        raise WorldDataError(f"{label}: no buildings in any file")
    have = {f.file for f in feats}
    for fl in files:
        if fl not in have:
            d = empty_detail.get(fl, "")
            warnings.append(f"{fl}: no buildings" + (f" ({d})" if d else ""))


def _check_span(feats: Sequence[RawFeature], frame: GeoFrame, label: str, warnings: list[str]) -> None:
    """A warning line when the data spans 100 km or more (the local frame is good for a few km)."""
    b = np.array([f.lonlat_bounds() for f in feats])
    span_e = (b[:, 2].max() - b[:, 0].min()) * 111.32 * math.cos(math.radians(frame.lat))
    span_n = (b[:, 3].max() - b[:, 1].min()) * 111.2
    if not (span_e < 100.0 and span_n < 100.0):
        warnings.append(f"{label}: data span {span_e:.0f} km x {span_n:.0f} km; the local frame is "
                        "accurate over a few km only")


def _building(f: RawFeature, frame: GeoFrame, mapping: TagMapping, warnings: list[str]) -> Building | None:
    """One feature's Building, or None when it has no usable footprint (a '(skipped)' line)."""
    notes: list[str] = []
    try:
        g = footprint(f, frame, notes)
    except (FeatureError, ValueError, shapely.errors.GEOSException) as e:
        warnings.extend(f"{f.file} {f.fid}: {n}" for n in notes)
        warnings.append(f"{f.file} {f.fid}: {e} (skipped)")
        return None
    warnings.extend(f"{f.file} {f.fid}: {n}" for n in notes)
    c = mapping.classify(f.tags, float(g.area))
    return Building(footprint=g, height=float(c.height), cls=c.cls, source_id=f.source_id,
                    base=float(mapping.base(f.tags, frame.alt)), height_rule=c.height_rule,
                    tags=dict(f.tags), ignored_reason=c.ignored_reason)


@dataclass
class _FileStats:
    """Per file: buildings made, how many got a class-default height, unusable height values."""

    n: int = 0
    default: int = 0
    bad: list[str] = field(default_factory=list)

    def add(self, f: RawFeature, b: Building, mapping: TagMapping) -> None:
        self.n += 1
        self.default += b.height_rule == "class_default"
        bad = mapping.unusable_height_values(f.tags)
        if bad:
            self.bad.append(f"{f.fid} {bad[0]}")

    def summary(self, fl: str) -> list[str]:
        lines = []
        if self.bad:
            lines.append(f"{fl}: {len(self.bad)} unusable height/levels values ignored (first: {self.bad[0]})")
        if self.default:
            lines.append(f"{fl}: {self.default} of {self.n} buildings have no usable height or levels; "
                         "class default heights used")
        return lines
