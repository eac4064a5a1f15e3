"""Rendered building geometry with a roof per building type (visuals only; ENU metres, z up).

Part of the city look (:mod:`scmp_sim.sim.look`): the city model (:mod:`scmp_sim.world`) knows
footprints, classes and heights, not roof forms. The simulator's collision meshes stay plain
extrusions (:mod:`scmp_sim.world.mesh`) of the same cleaned footprint
(:func:`scmp_sim.world.footprints.footprint_polygons`); the render
clients (PyBullet TinyRenderer) get one body per building whose triangles carry a surface kind
(:data:`SURFACES`), so walls, roof halves, roof details and trim take different colours.

* :func:`roof_spec` draws a :class:`RoofSpec` for a building: shape by class from
  ``roof_types.toml`` (:func:`load_roof_table`; an OSM ``roof:shape`` tag wins), pitch, eave
  overhang, parapet, flat-roof details, duplex party wall. Deterministic in (seed, source id).
* :func:`render_geometry` builds the triangles; :func:`surface_height` gives the z of the top of
  that geometry at points (for the renderer's shadow height raster).

Pitched roofs (gable, hip, skillion) are a height field over the footprint's frame: u along the
ridge (``ridge_angle_rad``, the long side of the minimum rotated rectangle), v across, origin at
the centre of the footprint's bounding rectangle in that frame, half length ``hl``, half width
``hw``; with ``t = tan(pitch)`` and the eave height ``e`` above the base::

    gable:    z = base + e + t * (hw - |v|)
    hip:      z = base + e + t * min(hw - |v|, hl - |u|)
    skillion: z = base + e + t * (hw - v)          (high side at v = -hw, low eave at v = +hw)

The top of the roof is at ``base + ridge_height_m`` and ``ridge_height_m = height`` (minus the
fire wall's 0.4 m on a party-wall duplex), so the render stays within the collision box. For a
skillion the top is the high side's overhang edge (v = -hw - overhang). The eave is
``ridge - t * span`` (span hw, or 2 hw + overhang for a skillion); where that eave would fall
below ``max(0.4 h, min(2.2 m, 0.6 h))`` the pitch is lowered until it does not, and a pitch that
ends below 5 deg gives a flat roof (numbers: ``[geometry]`` of the table). The roof surface
extends ``overhang_m`` beyond the walls (footprint buffered, mitre joins) on the same height
field, so the eaves droop below the eave line; the underside is left open. Walls run along every
ring edge (exterior and holes) from the base to the roof height at the wall, each edge split
where it crosses a kink line of the height field, so a gable end rises to the ridge.

Flat roofs: the deck at ``base + height``; a parapet ring (footprint minus footprint buffered by
-0.3 m) rising ``parapet_m`` above the deck (cap and inner face 'trim'; the outer face continues
the wall, 'wall'); boxes on the deck ('detail'). Parapets and details are the only geometry above
``base + height`` (by up to the parapet and the tallest detail).

MultiPolygon footprints get one height field over the whole footprint's rectangle (one spec per
building, one ridge), each part with its own walls; simple, and Portland has none. Footprints
under 4 m2 or under 2 m wide get a flat roof.

Imports: numpy, shapely, mapbox_earcut (no trimesh), :mod:`scmp_sim.schema` (the table's shape),
:mod:`scmp_sim.world.city` and :mod:`scmp_sim.world.footprints`.
"""

from __future__ import annotations

import functools
import math
import zlib
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import mapbox_earcut
import numpy as np
import shapely
from shapely.geometry import MultiPolygon, Polygon
from shapely.geometry.polygon import orient

from scmp_sim.schema import INTEGER, NUMBER, Table, array_of, check, read_toml
from scmp_sim.world.city import Building, BuildingClass, WorldDataError
from scmp_sim.world.footprints import footprint_polygons, polygon_parts

__all__ = [
    "DEFAULT_TABLE",
    "OSM_ROOF_SHAPES",
    "SHAPES",
    "SURFACES",
    "ClassRoofs",
    "RenderGeometry",
    "RoofSpec",
    "RoofTable",
    "load_roof_table",
    "render_geometry",
    "roof_spec",
    "surface_height",
]

#: Surface kind of a face; a face's ``surface`` value is an index into this tuple.
SURFACES: tuple[str, ...] = ("wall", "roof", "roof_b", "detail", "trim")
WALL, ROOF, ROOF_B, DETAIL, TRIM = range(5)

#: Roof shapes, as RoofSpec.shape names them.
SHAPES: tuple[str, ...] = ("gable", "hip", "flat", "skillion")
PITCHED: tuple[str, ...] = ("gable", "hip", "skillion")

#: OSM ``roof:shape`` values (https://wiki.openstreetmap.org/wiki/Key:roof:shape) -> shape.
#: pyramidal and half-hipped render as hip, lean_to as skillion; other values: the class draw.
OSM_ROOF_SHAPES: Mapping[str, str] = {
    "gabled": "gable", "hipped": "hip", "flat": "flat", "skillion": "skillion",
    "pyramidal": "hip", "half-hipped": "hip", "lean_to": "skillion"}

#: The shipped table, beside this module.
DEFAULT_TABLE = Path(__file__).with_name("roof_types.toml")


# --- the table ----------------------------------------------------------------------------------

_RANGE = array_of(NUMBER, "an array of 2 finite numbers [low, high]", length=2)
_CLASS_TABLE = Table(keys={
    "shapes": Table(values=NUMBER, name="a table of shape = probability"),
    "pitch_deg": _RANGE, "overhang_m": _RANGE, "parapet_m": _RANGE,
    "party_wall": NUMBER, "stair": NUMBER, "hvac_area_m2": NUMBER, "hvac_max": INTEGER},
    required=("shapes", "pitch_deg", "overhang_m", "parapet_m", "party_wall", "stair", "hvac_area_m2",
              "hvac_max"))
_GEOMETRY_KEYS = ("eave_min_m", "eave_min_fraction", "eave_low_fraction", "min_pitch_deg", "min_area_m2",
                  "min_width_m", "mitre_limit", "parapet_width_m", "detail_margin_m", "fire_wall_width_m",
                  "fire_wall_height_m")
_GEOMETRY_RANGES = ("stair_side_m", "stair_height_m", "hvac_side_m", "hvac_height_m")
_TABLE = Table(keys={
    "geometry": Table(keys={**{k: NUMBER for k in _GEOMETRY_KEYS}, **{k: _RANGE for k in _GEOMETRY_RANGES}},
                      required=_GEOMETRY_KEYS + _GEOMETRY_RANGES),
    "classes": Table(keys={c.value: _CLASS_TABLE for c in BuildingClass},
                     required=tuple(c.value for c in BuildingClass))},
    required=("geometry", "classes"))


@dataclass(frozen=True)
class ClassRoofs:
    """Roof draws of one building class. shapes: (shape, probability) pairs summing to 1;
    ranges (low, high): pitch_deg (degrees), overhang_m, parapet_m (m); party_wall, stair:
    probabilities; hvac_area_m2: roof area per HVAC unit (m2, 0 = none); hvac_max: most units."""

    shapes: tuple[tuple[str, float], ...]
    pitch_deg: tuple[float, float]
    overhang_m: tuple[float, float]
    parapet_m: tuple[float, float]
    party_wall: float
    stair: float
    hvac_area_m2: float
    hvac_max: int

    def shape_probabilities(self) -> dict[str, float]:
        return dict(self.shapes)


@dataclass(frozen=True)
class RoofTable:
    """Roof forms per class (``classes``: BuildingClass value -> :class:`ClassRoofs`) and the
    geometry constants (metres, degrees; meanings and sources in ``roof_types.toml``)."""

    classes: Mapping[str, ClassRoofs]
    eave_min_m: float
    eave_min_fraction: float
    eave_low_fraction: float
    min_pitch_deg: float
    min_area_m2: float
    min_width_m: float
    mitre_limit: float
    parapet_width_m: float
    detail_margin_m: float
    fire_wall_width_m: float
    fire_wall_height_m: float
    stair_side_m: tuple[float, float]
    stair_height_m: tuple[float, float]
    hvac_side_m: tuple[float, float]
    hvac_height_m: tuple[float, float]
    source: str = ""

    def of(self, cls: BuildingClass) -> ClassRoofs:
        return self.classes[cls.value]


def _range(v, where: str, lo: float = 0.0, hi: float = math.inf) -> tuple[float, float]:
    a, b = float(v[0]), float(v[1])
    if not (lo <= a <= b <= hi):
        raise ValueError(f"{where} must be [low, high] with {lo:g} <= low <= high <= {hi:g}, got {list(v)}")
    return a, b


def _prob(v, where: str) -> float:
    if not 0.0 <= v <= 1.0:
        raise ValueError(f"{where} must be a probability in [0, 1], got {v!r}")
    return float(v)


def _positive(v, where: str, zero_ok: bool = False) -> float:
    if not (v >= 0 if zero_ok else v > 0):
        raise ValueError(f"{where} must be {'>= 0' if zero_ok else '> 0'}, got {v!r}")
    return float(v)


def table_from_dict(doc: Mapping, source: str = "") -> RoofTable:
    """A RoofTable from a parsed roof_types.toml document; a bad entry is one-line WorldDataError
    naming ``source`` and the key."""
    check(doc, _TABLE, file=source or None, error=WorldDataError)
    try:
        g = doc["geometry"]
        for k in _GEOMETRY_KEYS:
            _positive(g[k], f"geometry.{k}", zero_ok=k in ("min_pitch_deg", "min_area_m2"))
        for k in ("eave_min_fraction", "eave_low_fraction"):
            if g[k] >= 1:
                raise ValueError(f"geometry.{k} must be < 1, got {g[k]!r}")
        if g["min_pitch_deg"] >= 89:
            raise ValueError(f"geometry.min_pitch_deg must be < 89, got {g['min_pitch_deg']!r}")
        ranges = {k: _range(g[k], f"geometry.{k}") for k in _GEOMETRY_RANGES}
        if ranges["stair_side_m"][0] <= 0 or ranges["hvac_side_m"][0] <= 0:
            raise ValueError("geometry.stair_side_m and geometry.hvac_side_m must be > 0")
        classes = {}
        for c in BuildingClass:
            d, w = doc["classes"][c.value], f"classes.{c.value}"
            shapes = []
            for s, p in d["shapes"].items():
                if s not in SHAPES:
                    raise ValueError(f"{w}.shapes: unknown shape {s!r} (known: {', '.join(SHAPES)})")
                shapes.append((s, _prob(p, f"{w}.shapes.{s}")))
            total = sum(p for _, p in shapes)
            if abs(total - 1.0) > 1e-6:
                raise ValueError(f"{w}.shapes must sum to 1, got {total:g}")
            classes[c.value] = ClassRoofs(
                shapes=tuple(shapes), pitch_deg=_range(d["pitch_deg"], f"{w}.pitch_deg", 0.0, 89.0),
                overhang_m=_range(d["overhang_m"], f"{w}.overhang_m", 0.0, 5.0),
                parapet_m=_range(d["parapet_m"], f"{w}.parapet_m", 0.0, 5.0),
                party_wall=_prob(d["party_wall"], f"{w}.party_wall"), stair=_prob(d["stair"], f"{w}.stair"),
                hvac_area_m2=_positive(d["hvac_area_m2"], f"{w}.hvac_area_m2", zero_ok=True),
                hvac_max=int(_positive(d["hvac_max"], f"{w}.hvac_max", zero_ok=True)))
    except ValueError as e:
        raise WorldDataError(f"{source}: {e}" if source else str(e)) from None
    return RoofTable(classes=classes, **{k: float(g[k]) for k in _GEOMETRY_KEYS}, **ranges, source=source)


@functools.lru_cache(maxsize=8)
def _load_cached(path: str, mtime_ns: int) -> RoofTable:
    return table_from_dict(read_toml(path, WorldDataError), str(path))


def load_roof_table(path: str | Path | None = None) -> RoofTable:
    """The roof table from ``path`` (default: the shipped ``roof_types.toml`` beside this module),
    read once per file version. A missing, unparsable or invalid file is a one-line
    WorldDataError naming the file and the key."""
    p = Path(path) if path is not None else DEFAULT_TABLE
    try:
        mtime = p.stat().st_mtime_ns
    except OSError as e:
        raise WorldDataError(f"{p}: cannot read: {e.strerror or e}") from None
    return _load_cached(str(p), mtime)


# --- the spec -----------------------------------------------------------------------------------

Box = tuple[float, float, float, float, float, float]


@dataclass(frozen=True)
class RoofSpec:
    """The roof of one building (metres, radians, degrees; heights above ``Building.base``).

    shape: 'gable' | 'hip' | 'flat' | 'skillion'; pitch_deg: slope of the roof planes (0 flat);
    ridge_angle_rad: direction of the ridge (u axis), counter-clockwise from east, in [0, pi);
    overhang_m: eave overhang beyond the walls (pitched only); eave_height_m: height of the roof
    plane's zero line (the wall top at the eaves; the deck for flat); parapet_m: parapet height
    above the deck (flat only); details: boxes on a flat deck, each (cx, cy, sx, sy, sz, angle):
    centre (ENU m), side along ``angle``, side across, height above the deck, angle (rad);
    party_wall: a fire wall across the ridge at mid length, the halves 'roof' (u < 0) and
    'roof_b' (u >= 0). Beyond the lead's fields: ridge_height_m, the top of the roof planes;
    parapet_width_m, fire_wall_width_m, fire_wall_height_m, mitre_limit from the table (so that
    render_geometry needs no table).
    """

    shape: str
    pitch_deg: float
    ridge_angle_rad: float
    overhang_m: float
    eave_height_m: float
    parapet_m: float = 0.0
    details: tuple[Box, ...] = ()
    party_wall: bool = False
    ridge_height_m: float = 0.0
    parapet_width_m: float = 0.3
    fire_wall_width_m: float = 0.3
    fire_wall_height_m: float = 0.4
    mitre_limit: float = 2.0

    def __post_init__(self) -> None:
        if self.shape not in SHAPES:
            raise ValueError(f"roof shape must be one of {', '.join(SHAPES)}, got {self.shape!r}")


def _long_axis(g) -> float:
    """Direction (rad, [0, pi)) of the long side of the minimum rotated rectangle of ``g``."""
    r = shapely.oriented_envelope(g)
    c = np.asarray(r.exterior.coords if isinstance(r, Polygon) else r.coords)
    if len(c) < 2:
        return 0.0
    e0 = c[1] - c[0]
    e1 = c[2] - c[1] if len(c) > 2 else np.zeros(2)
    e = e0 if np.hypot(*e0) >= np.hypot(*e1) else e1
    return float(math.atan2(e[1], e[0]) % math.pi)


@dataclass(frozen=True)
class _Frame:
    """u along the ridge, v across (v = u rotated +90 deg), origin (cx, cy); half extents."""

    cx: float
    cy: float
    c: float
    s: float
    hl: float
    hw: float

    def uv(self, x, y):
        dx, dy = np.asarray(x, float) - self.cx, np.asarray(y, float) - self.cy
        return dx * self.c + dy * self.s, -dx * self.s + dy * self.c

    def xy(self, u, v):
        u, v = np.asarray(u, float), np.asarray(v, float)
        return self.cx + u * self.c - v * self.s, self.cy + u * self.s + v * self.c


def _frame(parts: list[Polygon], angle: float) -> _Frame:
    c, s = math.cos(angle), math.sin(angle)
    xy = np.vstack([np.asarray(p.exterior.coords) for p in parts])
    u = xy[:, 0] * c + xy[:, 1] * s
    v = -xy[:, 0] * s + xy[:, 1] * c
    uc, vc = (u.min() + u.max()) / 2, (v.min() + v.max()) / 2
    return _Frame(float(uc * c - vc * s), float(uc * s + vc * c), c, s, float(u.max() - u.min()) / 2,
                  float(v.max() - v.min()) / 2)


def _rng(seed: int, source_id: str) -> np.random.Generator:
    return np.random.default_rng([int(seed) % 2**32, zlib.crc32(source_id.encode())])


def _u(rng: np.random.Generator, r: tuple[float, float]) -> float:
    x = rng.random()
    return float(r[0] + (r[1] - r[0]) * x)


def _eave_floor(h: float, t: RoofTable) -> float:
    """Lowest eave (m above base) of a building of height ``h``: at least eave_min_m (2.2 m),
    at most eave_low_fraction (60 %) of the height for low sheds, never under eave_min_fraction
    (40 %) of the height."""
    return max(t.eave_min_fraction * h, min(t.eave_min_m, t.eave_low_fraction * h))


def _draw_shape(cr: ClassRoofs, x: float) -> str:
    acc = 0.0
    for s, p in cr.shapes:
        acc += p
        if x < acc:
            return s
    return next((s for s, p in reversed(cr.shapes) if p > 0), "flat")


def _box_polygon(d: Box) -> Polygon:
    cx, cy, sx, sy, _, a = d
    c, s = math.cos(a), math.sin(a)
    pts = [(cx + c * du - s * dv, cy + s * du + c * dv)
           for du, dv in ((-sx / 2, -sy / 2), (sx / 2, -sy / 2), (sx / 2, sy / 2), (-sx / 2, sy / 2))]
    return Polygon(pts)


def _place_details(rng: np.random.Generator, region, angle: float, sizes: list[tuple[float, float, float]],
                   tries: int = 12) -> tuple[Box, ...]:
    """Boxes of ``sizes`` (sx, sy, sz) placed at random inside ``region``, not overlapping each
    other; a box that fits nowhere in ``tries`` draws is left out."""
    if region is None or region.is_empty:
        return ()
    x0, y0, x1, y1 = region.bounds
    placed: list[Box] = []
    polys: list[Polygon] = []
    for sx, sy, sz in sizes:
        for _ in range(tries):
            cx, cy = x0 + (x1 - x0) * rng.random(), y0 + (y1 - y0) * rng.random()
            d = (float(cx), float(cy), sx, sy, sz, angle)
            p = _box_polygon(d)
            if region.contains(p) and not any(p.intersects(q) for q in polys):
                placed.append(d)
                polys.append(p.buffer(0.3))      # keep a walkway between units (assumption)
                break
    return tuple(placed)


def roof_spec(b: Building, seed: int = 0, table: RoofTable | None = None) -> RoofSpec:
    """The roof of ``b``, drawn from ``table`` (default :func:`load_roof_table`) by its class.

    Deterministic in (seed, b.source_id): the generator is seeded with (seed mod 2^32,
    crc32(source_id)). An OSM ``roof:shape`` tag in :data:`OSM_ROOF_SHAPES` fixes the shape; any
    other value falls back to the class draw. Tiny or thin footprints (min_area_m2, min_width_m)
    and roofs whose pitch the eave rule would push under min_pitch_deg are flat.
    """
    t = table if table is not None else load_roof_table()
    cr = t.of(b.cls)
    rng = _rng(seed, b.source_id)
    # fixed draw order, so one value changing leaves the others' draws alone
    x_shape, x_pitch, x_over, x_par, x_party = (float(rng.random()) for _ in range(5))
    parts = footprint_polygons(b)
    h = float(b.height)
    if not (math.isfinite(h) and h > 0):
        raise WorldDataError(f"building {b.source_id}: height must be > 0, got {b.height!r}")
    angle = _long_axis(shapely.MultiPolygon(parts) if len(parts) > 1 else parts[0])
    fr = _frame(parts, angle)
    tag = str(b.tags.get("roof:shape", "")).strip().lower() if b.tags else ""
    shape = OSM_ROOF_SHAPES.get(tag) or _draw_shape(cr, x_shape)
    area = sum(p.area for p in parts)
    if area < t.min_area_m2 or 2 * fr.hw < t.min_width_m:
        shape = "flat"
    common = {"ridge_angle_rad": angle, "parapet_width_m": t.parapet_width_m,
              "fire_wall_width_m": t.fire_wall_width_m, "fire_wall_height_m": t.fire_wall_height_m,
              "mitre_limit": t.mitre_limit}
    if shape in PITCHED:
        pitch = cr.pitch_deg[0] + (cr.pitch_deg[1] - cr.pitch_deg[0]) * x_pitch
        overhang = cr.overhang_m[0] + (cr.overhang_m[1] - cr.overhang_m[0]) * x_over
        party = cr.party_wall > 0 and x_party < cr.party_wall
        ridge = h - (t.fire_wall_height_m if party else 0.0)
        span = 2 * fr.hw + overhang if shape == "skillion" else fr.hw
        rise_max = ridge - _eave_floor(h, t)
        tan_p = min(math.tan(math.radians(pitch)), rise_max / span) if span > 0 else 0.0
        if tan_p >= math.tan(math.radians(max(t.min_pitch_deg, 1e-3))):
            return RoofSpec(shape=shape, pitch_deg=math.degrees(math.atan(tan_p)), overhang_m=overhang,
                            eave_height_m=ridge - tan_p * span, party_wall=party, ridge_height_m=ridge, **common)
        shape = "flat"
    parapet = cr.parapet_m[0] + (cr.parapet_m[1] - cr.parapet_m[0]) * x_par
    footprint = shapely.MultiPolygon(parts) if len(parts) > 1 else parts[0]
    inner = footprint.buffer(-t.parapet_width_m, join_style="mitre")
    if inner.is_empty or inner.area < 0.25 * area:
        parapet = 0.0                          # too small for a parapet ring: a plain deck
    sizes = []
    if cr.stair > 0 and rng.random() < cr.stair:
        side = _u(rng, t.stair_side_m)
        sizes.append((side, side, _u(rng, t.stair_height_m)))
    if cr.hvac_area_m2 > 0 and cr.hvac_max > 0:
        n = min(cr.hvac_max, int(area / cr.hvac_area_m2 * (0.5 + rng.random())))
        sizes += [(_u(rng, t.hvac_side_m), _u(rng, t.hvac_side_m), _u(rng, t.hvac_height_m)) for _ in range(n)]
    details: tuple[Box, ...] = ()
    if sizes:
        region = footprint.buffer(-(t.detail_margin_m + (t.parapet_width_m if parapet > 0 else 0.0)),
                                  join_style="mitre")
        details = _place_details(rng, region, angle, sizes)
    return RoofSpec(shape="flat", pitch_deg=0.0, overhang_m=0.0, eave_height_m=h, parapet_m=parapet,
                    details=details, party_wall=False, ridge_height_m=h, **common)


# --- geometry -----------------------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class RenderGeometry:
    """Triangles of one rendered building: vertices (n, 3) float64 ENU metres (absolute z),
    faces (m, 3) int64, counter-clockwise seen from outside, surface (m,) uint8 index into
    :data:`SURFACES`. Vertices are not shared between surfaces (flat shading)."""

    vertices: np.ndarray
    faces: np.ndarray
    surface: np.ndarray

    def surface_faces(self, name: str) -> np.ndarray:
        """The faces of one surface kind."""
        return self.faces[self.surface == SURFACES.index(name)]


class _Builder:
    def __init__(self) -> None:
        self.v: list[np.ndarray] = []
        self.f: list[np.ndarray] = []
        self.s: list[np.ndarray] = []
        self.n = 0

    def add(self, v: np.ndarray, f: np.ndarray, sid: int) -> None:
        if len(f) == 0:
            return
        self.v.append(v)
        self.f.append(np.asarray(f, np.int64) + self.n)
        self.s.append(np.full(len(f), sid, np.uint8))
        self.n += len(v)

    def geometry(self) -> RenderGeometry:
        if not self.f:
            return RenderGeometry(np.zeros((0, 3)), np.zeros((0, 3), np.int64), np.zeros(0, np.uint8))
        return RenderGeometry(np.vstack(self.v), np.vstack(self.f), np.concatenate(self.s))


def _triangulate(p: Polygon) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (n, 2) and triangles (m, 3) of a polygon (holes kept), counter-clockwise."""
    rings = [np.asarray(p.exterior.coords)[:-1]] + [np.asarray(r.coords)[:-1] for r in p.interiors]
    rings = [r for r in rings if len(r) >= 3]
    if not rings:
        return np.zeros((0, 2)), np.zeros((0, 3), np.int64)
    xy = np.vstack(rings)
    ends = np.cumsum([len(r) for r in rings]).astype(np.uint32)
    tri = np.asarray(mapbox_earcut.triangulate_float64(xy, ends), np.int64).reshape(-1, 3)
    if len(tri):
        a, b, c = xy[tri[:, 0]], xy[tri[:, 1]], xy[tri[:, 2]]
        cross = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0])
        flip = cross < 0
        tri[flip] = tri[flip][:, [0, 2, 1]]
        tri = tri[np.abs(cross) > 1e-12]
    return xy, tri


class _Field:
    """The pitched roof's height field: z = base + eave + t * f(u, v), f piecewise linear; its
    planar pieces (uv polygons, f coefficients) and kink lines (a u + b v + c = 0)."""

    def __init__(self, spec: RoofSpec, fr: _Frame, base: float) -> None:
        self.fr, self.shape = fr, spec.shape
        self.t = math.tan(math.radians(spec.pitch_deg))
        self.z0 = base + spec.eave_height_m
        hl, hw = fr.hl, fr.hw
        r = 4 * (hl + hw) + 10 * spec.overhang_m + 10.0      # far beyond the roof's outline
        d = hl - hw
        if self.shape == "gable":
            self.pieces = [(Polygon([(-r, 0), (r, 0), (r, r), (-r, r)]), (hw, 0.0, -1.0)),
                           (Polygon([(-r, -r), (r, -r), (r, 0), (-r, 0)]), (hw, 0.0, 1.0))]
            self.kinks = [(0.0, 1.0, 0.0)]
        elif self.shape == "hip":
            if d >= 0:
                self.pieces = [
                    (Polygon([(-d, 0), (d, 0), (d + r, r), (-d - r, r)]), (hw, 0.0, -1.0)),
                    (Polygon([(-d, 0), (-d - r, -r), (d + r, -r), (d, 0)]), (hw, 0.0, 1.0)),
                    (Polygon([(d, 0), (d + r, -r), (d + r, r)]), (hl, -1.0, 0.0)),
                    (Polygon([(-d, 0), (-d - r, r), (-d - r, -r)]), (hl, 1.0, 0.0))]
            else:
                e = -d
                self.pieces = [
                    (Polygon([(0, -e), (r, -e - r), (r, e + r), (0, e)]), (hl, -1.0, 0.0)),
                    (Polygon([(0, -e), (0, e), (-r, e + r), (-r, -e - r)]), (hl, 1.0, 0.0)),
                    (Polygon([(0, e), (r, e + r), (-r, e + r)]), (hw, 0.0, -1.0)),
                    (Polygon([(0, -e), (-r, -e - r), (r, -e - r)]), (hw, 0.0, 1.0))]
            self.kinks = [(0.0, 1.0, 0.0), (1.0, 0.0, 0.0), (1.0, -1.0, -d), (1.0, 1.0, -d), (1.0, 1.0, d),
                          (1.0, -1.0, d)]
        else:  # skillion
            self.pieces = [(Polygon([(-r, -r), (r, -r), (r, r), (-r, r)]), (hw, 0.0, -1.0))]
            self.kinks = []

    def f(self, u: np.ndarray, v: np.ndarray) -> np.ndarray:
        hl, hw = self.fr.hl, self.fr.hw
        if self.shape == "gable":
            return hw - np.abs(v)
        if self.shape == "hip":
            return np.minimum(hw - np.abs(v), hl - np.abs(u))
        return hw - v

    def z(self, x, y) -> np.ndarray:
        u, v = self.fr.uv(x, y)
        return self.z0 + self.t * self.f(u, v)

    def xy_piece(self, p_uv: Polygon) -> Polygon:
        c = np.asarray(p_uv.exterior.coords)
        x, y = self.fr.xy(c[:, 0], c[:, 1])
        return Polygon(np.column_stack([x, y]))


def _ring_points(ring: np.ndarray, fr: _Frame | None, kinks) -> np.ndarray:
    """A closed ring's points (k+1, 2) with every edge split where it crosses a kink line."""
    a, b = ring[:-1], ring[1:]
    if not kinks or fr is None:
        return ring
    ua, va = fr.uv(a[:, 0], a[:, 1])
    ub, vb = fr.uv(b[:, 0], b[:, 1])
    edge = [np.arange(len(a))]
    ss = [np.zeros(len(a))]
    for ka, kb, kc in kinks:
        ga, gb = ka * ua + kb * va + kc, ka * ub + kb * vb + kc
        with np.errstate(divide="ignore", invalid="ignore"):
            s = ga / (ga - gb)
        hit = (ga * gb < 0) & (s > 1e-9) & (s < 1 - 1e-9)
        edge.append(np.nonzero(hit)[0])
        ss.append(s[hit])
    e, s = np.concatenate(edge), np.concatenate(ss)
    order = np.lexsort((s, e))
    e, s = e[order], s[order]
    pts = np.vstack([a[e] + s[:, None] * (b[e] - a[e]), ring[:1]])
    step = np.abs(np.diff(pts, axis=0)).max(axis=1)
    return np.vstack([pts[:-1][step > 1e-9], pts[-1:]])     # two kink lines may cross an edge at one point


def _wall(b: _Builder, pts: np.ndarray, zb: np.ndarray, zt: np.ndarray, sid: int) -> None:
    """Vertical strip along points ``pts`` (k+1, 2), from zb up to zt at each point; faces face
    right of the walking direction (outward for a counter-clockwise exterior ring)."""
    k = len(pts) - 1
    if k < 1:
        return
    v = np.vstack([np.column_stack([pts, zb]), np.column_stack([pts, zt])])
    i = np.arange(k)
    n = k + 1
    f = np.vstack([np.column_stack([i, i + 1, n + i + 1]), np.column_stack([i, n + i + 1, n + i])])
    keep = ~((zt[i] - zb[i] <= 1e-9) & (zt[i + 1] - zb[i + 1] <= 1e-9))
    b.add(v, f[np.concatenate([keep, keep])], sid)


def _rings(p: Polygon) -> list[np.ndarray]:
    """Rings of a counter-clockwise-oriented polygon: exterior CCW, holes CW (interior left)."""
    p = orient(p, 1.0)
    return [np.asarray(p.exterior.coords)] + [np.asarray(r.coords) for r in p.interiors]


def _lift(b: _Builder, p: Polygon, zfun, sid: int) -> None:
    xy, tri = _triangulate(p)
    if len(tri):
        b.add(np.column_stack([xy, zfun(xy[:, 0], xy[:, 1])]), tri, sid)


def _outline(footprint, spec: RoofSpec):
    if spec.shape == "flat" or spec.overhang_m <= 0:
        return footprint
    return footprint.buffer(spec.overhang_m, join_style="mitre", mitre_limit=spec.mitre_limit)


def _strip(fr: _Frame, w: float):
    r = 4 * (fr.hl + fr.hw) + 20.0
    c = np.array([(-w / 2, -r), (w / 2, -r), (w / 2, r), (-w / 2, r)])
    x, y = fr.xy(c[:, 0], c[:, 1])
    return Polygon(np.column_stack([x, y]))


def _pitched(bd: _Builder, b: Building, spec: RoofSpec, parts: list[Polygon], footprint) -> None:
    fr = _frame(parts, spec.ridge_angle_rad)
    hf = _Field(spec, fr, float(b.base))
    outline = _outline(footprint, spec)
    big = 4 * (fr.hl + fr.hw) + 20.0
    halves = ([(Polygon([(-big, -big), (0, -big), (0, big), (-big, big)]), ROOF),
               (Polygon([(0, -big), (big, -big), (big, big), (0, big)]), ROOF_B)] if spec.party_wall else
              [(None, ROOF)])
    for p_uv, (k0, ku, kv) in hf.pieces:
        for half, sid in halves:
            q_uv = p_uv if half is None else p_uv.intersection(half)
            if q_uv.is_empty:
                continue
            for q in polygon_parts(q_uv):
                piece = hf.xy_piece(q)
                for part in polygon_parts(outline.intersection(piece)):
                    if part.area > 1e-9:
                        _lift(bd, part, hf.z, sid)
    for p in parts:
        for ring in _rings(p):
            pts = _ring_points(ring, fr, hf.kinks)
            _wall(bd, pts, np.full(len(pts), float(b.base)), hf.z(pts[:, 0], pts[:, 1]), WALL)
    if spec.party_wall:
        h = spec.fire_wall_height_m
        strip = outline.intersection(_strip(fr, spec.fire_wall_width_m))
        kinks = hf.kinks
        for p in polygon_parts(strip):
            if p.area <= 1e-9:
                continue
            for p_uv, _ in hf.pieces:
                for q in polygon_parts(p.intersection(hf.xy_piece(p_uv))):
                    if q.area > 1e-9:
                        _lift(bd, q, lambda x, y: hf.z(x, y) + h, TRIM)
            for ring in _rings(p):
                pts = _ring_points(ring, fr, kinks)
                zr = hf.z(pts[:, 0], pts[:, 1])
                _wall(bd, pts, zr, zr + h, TRIM)


def _box(bd: _Builder, d: Box, z0: float) -> None:
    """A closed-top box (no bottom) standing on z0, faces outward."""
    ring = np.asarray(_box_polygon(d).exterior.coords)      # counter-clockwise (angle rotation)
    top = z0 + d[4]
    _wall(bd, ring, np.full(len(ring), z0), np.full(len(ring), top), DETAIL)
    bd.add(np.column_stack([ring[:4], np.full(4, top)]), np.array([[0, 1, 2], [0, 2, 3]]), DETAIL)


def _flat(bd: _Builder, b: Building, spec: RoofSpec, parts: list[Polygon], footprint) -> None:
    base = float(b.base)
    deck = base + spec.eave_height_m
    inner = (footprint.buffer(-spec.parapet_width_m, join_style="mitre", mitre_limit=spec.mitre_limit)
             if spec.parapet_m > 0 else None)
    if inner is not None and inner.is_empty:
        inner = None
    top = deck + (spec.parapet_m if inner is not None else 0.0)
    for p in parts:
        for ring in _rings(p):
            _wall(bd, ring, np.full(len(ring), base), np.full(len(ring), top), WALL)
    if inner is None:
        for p in parts:
            _lift(bd, p, lambda x, y: np.full(len(x), deck), ROOF)
    else:
        for p in polygon_parts(inner):
            _lift(bd, p, lambda x, y: np.full(len(x), deck), ROOF)
            for ring in _rings(p):              # inner face of the parapet: faces the deck
                r = ring[::-1]
                _wall(bd, r, np.full(len(r), deck), np.full(len(r), top), TRIM)
        for p in polygon_parts(footprint.difference(inner)):
            if p.area > 1e-9:
                _lift(bd, p, lambda x, y: np.full(len(x), top), TRIM)
    for d in spec.details:
        _box(bd, d, deck)


def render_geometry(b: Building, spec: RoofSpec) -> RenderGeometry:
    """The rendered triangles of ``b`` with roof ``spec`` (see the module docstring). Raises
    WorldDataError for an empty footprint or a non-positive height, never for a valid one."""
    parts = footprint_polygons(b)
    h = float(b.height)
    if not (math.isfinite(h) and h > 0) or not math.isfinite(float(b.base)):
        raise WorldDataError(f"building {b.source_id}: height must be > 0 and base finite, "
                             f"got {b.height!r}, {b.base!r}")
    footprint = shapely.MultiPolygon(parts) if len(parts) > 1 else parts[0]
    bd = _Builder()
    if spec.shape == "flat" or spec.pitch_deg <= 0:
        _flat(bd, b, spec, parts, footprint)
    else:
        _pitched(bd, b, spec, parts, footprint)
    return bd.geometry()


def surface_height(b: Building, spec: RoofSpec, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """z (ENU m, absolute: base included) of the top of :func:`render_geometry`'s triangles at
    points (x, y) (arrays of one shape); NaN outside the roof's outline (footprint plus overhang).
    Includes the parapet, the fire wall and the details (their tops)."""
    x, y = np.broadcast_arrays(np.asarray(x, float), np.asarray(y, float))
    parts = footprint_polygons(b)
    footprint = shapely.MultiPolygon(parts) if len(parts) > 1 else parts[0]
    out = np.full(x.shape, np.nan)
    if spec.shape == "flat" or spec.pitch_deg <= 0:
        inside = shapely.contains_xy(footprint, x, y)
        deck = float(b.base) + spec.eave_height_m
        out[inside] = deck
        if spec.parapet_m > 0:
            inner = footprint.buffer(-spec.parapet_width_m, join_style="mitre", mitre_limit=spec.mitre_limit)
            if not inner.is_empty:
                ring = inside & ~shapely.contains_xy(inner, x, y)
                out[ring] = deck + spec.parapet_m
        for d in spec.details:
            on = shapely.contains_xy(_box_polygon(d), x, y)
            out[on] = np.fmax(out[on], deck + d[4])
        return out
    fr = _frame(parts, spec.ridge_angle_rad)
    hf = _Field(spec, fr, float(b.base))
    outline = _outline(footprint, spec)
    inside = shapely.contains_xy(outline, x, y)
    out[inside] = hf.z(x[inside], y[inside])
    if spec.party_wall:
        u, _ = fr.uv(x, y)
        on = inside & (np.abs(u) <= spec.fire_wall_width_m / 2)
        out[on] += spec.fire_wall_height_m
    return out
