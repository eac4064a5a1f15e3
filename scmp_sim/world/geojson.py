"""GeoJSON building footprints (FeatureCollection of Polygon / MultiPolygon) -> :class:`City`.

Coordinates must be WGS84 longitude/latitude (RFC 7946). A legacy ``crs`` member is accepted only
when it names WGS84 (``urn:ogc:def:crs:OGC:1.3:CRS84``, ``EPSG:4326``); data in a projected CRS
(metres or feet) must be reprojected first, e.g. ``ogr2ogr -t_srs EPSG:4326 out.geojson in.shp``.

Feature properties are turned into OSM-style tags by a :class:`FieldMapping` (which property holds
the class, a value -> class table, height / storeys / elevation fields and units), then classified
by the same :class:`TagMapping` as OSM data. Source ids are ``feature/<id>`` with the feature's
``id`` member, else the ``fields.id_field`` property, else ``feature/#<index in the file>``.

Errors: not JSON, not a FeatureCollection, ``features`` not a list, a non-WGS84 ``crs``: one-line
:class:`WorldDataError` naming the file. A bad feature (not an object, no geometry, a non-polygon
geometry, malformed / non-finite / out-of-range coordinates, unclosed or degenerate rings,
``properties`` not an object) is skipped with one warning line ``'<file> feature/3: ...'``.
"""

from __future__ import annotations

import json
from collections.abc import Iterable
from functools import partial
from typing import Any

import numpy as np

from .city import City, WorldDataError, check_data_file
from .footprints import RawFeature
from .geo import GeoFrame
from .loader import FileLog, PathLike, load_files
from .mapping import FieldMapping, TagMapping

__all__ = ["load_geojson"]

_WGS84_CRS = {"urn:ogc:def:crs:ogc:1.3:crs84", "urn:ogc:def:crs:ogc::crs84", "crs84", "epsg:4326",
              "urn:ogc:def:crs:epsg::4326", "urn:ogc:def:crs:epsg:4326", "wgs84", "wgs 84"}


def _load_json(path: PathLike) -> Any:
    p = check_data_file(path, "a GeoJSON file")
    try:
        raw = p.read_bytes()
    except OSError as e:
        raise WorldDataError(f"{path}: cannot read ({e.strerror or e})") from None
    if not raw.strip():
        raise WorldDataError(f"{path}: empty file")
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as e:
        raise WorldDataError(f"{path}: not JSON (not UTF-8 text: byte {e.start})") from None
    try:
        return json.loads(text)
    except json.JSONDecodeError as e:
        raise WorldDataError(f"{path}: not JSON ({e.msg} at line {e.lineno} column {e.colno})") from None
    except (ValueError, RecursionError) as e:
        raise WorldDataError(f"{path}: not JSON ({' '.join(str(e).split())})") from None


def _check_crs(doc: dict, path: PathLike) -> None:
    crs = doc.get("crs")
    if crs is None:
        return
    name = None
    if isinstance(crs, dict):
        props = crs.get("properties")
        if isinstance(props, dict):
            name = props.get("name") or props.get("code")
    if not isinstance(name, (str, int)) or str(name).strip().lower() not in _WGS84_CRS:
        raise WorldDataError(f"{path}: crs {json.dumps(crs, sort_keys=True)[:80]} is not WGS84 lon/lat; "
                             "reproject to EPSG:4326 first (e.g. ogr2ogr -t_srs EPSG:4326)")


def _ring(obj: Any, what: str) -> np.ndarray:
    """A closed linear ring as (n, 2) lon/lat; ValueError with the reason."""
    if not isinstance(obj, list):
        raise ValueError(f"{what}: expected a list of positions, got {type(obj).__name__}")
    pts = []
    for pos in obj:
        if (not isinstance(pos, list) or len(pos) < 2
                or not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in pos[:2])):
            raise ValueError(f"{what}: malformed position {json.dumps(pos)[:40]}")
        pts.append((float(pos[0]), float(pos[1])))
    a = np.array(pts, dtype=np.float64).reshape(-1, 2)
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{what}: non-finite coordinate")
    if np.any(np.abs(a[:, 0]) > 180.0) or np.any(np.abs(a[:, 1]) > 90.0):
        k = int(np.argmax((np.abs(a[:, 0]) > 180.0) | (np.abs(a[:, 1]) > 90.0)))
        raise ValueError(f"{what}: coordinate ({a[k, 0]:g}, {a[k, 1]:g}) outside lon/lat range "
                         "(projected CRS? only WGS84 is read)")
    if len(a) < 4:
        raise ValueError(f"{what}: degenerate ring ({len(a)} positions, need 4)")
    if not np.array_equal(a[0], a[-1]):
        raise ValueError(f"{what}: unclosed ring (first and last positions differ)")
    return a


def _polygon(obj: Any, what: str) -> tuple[np.ndarray, list[np.ndarray]]:
    if not isinstance(obj, list) or not obj:
        raise ValueError(f"{what}: expected a non-empty list of rings")
    return _ring(obj[0], f"{what} outer ring"), [_ring(r, f"{what} inner ring {i + 1}") for i, r in enumerate(obj[1:])]


def _parts(geom: Any) -> list[tuple[np.ndarray, list[np.ndarray]]]:
    if geom is None:
        raise ValueError("no geometry")
    if not isinstance(geom, dict):
        raise ValueError(f"geometry is not an object ({type(geom).__name__})")
    gt = geom.get("type")
    coords = geom.get("coordinates")
    if gt == "Polygon":
        return [_polygon(coords, "polygon")]
    if gt == "MultiPolygon":
        if not isinstance(coords, list) or not coords:
            raise ValueError("MultiPolygon: expected a non-empty list of polygons")
        return [_polygon(c, f"polygon {i + 1}") for i, c in enumerate(coords)]
    raise ValueError(f"geometry type {gt!r} is not Polygon or MultiPolygon")


def _features(doc: Any, path: PathLike, log: FileLog, fields: FieldMapping, mapping: TagMapping) -> list[RawFeature]:
    """The building features of one parsed file; bad features are skipped in ``log``."""
    if not isinstance(doc, dict):
        raise WorldDataError(f"{path}: not a GeoJSON FeatureCollection (top level is a JSON {_jtype(doc)})")
    if doc.get("type") != "FeatureCollection":
        raise WorldDataError(f"{path}: not a GeoJSON FeatureCollection (type {doc.get('type')!r})")
    _check_crs(doc, path)
    items = doc.get("features")
    if not isinstance(items, list):
        raise WorldDataError(f"{path}: 'features' is {_jtype(items)}, not a list")
    label = log.label
    feats: list[RawFeature] = []
    unmapped: dict[str, int] = {}
    for i, item in enumerate(items):
        fid = f"feature/#{i}"  # index in the file, when the feature has no id
        if isinstance(item, dict):
            ident = item.get("id")
            props = item.get("properties")
            if ident is None and fields.id_field and isinstance(props, dict):
                ident = props.get(fields.id_field)
            if isinstance(ident, (str, int)) and not isinstance(ident, bool) and str(ident).strip():
                fid = f"feature/{str(ident).strip()}"
        try:
            if not isinstance(item, dict):
                raise ValueError(f"not a JSON object ({_jtype(item)})")
            if item.get("type") != "Feature":
                raise ValueError(f"type {item.get('type')!r}, expected 'Feature'")
            props = item.get("properties")
            if props is None:
                props = {}
            if not isinstance(props, dict):
                raise ValueError(f"properties is a JSON {_jtype(props)}, not an object")
            why = fields.skip_reason(props)
            if why:
                raise ValueError(why)
            parts = _parts(item.get("geometry"))
        except ValueError as e:
            log.skip(fid, str(e))
            continue
        tags = fields.to_tags(props)
        f, raw = fields.class_value(props)
        if f is not None and str(raw).strip().lower() not in fields.values and not mapping.known_value(str(raw)):
            unmapped[str(raw)] = unmapped.get(str(raw), 0) + 1
        feats.append(RawFeature(label, fid, tags, parts))
    if unmapped:
        top = sorted(unmapped.items(), key=lambda kv: -kv[1])
        shown = ", ".join(f"{k!r} ({n})" for k, n in top[:5]) + (", ..." if len(top) > 5 else "")
        log.warnings.append(f"{label}: {sum(unmapped.values())} features with class values not in the mapping, "
                            f"made {mapping.default_class.value}: {shown}")
    return feats


def _read_buildings(path: PathLike, log: FileLog, fields: FieldMapping,
                    mapping: TagMapping) -> tuple[list[RawFeature], str]:
    """One file for :func:`load_files`: its building features, and what it held when none."""
    feats = _features(_load_json(path), path, log, fields, mapping)
    if feats:
        return feats, ""
    return feats, f"{log.skipped} features, all skipped" if log.skipped else "empty FeatureCollection"


def _jtype(v: Any) -> str:
    return {dict: "object", list: "array", str: "string", bool: "boolean", type(None): "null",
            int: "number", float: "number"}.get(type(v), type(v).__name__)


def load_geojson(paths: PathLike | Iterable[PathLike], frame: GeoFrame | None = None,
                 mapping: TagMapping | None = None, fields: FieldMapping | None = None,
                 name: str | None = None) -> City:
    """Buildings of one or more GeoJSON FeatureCollections (WGS84 lon/lat) as one City.

    frame: the local frame (None: centre of the buildings' lon/lat bounding box, alt 0, or the
    lowest ``ele`` when ``mapping.use_ele``); mapping: class / height rules; fields: which
    properties hold class, height, storeys, elevation (default :class:`FieldMapping`: OSM-style
    'building' / 'height' / 'building:levels', then Portland-style BLDG_TYPE, MAX_HEIGHT,
    AVG_HEIGHT, NUM_STORY). Raises WorldDataError (one line naming the file) on unreadable input.
    """
    mapping = mapping or TagMapping()
    fields = fields or FieldMapping()
    return load_files(paths, partial(_read_buildings, fields=fields, mapping=mapping), frame=frame,
                      mapping=mapping, name=name)
