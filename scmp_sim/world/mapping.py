"""Source tags / attribute fields -> building class, height and base: the overridable mapping.

One building in the source (an OSM way or relation, a GeoJSON feature) arrives here as a dict
of OSM-style tags and a footprint area in m2; :meth:`TagMapping.classify` turns it into
``(BuildingClass, height, height_rule, ignored_reason)``.

Class (tag ``building``, case-insensitive, first value of a ``;`` list):

=====================================================  ==========================================
``house``, ``detached``                                sparse (high privacy impact)
``duplex``, ``semidetached_house``, ``terrace``,       medium
``residential``
``apartments``, ``dormitory``                          dense
``garage``, ``garages``, ``shed``, ``carport``,        ignored, reason ``'garage/shed'``
``hut``, ``roof``
``yes``, ``commercial``, ``retail``, ``industrial``,   obstacle (``default_class``)
... and every value not listed
=====================================================  ==========================================

``building=no`` (and no ``building`` tag at all) is not a building. Any footprint under
``min_area_m2`` (30 m2) is ignored with reason ``'footprint < 30 m2'``, whatever its class.
A tag ``scmp:class`` (:data:`CLASS_TAG`) holding a class name overrides the table; the GeoJSON
field mapping uses it for value tables that name classes directly.

Height, first rule that gives a usable number wins, recorded in ``Building.height_rule``:

1. ``'height'``: the ``height`` tag, leniently parsed: ``12``, ``12 m``, ``12.5m``, ``12,5``,
   ``40 ft``, ``40'``, ``40'6"``; bare numbers are in ``height_unit`` (metres). Garbage, zero,
   negative, non-finite or above ``max_height_m`` (1000 m) falls through to the next rule.
2. ``'levels'``: ``building:levels`` x ``level_height_m`` (3 m); must be a number > 0.
3. ``'class_default'``: ``class_heights`` (sparse 4.6 m, medium 7 m, dense 12 m, obstacle 6 m,
   ignored 3 m).

Base: 0 unless ``use_ele`` is set, then ``ele`` (metres) minus the frame origin's ``alt``.

:class:`FieldMapping` turns the properties of a GeoJSON feature (e.g. Portland's ``BLDG_TYPE``,
``AVG_HEIGHT``, ``NUM_STORY``) into such tags. Both are dataclasses constructible from a dict
such as a TOML table (:meth:`TagMapping.from_dict`, :meth:`FieldMapping.from_dict`), e.g.::

    [mapping]
    min_area_m2 = 20
    level_height_m = 3.2
    use_ele = true
    classes = { bungalow = "sparse", garage = "obstacle" }
    class_heights = { sparse = 5.0 }

    [fields]
    class_field = "BLDG_TYPE"
    values = { "Single Family Residential" = "sparse", "Garage" = "ignored" }
    height_fields = ["AVG_HEIGHT"]
    height_unit = "ft"
    levels_fields = ["NUM_STORY"]

In a world file these tables are ``[source.mapping]`` and (GeoJSON worlds) ``[source.fields]``.
``from_dict`` checks a table against :data:`TAG_MAPPING` / :data:`FIELD_MAPPING`
(:mod:`scmp_sim.schema`) first: an unknown key is a one-line WorldDataError naming the table
(``where``: 'mapping', 'source.fields', ...), the known keys and the nearest one; a wrong type
names the expected type. ``values`` of a FieldMapping map to a class name or to an OSM building
value; a raw value with a dot must be quoted in TOML (``"R2.5" = "medium"``).

Only tags and numbers live here: the footprint geometry is :mod:`.footprints`, the import loop
shared by the readers (footprint -> classify -> :class:`Building`) is :mod:`.loader`.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Mapping
from dataclasses import InitVar, dataclass, field
from typing import Any, NamedTuple

import numpy as np

from scmp_sim.schema import BOOLEAN, NUMBER, STRING, Table, TableArray, array_of, check, one_of

from .city import BuildingClass, WorldDataError

__all__ = [
    "CLASS_TAG",
    "FIELD_MAPPING",
    "REASON_TAG",
    "TAG_MAPPING",
    "Classification",
    "FieldMapping",
    "TagMapping",
    "classify_feature",
    "parse_ele",
    "parse_height",
    "parse_levels",
]

#: A tag naming a class directly ('sparse', ..., 'ignored'); overrides the value table.
CLASS_TAG = "scmp:class"
#: With ``CLASS_TAG = 'ignored'``: the ignored reason to record.
REASON_TAG = "scmp:ignored_reason"

GARAGE_SHED = "garage/shed"

_DEFAULT_CLASSES: dict[str, BuildingClass] = {
    "house": BuildingClass.SPARSE, "detached": BuildingClass.SPARSE,
    "duplex": BuildingClass.MEDIUM, "semidetached_house": BuildingClass.MEDIUM,
    "terrace": BuildingClass.MEDIUM, "residential": BuildingClass.MEDIUM,
    "apartments": BuildingClass.DENSE, "dormitory": BuildingClass.DENSE,
    **{v: BuildingClass.IGNORED for v in ("garage", "garages", "shed", "carport", "hut", "roof")},
    **{v: BuildingClass.OBSTACLE for v in (
        "yes", "commercial", "retail", "industrial", "office", "warehouse", "school", "church",
        "university", "college", "hospital", "hotel", "public", "civic", "government", "kindergarten",
        "supermarket", "train_station", "transportation", "service", "barn", "farm_auxiliary",
        "construction", "chapel", "cathedral", "mosque", "temple", "synagogue", "religious",
        "sports_hall", "stadium", "parking", "hangar", "greenhouse", "manufacture", "fire_station")},
}
_DEFAULT_REASONS = {v: GARAGE_SHED for v, c in _DEFAULT_CLASSES.items() if c is BuildingClass.IGNORED}
_DEFAULT_HEIGHTS = {BuildingClass.SPARSE: 4.6, BuildingClass.MEDIUM: 7.0, BuildingClass.DENSE: 12.0,
                    BuildingClass.OBSTACLE: 6.0, BuildingClass.IGNORED: 3.0}

_FT = 0.3048
_UNITS = {"m": 1.0, "meter": 1.0, "meters": 1.0, "metre": 1.0, "metres": 1.0,
          "ft": _FT, "feet": _FT, "foot": _FT, "'": _FT}
_NUM = r"[+-]?(?:\d+(?:[.,]\d*)?|[.,]\d+)"
_RE_HEIGHT = re.compile(rf"^\s*({_NUM})\s*([a-z']*)\.?\s*$", re.IGNORECASE)
_RE_FEET_INCHES = re.compile(rf"^\s*({_NUM})\s*'\s*({_NUM})\s*(?:\"|''|in)\s*$")


def _num(s: str) -> float:
    return float(s.replace(",", "."))


def parse_height(value: Any, unit: str = "m", max_m: float = 1000.0) -> float | None:
    """A height in metres from a tag/field value, or None when it is not a usable height.

    Numbers are taken as ``unit`` ('m' or 'ft'); strings may carry their unit ('12 m', '12.5m',
    '40 ft', "40'", '40\\'6"'); a decimal comma is accepted. Garbage, <= 0, NaN/inf and heights
    above ``max_m`` give None.
    """
    if value is None or isinstance(value, bool):
        return None
    scale = _UNITS[unit.lower()]
    if isinstance(value, (int, float, np.integer, np.floating)):
        h = float(value) * scale
    else:
        s = str(value).strip()
        m = _RE_FEET_INCHES.match(s)
        if m:
            h = (_num(m.group(1)) + _num(m.group(2)) / 12.0) * _FT
        else:
            m = _RE_HEIGHT.match(s)
            if not m:
                return None
            u = m.group(2).lower()
            if u and u not in _UNITS:
                return None
            h = _num(m.group(1)) * (_UNITS[u] if u else scale)
    if not math.isfinite(h) or h <= 0.0 or h > max_m:
        return None
    return h


def parse_levels(value: Any, max_levels: float = 300.0) -> float | None:
    """A number of storeys (> 0, may be fractional: '2.5') or None."""
    if value is None or isinstance(value, bool):
        return None
    try:
        n = float(value) if isinstance(value, (int, float, np.integer, np.floating)) else _num(str(value).strip())
    except ValueError:
        return None
    if not math.isfinite(n) or n <= 0.0 or n > max_levels:
        return None
    return n


def _parse_class(v: Any, where: str) -> BuildingClass:
    if isinstance(v, BuildingClass):
        return v
    try:
        return BuildingClass(str(v).strip().lower())
    except ValueError:
        names = ", ".join(c.value for c in BuildingClass)
        raise WorldDataError(f"{where}: unknown building class {v!r} (one of {names})") from None


def _positive(v: Any, where: str, allow_zero: bool = False) -> float:
    try:
        x = float(v)
    except (TypeError, ValueError):
        raise WorldDataError(f"{where}: expected a number, got {v!r}") from None
    if not math.isfinite(x) or x < 0 or (x == 0 and not allow_zero):
        raise WorldDataError(f"{where}: expected a number {'>=' if allow_zero else '>'} 0, got {v!r}")
    return x


def _keys(v: Any, where: str) -> tuple[str, ...]:
    if isinstance(v, str):
        return (v,)
    if isinstance(v, (list, tuple)) and all(isinstance(x, str) for x in v):
        return tuple(v)
    raise WorldDataError(f"{where}: expected a string or a list of strings, got {v!r}")


def _table(v: Any, where: str) -> dict:
    if not isinstance(v, Mapping):
        raise WorldDataError(f"{where}: expected a table (dict), got {type(v).__name__}")
    return dict(v)


_NAMES = one_of(STRING, array_of(STRING))

#: The schema of a tag mapping table (a world file's ``[source.mapping]``): one entry per
#: :class:`TagMapping` field; values are range-checked by the dataclass itself.
TAG_MAPPING = Table({
    "class_key": STRING, "classes": Table(values=STRING), "ignored_reasons": Table(values=STRING),
    "default_class": STRING, "min_area_m2": NUMBER, "height_keys": _NAMES, "height_unit": STRING,
    "max_height_m": NUMBER, "levels_keys": _NAMES, "level_height_m": NUMBER, "class_heights": Table(values=NUMBER),
    "use_ele": BOOLEAN, "ele_key": STRING,
    "reclass": TableArray(Table({"value": STRING, "to": STRING, "max_area_m2": NUMBER, "max_levels": NUMBER})),
})

#: The schema of a field mapping table (a GeoJSON world's ``[source.fields]``): one entry per
#: :class:`FieldMapping` field.
FIELD_MAPPING = Table({
    "class_field": _NAMES, "values": Table(values=STRING), "default_value": STRING, "height_fields": _NAMES,
    "height_unit": STRING, "levels_fields": _NAMES, "ele_fields": _NAMES, "ele_unit": STRING, "id_field": STRING,
    "skip": Table(values=_NAMES),
})


class Classification(NamedTuple):
    """What :meth:`TagMapping.classify` returns (unpacks as a 4-tuple)."""

    cls: BuildingClass
    height: float
    height_rule: str
    ignored_reason: str


@dataclass
class TagMapping:
    """OSM-style tags -> class, height and base. Every field is documented in the module docstring.

    ``classes``: building value -> class (merged over the defaults by :meth:`from_dict`);
    ``ignored_reasons``: value -> reason for values that map to IGNORED (default
    ``'<class_key>=<value>'`` for values added without one).
    """

    class_key: str = "building"
    classes: dict[str, BuildingClass] = field(default_factory=lambda: dict(_DEFAULT_CLASSES))
    ignored_reasons: dict[str, str] = field(default_factory=lambda: dict(_DEFAULT_REASONS))
    default_class: BuildingClass = BuildingClass.OBSTACLE
    min_area_m2: float = 30.0
    height_keys: tuple[str, ...] = ("height",)
    height_unit: str = "m"
    max_height_m: float = 1000.0
    levels_keys: tuple[str, ...] = ("building:levels",)
    level_height_m: float = 3.0
    class_heights: dict[BuildingClass, float] = field(default_factory=lambda: dict(_DEFAULT_HEIGHTS))
    use_ele: bool = False
    ele_key: str = "ele"
    #: Re-classification rules applied after the class table, e.g. Portland's import tags
    #: duplexes as 'apartments', so {value = "apartments", to = "medium", max_area_m2 = 250,
    #: max_levels = 2} turns small low apartment buildings into duplexes. Keys: value (the
    #: class-key value), to (class), optional max_area_m2 and max_levels (both must hold).
    reclass: tuple = ()
    #: Where the table sits in its file, for error messages ('mapping', 'source.mapping'); not a field.
    where: InitVar[str] = "mapping"

    def __post_init__(self, where: str) -> None:
        w = where
        self.classes = {str(k).strip().lower(): _parse_class(v, f"{w}.classes.{k}")
                        for k, v in self.classes.items()}
        self.ignored_reasons = {str(k).strip().lower(): str(v) for k, v in self.ignored_reasons.items()}
        self.default_class = _parse_class(self.default_class, f"{w}.default_class")
        self.class_heights = {**_DEFAULT_HEIGHTS, **{
            _parse_class(k, f"{w}.class_heights"): _positive(v, f"{w}.class_heights.{k}")
            for k, v in self.class_heights.items()}}
        self.min_area_m2 = _positive(self.min_area_m2, f"{w}.min_area_m2", allow_zero=True)
        self.level_height_m = _positive(self.level_height_m, f"{w}.level_height_m")
        self.max_height_m = _positive(self.max_height_m, f"{w}.max_height_m")
        self.height_keys = _keys(self.height_keys, f"{w}.height_keys")
        self.levels_keys = _keys(self.levels_keys, f"{w}.levels_keys")
        if str(self.height_unit).lower() not in ("m", "ft"):
            raise WorldDataError(f"{w}.height_unit: expected 'm' or 'ft', got {self.height_unit!r}")
        self.height_unit = str(self.height_unit).lower()
        if not isinstance(self.use_ele, bool):
            raise WorldDataError(f"{w}.use_ele: expected true or false, got {self.use_ele!r}")
        rules = []
        for k, r in enumerate(self.reclass or ()):
            where = f"{w}.reclass[{k}]"
            if not isinstance(r, Mapping) or "value" not in r or "to" not in r:
                raise WorldDataError(f"{where}: expected a table with value and to")
            extra = set(r) - {"value", "to", "max_area_m2", "max_levels"}
            if extra:
                raise WorldDataError(f"{where}: unknown key {sorted(extra)[0]!r}")
            rules.append({"value": str(r["value"]).strip().lower(), "to": _parse_class(r["to"], f"{where}.to"),
                          **{k: _positive(r[k], f"{where}.{k}") for k in ("max_area_m2", "max_levels") if k in r}})
        self.reclass = tuple(rules)

    @classmethod
    def from_dict(cls, d: Mapping[str, Any] | None, where: str = "mapping") -> TagMapping:
        """From a dict / TOML table (checked against :data:`TAG_MAPPING`). ``classes``,
        ``ignored_reasons`` and ``class_heights`` are merged over the defaults; unknown keys, wrong
        types or bad values raise a one-line WorldDataError naming ``where`` (the table's path in
        its file) and, for a misspelt key, the nearest known one."""
        d = dict(d or {})
        check(d, TAG_MAPPING, where=where, error=WorldDataError)
        kw = dict(d)   # checked: classes, ignored_reasons and class_heights are tables
        if "classes" in d:
            kw["classes"] = {**_DEFAULT_CLASSES, **d["classes"]}
        if "ignored_reasons" in d:
            kw["ignored_reasons"] = {**_DEFAULT_REASONS, **d["ignored_reasons"]}
        if "class_heights" in d:
            kw["class_heights"] = dict(d["class_heights"])
        return cls(**kw, where=where)

    def to_dict(self) -> dict[str, Any]:
        """The inverse of :meth:`from_dict` (plain strings, numbers, lists and tables)."""
        return {"class_key": self.class_key,
                "classes": {k: v.value for k, v in self.classes.items()},
                "ignored_reasons": dict(self.ignored_reasons),
                "default_class": self.default_class.value, "min_area_m2": self.min_area_m2,
                "height_keys": list(self.height_keys), "height_unit": self.height_unit,
                "max_height_m": self.max_height_m, "levels_keys": list(self.levels_keys),
                "level_height_m": self.level_height_m,
                "class_heights": {k.value: v for k, v in self.class_heights.items()},
                "use_ele": self.use_ele, "ele_key": self.ele_key,
                "reclass": [{**r, "to": r["to"].value} for r in self.reclass]}

    # -- per feature -------------------------------------------------------------------------

    def building_value(self, tags: Mapping[str, Any]) -> str | None:
        """The normalised class-key value ('yes', 'house', ...), or None when not a building."""
        v = tags.get(self.class_key)
        if v is None:
            return "yes" if tags.get(CLASS_TAG) else None
        v = str(v).split(";")[0].strip().lower()
        if v in ("", "no"):
            return "yes" if tags.get(CLASS_TAG) else None
        return v

    def is_building(self, tags: Mapping[str, Any]) -> bool:
        return self.building_value(tags) is not None

    def known_value(self, value: str) -> bool:
        return str(value).strip().lower() in self.classes

    def base_class(self, tags: Mapping[str, Any]) -> tuple[BuildingClass, str]:
        """(class, ignored reason) from the tags alone, before the area rule."""
        direct = str(tags.get(CLASS_TAG) or "").strip().lower()
        if direct in BuildingClass._value2member_map_:
            c = BuildingClass(direct)
            return c, (str(tags.get(REASON_TAG) or f"{CLASS_TAG}=ignored") if c is BuildingClass.IGNORED else "")
        v = self.building_value(tags) or "yes"
        c = self.classes.get(v, self.default_class)
        if c is BuildingClass.IGNORED:
            return c, self.ignored_reasons.get(v, f"{self.class_key}={v}")
        return c, ""

    def height(self, tags: Mapping[str, Any], cls: BuildingClass) -> tuple[float, str]:
        """(height m, rule) by the rules height tag -> levels x level height -> class default."""
        for k in self.height_keys:
            h = parse_height(tags.get(k), self.height_unit, self.max_height_m)
            if h is not None:
                return h, "height"
        for k in self.levels_keys:
            n = parse_levels(tags.get(k))
            if n is not None and n * self.level_height_m <= self.max_height_m:
                return n * self.level_height_m, "levels"
        return float(self.class_heights[cls]), "class_default"

    def unusable_height_values(self, tags: Mapping[str, Any]) -> list[str]:
        """'key=value' for height/levels tags present but not usable (for the import summary)."""
        bad = [f"{k}={tags[k]!r}" for k in self.height_keys
               if tags.get(k) not in (None, "") and parse_height(tags[k], self.height_unit, self.max_height_m) is None]
        bad += [f"{k}={tags[k]!r}" for k in self.levels_keys
                if tags.get(k) not in (None, "") and parse_levels(tags[k]) is None]
        return bad

    def classify(self, tags: Mapping[str, Any], area_m2: float) -> Classification:
        """One feature: (tags, footprint area m2) -> (class, height m, height rule, ignored reason)."""
        c, reason = self.base_class(tags)
        if self.reclass and not tags.get(CLASS_TAG):
            v = self.building_value(tags) or "yes"
            for r in self.reclass:
                if v != r["value"] or not area_m2 <= r.get("max_area_m2", math.inf):
                    continue
                levels = next((n for n in (parse_levels(tags.get(k)) for k in self.levels_keys) if n is not None), None)
                if "max_levels" in r and (levels is None or levels > r["max_levels"]):
                    continue
                c, reason = r["to"], ("reclass" if r["to"] is BuildingClass.IGNORED else "")
                break
        if c is not BuildingClass.IGNORED and not area_m2 >= self.min_area_m2:
            c, reason = BuildingClass.IGNORED, f"footprint < {self.min_area_m2:g} m2"
        h, rule = self.height(tags, c)
        return Classification(c, h, rule, reason)

    def base(self, tags: Mapping[str, Any], origin_alt: float = 0.0) -> float:
        """Base elevation (m, relative to the frame origin): 0 unless ``use_ele``."""
        if not self.use_ele:
            return 0.0
        e = parse_ele(tags.get(self.ele_key))
        return 0.0 if e is None else e - origin_alt


def parse_ele(v: Any) -> float | None:
    """An elevation in metres ('90.5', '90.5 m', 90) within -1000..10000 m, or None."""
    if v is None or isinstance(v, bool):
        return None
    try:
        e = float(v) if isinstance(v, (int, float)) else _num(str(v).strip().removesuffix("m").strip())
    except ValueError:
        return None
    return e if math.isfinite(e) and -1000.0 < e < 10000.0 else None


def classify_feature(tags: Mapping[str, Any], area_m2: float, mapping: TagMapping | None = None) -> Classification:
    """(tags dict, area m2) -> (BuildingClass, height, height_rule, ignored_reason)."""
    return (mapping or TagMapping()).classify(tags, area_m2)


# -- GeoJSON / shapefile-style attribute fields -------------------------------------------------


@dataclass
class FieldMapping:
    """Feature properties -> OSM-style tags for :class:`TagMapping`.

    class_field: property (or list, first non-empty wins) holding the building type, e.g.
    'BLDG_TYPE', 'BLDG_USE', 'building', a zoning code. values: raw value (case-insensitive) ->
    a class name ('sparse', 'medium', 'dense', 'obstacle', 'ignored') or an OSM building value
    ('house', 'garage', ...); raw values not in the table are used as the building value
    themselves (so OSM-style values work unmapped; anything else becomes an obstacle, counted in
    a warning). default_value: building value when no class field is present. height_fields
    (e.g. 'height', 'MAX_HEIGHT', 'AVG_HEIGHT', a roof height), first usable wins, bare numbers in
    height_unit ('m' or 'ft'); levels_fields (e.g. 'NUM_STORY', 'building:levels'); ele_fields
    with ele_unit; id_field: property used in the source id when the feature has no 'id'.
    skip: property -> values (case-insensitive) of features that are not buildings at all (an
    export's district outline, a parcel, a label: ``{"feature_type": ["Region"]}``): such a
    feature is skipped with one warning line naming it, before its geometry is read.
    """

    class_field: tuple[str, ...] = ("building", "BLDG_TYPE", "BLDG_USE")
    values: dict[str, str] = field(default_factory=dict)
    default_value: str = "yes"
    height_fields: tuple[str, ...] = ("height", "MAX_HEIGHT", "AVG_HEIGHT")
    height_unit: str = "m"
    levels_fields: tuple[str, ...] = ("building:levels", "NUM_STORY")
    ele_fields: tuple[str, ...] = ("ele",)
    ele_unit: str = "m"
    id_field: str | None = None
    skip: dict[str, tuple[str, ...]] = field(default_factory=dict)
    #: Where the table sits in its file, for error messages ('fields', 'source.fields'); not a field.
    where: InitVar[str] = "fields"

    def __post_init__(self, where: str) -> None:
        w = where
        self.class_field = _keys(self.class_field, f"{w}.class_field")
        self.height_fields = _keys(self.height_fields, f"{w}.height_fields")
        self.levels_fields = _keys(self.levels_fields, f"{w}.levels_fields")
        self.ele_fields = _keys(self.ele_fields, f"{w}.ele_fields")
        self.values = {str(k).strip().lower(): str(v).strip() for k, v in _table(self.values, f"{w}.values").items()}
        for u in ("height_unit", "ele_unit"):
            if str(getattr(self, u)).lower() not in ("m", "ft"):
                raise WorldDataError(f"{w}.{u}: expected 'm' or 'ft', got {getattr(self, u)!r}")
            setattr(self, u, str(getattr(self, u)).lower())
        if self.id_field is not None and not isinstance(self.id_field, str):
            raise WorldDataError(f"{w}.id_field: expected a string, got {self.id_field!r}")
        self.skip = {str(k): tuple(str(x).strip().lower() for x in _keys(v, f"{w}.skip.{k}"))
                     for k, v in _table(self.skip, f"{w}.skip").items()}

    def skip_reason(self, props: Mapping[str, Any]) -> str | None:
        """Why a feature is not a building (its property matched :attr:`skip`), or None."""
        for k, values in self.skip.items():
            v = props.get(k)
            if v is not None and not isinstance(v, (dict, list)) and str(v).strip().lower() in values:
                return f"{k} = {v!r}: not a building (fields.skip)"
        return None

    @classmethod
    def from_dict(cls, d: Mapping[str, Any] | None, where: str = "fields") -> FieldMapping:
        """From a dict / TOML table (checked against :data:`FIELD_MAPPING`): unknown keys, wrong
        types or bad values raise a one-line WorldDataError naming ``where`` (the table's path in
        its file) and, for a misspelt key, the nearest known one."""
        d = dict(d or {})
        check(d, FIELD_MAPPING, where=where, error=WorldDataError)
        return cls(**d, where=where)

    def class_value(self, props: Mapping[str, Any]) -> tuple[str | None, Any]:
        """(field name, raw value) of the first non-empty class field, or (None, None)."""
        for f in self.class_field:
            v = props.get(f)
            if v is not None and not isinstance(v, (dict, list)) and str(v).strip() != "":
                return f, v
        return None, None

    def to_tags(self, props: Mapping[str, Any]) -> dict[str, str]:
        """OSM-style tags ('building', 'height', 'building:levels', 'ele', 'scmp:class') plus the
        original properties (as strings) for reference."""
        tags = {str(k): ("" if v is None else str(v)) for k, v in props.items()
                if not isinstance(v, (dict, list))}
        for k in ("building", "height", "building:levels", "ele", CLASS_TAG, REASON_TAG):
            tags.pop(k, None)
        f, raw = self.class_value(props)
        if f is None:
            tags["building"] = self.default_value
        else:
            target = self.values.get(str(raw).strip().lower(), str(raw).strip())
            if target.lower() in {c.value for c in BuildingClass}:
                tags[CLASS_TAG] = target.lower()
                tags["building"] = str(raw)
                if target.lower() == BuildingClass.IGNORED.value:
                    tags[REASON_TAG] = f"{f}={raw}"
            else:
                tags["building"] = target
        # a value present but unusable is kept as the tag, so the import summary names it
        h, raw = _first_usable(props, self.height_fields, lambda v: parse_height(v, self.height_unit))
        if h is not None or raw is not None:
            tags["height"] = f"{h:.3f} m" if h is not None else raw
        n, raw = _first_usable(props, self.levels_fields, parse_levels)
        if n is not None or raw is not None:
            tags["building:levels"] = f"{n:g}" if n is not None else raw
        e, _ = _first_usable(props, self.ele_fields, parse_ele)
        if e is not None:
            tags["ele"] = f"{e * (_FT if self.ele_unit == 'ft' else 1.0):.3f}"
        return tags


def _first_usable(props: Mapping[str, Any], names: tuple[str, ...],
                  parse: Callable[[Any], float | None]) -> tuple[float | None, str | None]:
    """(parsed value of the first property in ``names`` that parses, None) or, when none does,
    (None, the first present non-empty raw value as text, or None)."""
    raw = None
    for f in names:
        v = props.get(f)
        x = parse(v)
        if x is not None:
            return x, None
        if raw is None and v not in (None, ""):
            raw = str(v)
    return None, raw
