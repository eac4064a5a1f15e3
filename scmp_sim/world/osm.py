"""OpenStreetMap buildings (XML .osm, PBF .pbf / .osm.pbf) -> :class:`City`.

Read with pyosmium, but polygons are assembled here, not by osmium's area assembler: that one
silently skips objects with negative ids, and never-uploaded files (such as the Portland import
files) use only negative ids. A :class:`osmium.SimpleHandler` stores nodes (id -> lon/lat), ways
(node refs + tags) and relations (members + tags); then

- a closed way with a ``building`` tag is one building (``way/<id>``);
- a ``type=multipolygon`` relation with a ``building`` tag (on the relation, or old-style on an
  outer way) is one building (``relation/<id>``): open outer/inner way segments are joined into
  rings, each inner ring is cut out of the smallest outer ring containing it. Its member ways are
  not imported again on their own;
- rings are validated in the local frame: self-intersections are repaired with
  ``shapely.make_valid`` (polygonal part kept, with a warning), degenerate rings are dropped.

Errors: a file that cannot be read at all (missing, empty, not OSM, malformed or truncated XML,
a coordinate libosmium cannot parse such as ``nan``) raises :class:`WorldDataError` with one line
naming the file; a bad building inside a readable file (unclosed ring, missing node, node with an
out-of-range location, missing relation member, degenerate ring) is skipped and reported as one
line ``'<file> way/-77: unclosed ring ...'`` in ``City.warnings``. A readable file (or set of
files) with no building at all raises ``WorldDataError('<file>: no buildings (...)')``.

Several files are merged into one City (e.g. the four quarter sections of 1N2E34); when their
ids collide (each Portland file numbers from -1), every source id gets the file stem as a
prefix: ``'1n2e34a:way/-123'``.
"""

from __future__ import annotations

import re
from collections.abc import Iterable
from functools import partial
from pathlib import Path

import numpy as np
import osmium

from .city import City, WorldDataError, check_data_file
from .footprints import RawFeature
from .geo import GeoFrame
from .loader import FileLog, PathLike, load_files
from .mapping import TagMapping

__all__ = ["load_osm"]


class _Store(osmium.SimpleHandler):
    """Everything in the file, copied out of osmium's buffers."""

    def __init__(self) -> None:
        super().__init__()
        self.nodes: dict[int, tuple[float, float]] = {}
        self.bad_nodes: dict[int, tuple[float, float]] = {}
        self.ways: dict[int, tuple[tuple[int, ...], dict[str, str]]] = {}
        self.rels: dict[int, tuple[list[tuple[str, int, str]], dict[str, str]]] = {}

    def node(self, n) -> None:
        loc = n.location
        if loc.valid():
            self.nodes[n.id] = (loc.lon, loc.lat)
        else:
            self.bad_nodes[n.id] = (loc.lon_without_check(), loc.lat_without_check())

    def way(self, w) -> None:
        self.ways[w.id] = (tuple(r.ref for r in w.nodes), {t.k: t.v for t in w.tags})

    def relation(self, r) -> None:
        self.rels[r.id] = ([(m.type, m.ref, m.role) for m in r.members], {t.k: t.v for t in r.tags})


def _format_of(p: Path) -> str | None:
    """osmium format string for the file, None to let osmium decide from the suffix."""
    name = p.name.lower()
    if name.endswith(".pbf"):
        return "pbf"
    if name.endswith((".osm", ".xml")):
        return "osm"
    if name.endswith((".gz", ".bz2")):
        return None
    with open(p, "rb") as fh:
        head = fh.read(64).lstrip(b"\xef\xbb\xbf \t\r\n")
    return "osm" if head.startswith(b"<") else "pbf"


def _read(path: PathLike) -> _Store:
    p = check_data_file(path, "an OSM file")
    try:
        fmt = _format_of(p)
    except OSError as e:
        raise WorldDataError(f"{path}: cannot read ({e.strerror or e})") from None
    store = _Store()
    try:
        store.apply_file(osmium.io.File(str(p), fmt) if fmt else osmium.io.File(str(p)))
    except Exception as e:  # libosmium raises RuntimeError, InvalidLocationError, ValueError ...
        msg = " ".join(str(e).split()) or type(e).__name__
        if "coordinate" in msg:
            kind = "bad coordinate" + _find_bad_coordinate(p, msg)
        elif "top-level element" in msg:
            kind = "not an OSM file"
        elif "XML" in msg or fmt == "osm":
            truncated = "no element found" in msg or "unclosed token" in msg
            kind = "not valid OSM XML" + (" (truncated?)" if truncated else "")
        elif fmt == "pbf":
            kind = "not valid OSM PBF"
        else:
            kind = "not valid OSM data"
        raise WorldDataError(f"{path}: {kind}: {msg}") from None
    return store


def _find_bad_coordinate(p: Path, msg: str) -> str:
    """' in node <id> (line <n>)' for libosmium's 'wrong format for coordinate: ...', or ''."""
    m = re.search(r"coordinate: '(.*)'", msg)
    if not m or not m.group(1):
        return ""
    bad = f'"{m.group(1)}"'
    try:
        with open(p, encoding="utf-8", errors="replace") as fh:
            for n, line in enumerate(fh, 1):
                if bad in line or f"'{m.group(1)}'" in line:
                    nid = re.search(r"<node[^>]*\bid=[\"'](-?\d+)", line)
                    return f" in node {nid.group(1)} (line {n})" if nid else f" (line {n})"
    except OSError:
        pass
    return ""


def _join_rings(segments: list[tuple[int, ...]]) -> list[list[int]]:
    """Join way segments (node id lists) into closed rings; ValueError naming the open ends."""
    segs = [list(s) for s in segments if len(s) >= 2]
    rings: list[list[int]] = []
    while segs:
        cur = segs.pop(0)
        while cur[0] != cur[-1]:
            for i, s in enumerate(segs):
                if s[0] == cur[-1]:
                    cur = cur + s[1:]
                elif s[-1] == cur[-1]:
                    cur = cur + s[::-1][1:]
                elif s[-1] == cur[0]:
                    cur = s + cur[1:]
                elif s[0] == cur[0]:
                    cur = s[::-1] + cur[1:]
                else:
                    continue
                segs.pop(i)
                break
            else:
                raise ValueError(f"unclosed ring (open ends at nodes {cur[0]} and {cur[-1]})")
        rings.append(cur)
    return rings


def _coords(refs: Iterable[int], st: _Store) -> np.ndarray:
    """(n, 2) lon/lat of the nodes; ValueError naming missing or badly placed nodes."""
    refs = list(refs)
    missing = [r for r in refs if r not in st.nodes]
    if missing:
        bad = [r for r in missing if r in st.bad_nodes]
        if bad:
            lon, lat = st.bad_nodes[bad[0]]
            raise ValueError(f"node {bad[0]} has an invalid location (lon {lon:g}, lat {lat:g})"
                             + (f" and {len(set(bad)) - 1} more" if len(set(bad)) > 1 else ""))
        u = list(dict.fromkeys(missing))
        raise ValueError(f"missing node {u[0]}" + (f" and {len(u) - 1} more" if len(u) > 1 else ""))
    return np.array([st.nodes[r] for r in refs], dtype=np.float64)


def _features(st: _Store, log: FileLog, mapping: TagMapping) -> list[RawFeature]:
    """The building features of one file (closed ways, then multipolygon relations); the
    building features that cannot be read are skipped in ``log``."""
    label, skip = log.label, log.skip
    feats: list[RawFeature] = []
    members_used: set[int] = set()
    rel_feats: list[RawFeature] = []

    for rid, (members, tags) in st.rels.items():
        fid = f"relation/{rid}"
        rtags = {k: v for k, v in tags.items() if k != "type"}
        if tags.get("type") != "multipolygon":
            if mapping.is_building(tags):
                skip(fid, f"building relation of type={tags.get('type', '')!r} is not supported")
            continue
        outers = [ref for t, ref, role in members if t == "w" and role in ("outer", "")]
        inners = [ref for t, ref, role in members if t == "w" and role == "inner"]
        if not mapping.is_building(rtags):
            tagged = [w for w in outers if w in st.ways and mapping.is_building(st.ways[w][1])]
            if not tagged:
                continue
            rtags = dict(st.ways[tagged[0]][1])  # old-style multipolygon: tags on the outer way
        members_used.update(outers)
        members_used.update(inners)
        lost = [w for w in outers + inners if w not in st.ways]
        if lost:
            skip(fid, f"missing member way/{lost[0]}" + (f" and {len(lost) - 1} more" if len(lost) > 1 else ""))
            continue
        if not outers:
            skip(fid, "multipolygon without outer ways")
            continue
        try:
            shells = [_coords(r, st) for r in _join_rings([st.ways[w][0] for w in outers])]
            holes = [_coords(r, st) for r in _join_rings([st.ways[w][0] for w in inners])]
        except ValueError as e:
            skip(fid, str(e))
            continue
        rel_feats.append(RawFeature(label, fid, rtags, [(s, []) for s in shells], holes))

    for wid, (refs, tags) in st.ways.items():
        if wid in members_used or not mapping.is_building(tags):
            continue
        fid = f"way/{wid}"
        if len(refs) < 2 or refs[0] != refs[-1]:
            skip(fid, f"unclosed ring ({len(refs)} nodes, first {refs[0] if refs else '-'}, "
                      f"last {refs[-1] if refs else '-'})")
            continue
        if len(refs) < 4:
            skip(fid, f"degenerate ring ({len(refs)} nodes)")
            continue
        try:
            feats.append(RawFeature(label, fid, dict(tags), [(_coords(refs, st), [])]))
        except ValueError as e:
            skip(fid, str(e))
    return feats + rel_feats


def _read_buildings(path: PathLike, log: FileLog, mapping: TagMapping) -> tuple[list[RawFeature], str]:
    """One file for :func:`load_files`: its building features, and what it held when none."""
    st = _read(path)
    feats = _features(st, log, mapping)
    if feats:
        return feats, ""
    if log.skipped:
        return feats, f"{log.skipped} building features, all skipped; first: {log.first_skip}"
    return feats, (f"{len(st.nodes) + len(st.bad_nodes)} nodes, {len(st.ways)} ways, "
                   f"{len(st.rels)} relations, none tagged {mapping.class_key}=*")


def load_osm(paths: PathLike | Iterable[PathLike], frame: GeoFrame | None = None,
             mapping: TagMapping | None = None, name: str | None = None) -> City:
    """Buildings of one or more OSM files (.osm XML, .pbf / .osm.pbf; .gz/.bz2 XML too) as a City.

    frame: the local frame; None: the centre of the buildings' lon/lat bounding box at alt 0 (at
    the lowest ``ele`` when ``mapping.use_ele``). mapping: class / height rules (default
    :class:`TagMapping`). name: the City's name (default: the file stems joined with '+').
    Raises WorldDataError (one line, naming the file) for unreadable files or no buildings.
    """
    mapping = mapping or TagMapping()
    return load_files(paths, partial(_read_buildings, mapping=mapping), frame=frame, mapping=mapping, name=name)
