"""What a city's ground looks like from the air: a material raster and seeded trees.

Part of the city look (:mod:`scmp_sim.sim.look`): appearance only. The yards it paints as lawn
are the city model's private areas (:mod:`scmp_sim.world.private_areas`), which the camera risk
model computes on its own; nothing of the world, the planner or the risk model reads this
module. The renderer never rasterises the ground: it computes each ground pixel's world (x, y),
looks up :meth:`GroundCover.material_at` (or indexes :attr:`GroundCover.materials` itself) and
colours it from a per-material palette; the trees become low-poly crown meshes
(:func:`tree_tiles`), merged per 100 m tile. Everything is in the city's local ENU frame, metres
(x east, y north, z up); the raster's row 0 is the southmost row, column 0 the westmost.

Rules (each an assumption unless a source is named)
---------------------------------------------------
* Extent: ``city.bounds()`` (modelled buildings) grown by ``margin_m`` (60 m), cells of
  ``cell_m`` (0.5 m: the height map of the camera risk model uses the same size). A cell takes
  the material at its centre (polygons are filled with ``cv2.fillPoly``, sub-cell exact).
* Buildings: every modelled footprint (not IGNORED) is 'building' (id 9, the ground under a
  roof: never in view, colour it like a slab). IGNORED footprints (garages, sheds: not meshed)
  lying in a yard are concrete pads ('driveway').
* Yards ('lawn') around residential buildings (SPARSE, MEDIUM, DENSE): the footprint grown by
  ``yard_m``, cut to the building's Voronoi cell among all modelled buildings
  (:func:`scmp_sim.world.private_areas.building_cells`), minus every footprint: the camera risk
  model's private area (docs/camera-risk.md), so the lawn a frame shows is the yard the planner
  protects.
* Parking ('parking' asphalt with 'marking' stall lines): every OBSTACLE building and, with
  probability 0.7, every DENSE one gets a lot: the footprint grown by 8-20 m (8 m plus up to
  12 m with the square root of the footprint area, 10 m -> 8 m, 50 m -> 20 m, jittered
  +-2 m), cut to its Voronoi cell, minus footprints and other buildings' yards. An apartment
  lot paves its own yard except a 3 m lawn strip along the walls (the yard stays the private
  area of the risk model: people stand in apartment lots too). Stalls: lines (nominal 0.15 m,
  drawn one cell wide) every 2.7 m across 5 m deep bays, double rows separated by 6.5 m aisles
  (common US lot geometry: 9 ft x 18 ft stalls, 22-24 ft aisles), aligned with the
  footprint's minimum rotated rectangle; bays along the rectangle's long sides run out from
  them, bays beyond its short ends run the other way.
* Streets, synthetic cities (``streets`` given: ``SyntheticLayout.streets``): each street's
  full width is drawn across the raster, a 2 m 'sidewalk' inside each edge, the rest 'street'
  asphalt; crossings are asphalt; arterials get dashed 'marking' lines (3 m dashes every 12 m,
  after MUTCD's 10 ft / 40 ft lane lines) on the centre line and midway to each kerb, not in
  crossings. Streets overwrite yards and lots (setbacks put the grown yards into the road).
  Cells no street, yard, lot or footprint covers are 'grass'.
* Streets, OSM worlds (``streets`` None; Portland's files carry no highways): the ground no
  yard, footprint or lot covers within 14 m of one is 'street' (14 m: about half of the 18 m
  (60 ft) right of way of Portland's local streets plus the front setback the yard does not
  reach, an estimate); farther ground is 'grass' (fields), except pieces under 2000 m2 that
  the street encloses (the middle of a wide street, a small square): street too. Street cells within 1.75 m of a yard
  are 'sidewalk' (a 1.5-2 m strip along the yard's edge).
* Driveways ('driveway', 3 m wide): each SPARSE building gets one, each MEDIUM two (the second
  from another point of the front at least 6 m away, else side by side 3.5 m over), a straight
  strip from a point of the footprint's front (its boundary within 0.75 m of the point nearest
  a 'street' cell; 1.5-2.5 m in from one end in 70 % of houses) to its nearest street cell; a garage (an
  IGNORED footprint of >= 15 m2 in the house's yard) is the strip's start instead: straight to
  the street where that does not cross the house, else a leg from the garage to beside the
  house, then straight on. Painted on its own yard's lawn and on grass and soil
  only (it stops at the sidewalk, which continues across it). Houses farther than 60 m from a
  street get none. Each SPARSE house, with probability 0.6, also gets a 1 m 'path' from another
  front point (>= 4 m from the driveway) to the street.
* Soil ('soil'): seeded blobs (ellipses of 0.8-2.5 m semi-axes) on lawn and grass, about 1 % of
  their area (worn patches, flower beds, bark mulch).
* Trees (:class:`TreeSet`): in yards, 0-3 per house or duplex (Poisson with one tree per 300
  m2 of its lawn, capped at 3; apartments one per 400 m2 up to 8), back yards (the side of
  the footprint away from its driveway's street) four times as likely as front yards; along
  streets, one slot every ~11.5 m of sidewalk (spacing 8-15 m, a slot taken with probability
  0.5) on the sidewalk or within 1.5 m of it; clumps of 3-10 trees (about one per 1.5 ha of
  grass) in the fields. Crown radius 2-6 m, top 6-20 m (street trees 6-14 m), crown base
  30-50 % of the top, 30 % conifers (Portland's Douglas firs; an estimate); no two crown
  centres closer than 0.7 of their radii's sum; never a crown centre within 0.6 x its radius of
  any footprint (checked exactly against the polygons: crowns may overhang roofs a little, as
  real trees do), nor on asphalt, a driveway or a lot.
* Deterministic: the random streams come from ``seed`` and the content hash :attr:`key` (the
  footprints' WKB, classes, the parameters and :data:`GROUND_FORMAT_VERSION`), numpy's PCG64;
  same inputs, same raster and trees.

Imports: numpy, shapely, cv2 (opencv-python-headless), :mod:`scmp_sim.resources` (the cache write),
:mod:`scmp_sim.world.city` and :mod:`scmp_sim.world.private_areas` (the yards' Voronoi cells).
"""

from __future__ import annotations

import hashlib
import io
import math
import struct
import zipfile
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import shapely
from shapely.geometry import MultiPolygon, Polygon
from shapely.geometry.base import BaseGeometry

from scmp_sim.resources import write_cache_file
from scmp_sim.world.city import BuildingClass, City
from scmp_sim.world.private_areas import building_cells

#: Ground materials; a material's id is its index (ids are stable: new ones go at the end).
MATERIALS: tuple[str, ...] = ("grass", "lawn", "street", "sidewalk", "driveway", "parking", "marking",
                              "soil", "path", "building")
GRASS, LAWN, STREET, SIDEWALK, DRIVEWAY, PARKING, MARKING, SOIL, PATH, BUILDING = range(len(MATERIALS))
#: Bump when the raster's or the trees' construction, or the cache layout, changes.
GROUND_FORMAT_VERSION = 1

#: Rule constants (metres unless noted; see the module docstring for where each comes from).
OSM_STREET_REACH_M = 14.0
OSM_SIDEWALK_M = 1.75
OSM_MEDIAN_M2 = 2000.0
SYNTH_SIDEWALK_M = 2.0
DRIVEWAY_W_M = 3.0
DRIVEWAY_MAX_M = 60.0
PATH_W_M = 1.0
PARKING_GROW_M = (8.0, 20.0)
DENSE_PARKING_P = 0.7
DENSE_LAWN_STRIP_M = 3.0
STALL_W_M = 2.7
STALL_D_M = 5.0
AISLE_M = 6.5
MARKING_W_M = 0.15
DASH_M, DASH_PERIOD_M = 3.0, 12.0
SOIL_SHARE = 0.01
STREET_TREE_SLOT_M = 11.5
STREET_TREE_MIN_M = 8.0
STREET_TREE_P = 0.5
CONIFER_P = 0.3
FIELD_CLUMP_M2 = 15000.0


@dataclass(frozen=True, eq=False)
class TreeSet:
    """Trees, one entry per tree: crown centre (x, y) ENU m, crown radius (m, horizontal), crown
    base and top heights (m above ground), kind (uint8: 0 broadleaf, 1 conifer)."""

    x: np.ndarray
    y: np.ndarray
    crown_radius_m: np.ndarray
    crown_base_m: np.ndarray
    top_m: np.ndarray
    kind: np.ndarray

    def __len__(self) -> int:
        return len(self.x)


@dataclass(frozen=True, eq=False)
class GroundCover:
    """The ground material raster and the trees of one city.

    origin: (x0, y0) ENU m of the raster's south-west corner; cell_m: cell side (m);
    materials: uint8 (ny, nx) ids into :data:`MATERIALS`, row 0 southmost, column 0 westmost;
    key: content hash of the inputs (for caches)."""

    origin: tuple[float, float]
    cell_m: float
    materials: np.ndarray
    trees: TreeSet
    key: str = ""

    @property
    def extent(self) -> tuple[float, float, float, float]:
        """(x0, y0, x1, y1) ENU m."""
        ny, nx = self.materials.shape
        x0, y0 = self.origin
        return (x0, y0, x0 + nx * self.cell_m, y0 + ny * self.cell_m)

    def material_at(self, x, y) -> np.ndarray:
        """Material ids (uint8, the shape of the broadcast x, y) at ENU points; 'grass' outside
        the raster (and at non-finite points)."""
        x, y = np.broadcast_arrays(np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64))
        ny, nx = self.materials.shape
        with np.errstate(invalid="ignore"):
            c = np.floor((x - self.origin[0]) / self.cell_m)
            r = np.floor((y - self.origin[1]) / self.cell_m)
            ok = (c >= 0) & (c < nx) & (r >= 0) & (r < ny)
        out = np.full(x.shape, GRASS, dtype=np.uint8)
        out[ok] = self.materials[r[ok].astype(np.int64), c[ok].astype(np.int64)]
        return out

    def shares(self) -> dict[str, float]:
        """Share of the raster's cells per material."""
        n = np.bincount(self.materials.ravel(), minlength=len(MATERIALS)).astype(np.float64)
        return {m: float(n[i] / max(1.0, n.sum())) for i, m in enumerate(MATERIALS)}


# --- key ------------------------------------------------------------------------------------

def _check(city, streets, yard_m, seed, cell_m, margin_m):
    if not isinstance(city, City):
        raise ValueError(f"ground_cover: city must be a City, got {type(city).__name__}")
    for name, v, lo in (("yard_m", yard_m, 0.0), ("margin_m", margin_m, 0.0)):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < lo:
            raise ValueError(f"ground_cover: {name} must be a finite number >= {lo:g} m, got {v!r}")
    if isinstance(cell_m, bool) or not isinstance(cell_m, (int, float)) or not (0.05 <= cell_m <= 10.0):
        raise ValueError(f"ground_cover: cell_m must be a number in [0.05, 10] m, got {cell_m!r}")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)):
        raise ValueError(f"ground_cover: seed must be an integer, got {seed!r}")
    out = []
    for s in streets or ():
        axis, centre, width = getattr(s, "axis", None), getattr(s, "centre", None), getattr(s, "width", None)
        if axis not in ("x", "y") or not all(isinstance(v, (int, float)) and math.isfinite(v) for v in (centre, width)) \
                or width <= 0:
            raise ValueError(f"ground_cover: a street needs axis 'x'|'y', a finite centre and width > 0, got {s!r}")
        out.append((axis, float(centre), float(width), bool(getattr(s, "arterial", False))))
    return tuple(out)


def ground_key(city: City, *, streets=None, yard_m: float = 10.0, seed: int = 0, cell_m: float = 0.5,
               margin_m: float = 60.0) -> str:
    """sha256 over the buildings' footprints (WKB) and classes, the streets, the parameters and
    :data:`GROUND_FORMAT_VERSION`: what :func:`ground_cover` depends on."""
    st = _check(city, streets, yard_m, seed, cell_m, margin_m)
    h = hashlib.sha256()
    h.update(f"scmp-sim ground cover v{GROUND_FORMAT_VERSION}\n".encode())
    h.update(repr((st, float(yard_m), int(seed), float(cell_m), float(margin_m))).encode())
    bs = city.buildings
    wkbs = shapely.to_wkb(np.array([b.footprint for b in bs], dtype=object), output_dimension=2,
                          byte_order=1) if bs else []
    for b, w in zip(bs, wkbs):
        h.update(b.cls.value.encode() + b"\0" + struct.pack("<I", len(w)) + w)
    return h.hexdigest()


# --- raster helpers -------------------------------------------------------------------------

class _Grid:
    """Cell <-> ENU maps of the raster (cell centres at origin + (i + 0.5) * cell)."""

    def __init__(self, x0: float, y0: float, nx: int, ny: int, cell: float):
        self.x0, self.y0, self.nx, self.ny, self.cell = x0, y0, nx, ny, cell

    def px(self, xy: np.ndarray) -> np.ndarray:
        """ENU (n, 2) -> cv2 fixed-point pixel coordinates (shift 4) of cell-centre space."""
        p = (np.asarray(xy, dtype=np.float64) - (self.x0, self.y0)) / self.cell - 0.5
        return np.round(p * 16.0).astype(np.int32)

    def fill(self, img: np.ndarray, geom: BaseGeometry, value) -> None:
        """Fill a (Multi)Polygon (holes left out) into ``img`` with ``value``."""
        if geom is None or geom.is_empty:
            return
        polys = _polys(geom)
        for p in polys:
            rings = [self.px(np.asarray(p.exterior.coords)[:, :2])] + \
                [self.px(np.asarray(r.coords)[:, :2]) for r in p.interiors]
            cv2.fillPoly(img, rings, value, lineType=cv2.LINE_8, shift=4)

    def fill_quad(self, img: np.ndarray, pts: np.ndarray, value) -> None:
        cv2.fillPoly(img, [self.px(pts)], value, lineType=cv2.LINE_8, shift=4)

    def xs(self, c0: int = 0, c1: int | None = None) -> np.ndarray:
        return self.x0 + (np.arange(c0, self.nx if c1 is None else c1) + 0.5) * self.cell

    def ys(self, r0: int = 0, r1: int | None = None) -> np.ndarray:
        return self.y0 + (np.arange(r0, self.ny if r1 is None else r1) + 0.5) * self.cell

    def cell_of(self, x: float, y: float) -> tuple[int, int]:
        return math.floor((y - self.y0) / self.cell), math.floor((x - self.x0) / self.cell)

    def window(self, bounds, pad: float) -> tuple[int, int, int, int]:
        """(r0, r1, c0, c1) of the cells over bounds (x0, y0, x1, y1) grown by pad, clipped."""
        bx0, by0, bx1, by1 = bounds
        c0 = max(0, math.floor((bx0 - pad - self.x0) / self.cell))
        c1 = min(self.nx, math.ceil((bx1 + pad - self.x0) / self.cell) + 1)
        r0 = max(0, math.floor((by0 - pad - self.y0) / self.cell))
        r1 = min(self.ny, math.ceil((by1 + pad - self.y0) / self.cell) + 1)
        return r0, r1, c0, c1


def _polys(g: BaseGeometry) -> list[Polygon]:
    if isinstance(g, Polygon):
        return [g]
    if isinstance(g, MultiPolygon):
        return list(g.geoms)
    out: list[Polygon] = []
    for part in getattr(g, "geoms", []):      # a GeometryCollection: its areal parts
        if isinstance(part, (Polygon, MultiPolygon)):
            out.extend(_polys(part))
    return out


def _dist_m(zero_where: np.ndarray, cell: float) -> np.ndarray:
    """Exact Euclidean distance (m, float32) from each cell to the nearest cell where
    ``zero_where`` is True (cv2's precise transform; huge where there is none)."""
    src = np.where(zero_where, 0, 1).astype(np.uint8)
    if not zero_where.any():
        return np.full(zero_where.shape, 1e9, dtype=np.float32)
    return cv2.distanceTransform(src, cv2.DIST_L2, cv2.DIST_MASK_PRECISE) * np.float32(cell)


def _boundary_pts(geom: BaseGeometry, spacing: float) -> np.ndarray:
    pts = []
    for p in _polys(geom):
        ring = p.exterior
        n = max(8, math.ceil(ring.length / spacing))
        pts.append(shapely.get_coordinates(shapely.line_interpolate_point(
            ring, np.linspace(0.0, ring.length, n, endpoint=False))))
    return np.concatenate(pts) if pts else np.zeros((0, 2))


def _rect_frame(geom: BaseGeometry):
    """(centre (2,), unit long axis u, unit short axis v, half length, half width) of the
    footprint's minimum rotated rectangle."""
    r = geom.minimum_rotated_rectangle
    c = np.asarray(r.exterior.coords)[:4] if r.geom_type == "Polygon" else None
    if c is None or len(c) < 4:
        b = geom.bounds
        c = np.array([[b[0], b[1]], [b[2], b[1]], [b[2], b[3]], [b[0], b[3]]])
    e1, e2 = c[1] - c[0], c[2] - c[1]
    l1, l2 = float(np.hypot(*e1)), float(np.hypot(*e2))
    if l1 < l2:
        e1, e2, l1, l2 = e2, e1, l2, l1
    u = e1 / max(l1, 1e-9)
    v = np.array([-u[1], u[0]])
    return c.mean(axis=0), u, v, l1 / 2, l2 / 2


# --- the builder ----------------------------------------------------------------------------

def ground_cover(city: City, *, streets=None, yard_m: float = 10.0, seed: int = 0, cell_m: float = 0.5,
                 margin_m: float = 60.0) -> GroundCover:
    """The ground cover of ``city`` (rules in the module docstring)."""
    st = _check(city, streets, yard_m, seed, cell_m, margin_m)
    key = ground_key(city, streets=streets, yard_m=yard_m, seed=seed, cell_m=cell_m, margin_m=margin_m)
    cell = float(cell_m)
    bx0, by0, bx1, by1 = city.bounds()
    x0, y0 = bx0 - margin_m, by0 - margin_m
    nx = max(1, math.ceil((bx1 + margin_m - x0) / cell))
    ny = max(1, math.ceil((by1 + margin_m - y0) / cell))
    if nx * ny > 200_000_000:
        raise ValueError(f"ground_cover: raster of {nx} x {ny} cells is too large; use a larger cell_m")
    g = _Grid(x0, y0, nx, ny, cell)
    extent = (x0, y0, x0 + nx * cell, y0 + ny * cell)
    streams = np.random.SeedSequence([int(seed) & 0xFFFFFFFFFFFFFFFF, int(key[:16], 16), 0x6C0F]).spawn(8)
    rng_park, rng_drive, rng_soil, rng_yt, rng_st, rng_ft, rng_size, _ = (np.random.default_rng(s) for s in streams)

    bs = city.buildings
    mod = [i for i, b in enumerate(bs) if b.cls is not BuildingClass.IGNORED]
    ign = [i for i, b in enumerate(bs) if b.cls is BuildingClass.IGNORED]
    feet = [bs[i].footprint for i in mod]
    ftree = shapely.STRtree(feet) if feet else None
    vor = building_cells(feet, extent)
    pos = {b: k for k, b in enumerate(mod)}

    # footprints and yards (owner rasters hold building index + 1)
    bid = np.zeros((ny, nx), dtype=np.int32)
    for i in mod:
        g.fill(bid, bs[i].footprint, i + 1)
    yard = np.zeros((ny, nx), dtype=np.int32)
    res = [i for i in mod if bs[i].cls.residential]
    for i in res:
        k = pos[i]
        foot = bs[i].footprint
        if yard_m <= 0:
            continue
        area = foot.buffer(yard_m, quad_segs=4).intersection(vor[k])
        hits = ftree.query(area)
        if len(hits):
            area = area.difference(shapely.union_all([feet[h] for h in hits]))
        g.fill(yard, area, i + 1)
    yard[bid > 0] = 0

    # parking lots
    park = np.zeros((ny, nx), dtype=np.int32)
    lots = []
    cand = [i for i in mod if bs[i].cls in (BuildingClass.OBSTACLE, BuildingClass.DENSE)]
    u_park = rng_park.random(len(cand))
    jit = rng_park.uniform(-2.0, 2.0, len(cand))
    for j, i in enumerate(cand):
        b = bs[i]
        if b.cls is BuildingClass.DENSE and u_park[j] >= DENSE_PARKING_P:
            continue
        s = math.sqrt(max(b.area, 0.0))
        grow = float(np.clip(PARKING_GROW_M[0] + 12.0 * np.clip((s - 10.0) / 40.0, 0.0, 1.0) + jit[j], *PARKING_GROW_M))
        area = b.footprint.buffer(grow, quad_segs=4).intersection(vor[pos[i]])
        cut = b.footprint.buffer(DENSE_LAWN_STRIP_M, quad_segs=4) if b.cls is BuildingClass.DENSE else b.footprint
        area = area.difference(cut)
        if area.is_empty:
            continue
        r0, r1, c0, c1 = g.window(area.bounds, cell)
        if r1 <= r0 or c1 <= c0:
            continue
        loc = np.zeros((r1 - r0, c1 - c0), dtype=np.uint8)
        sub = _Grid(g.x0 + c0 * cell, g.y0 + r0 * cell, c1 - c0, r1 - r0, cell)
        sub.fill(loc, area, 1)
        ok = (loc > 0) & (bid[r0:r1, c0:c1] == 0) & ((yard[r0:r1, c0:c1] == 0) | (yard[r0:r1, c0:c1] == i + 1))
        park[r0:r1, c0:c1][ok] = i + 1
        lots.append((i, (r0, r1, c0, c1)))

    mat = np.full((ny, nx), GRASS, dtype=np.uint8)
    mat[yard > 0] = LAWN
    mat[park > 0] = PARKING
    mat[bid > 0] = BUILDING

    # stall markings, per lot in its window
    for i, (r0, r1, c0, c1) in lots:
        _stalls(mat, park, i + 1, bs[i].footprint, g, (r0, r1, c0, c1), rng_park)

    # streets and sidewalks
    if st:
        _synthetic_streets(mat, g, st)
    else:
        dev = (yard > 0) | (park > 0) | (bid > 0)
        ign_mask = np.zeros((ny, nx), dtype=np.uint8)
        for i in ign:
            g.fill(ign_mask, bs[i].footprint, 1)
        dev |= ign_mask > 0
        near = _dist_m(dev, cell) <= OSM_STREET_REACH_M
        street = ~dev & near
        # medians: small pieces of open ground that the street surrounds are street too
        _, lab, stats, _ = cv2.connectedComponentsWithStats((~dev & ~near).astype(np.uint8), connectivity=4)
        small = np.flatnonzero(stats[:, cv2.CC_STAT_AREA] * cell ** 2 < OSM_MEDIAN_M2)
        small = small[small > 0]
        if len(small):
            street |= np.isin(lab, small)
        mat[street] = STREET
        side = street & (_dist_m(yard > 0, cell) <= OSM_SIDEWALK_M)
        mat[side] = SIDEWALK
    yard[mat != LAWN] = 0          # streets may have taken part of a yard
    park[mat != PARKING] = 0

    # driveways, garage pads, paths
    front = _driveways(city, mat, yard, bid, g, rng_drive, ign)

    # soil blobs on lawn and grass
    _soil(mat, g, rng_soil)

    trees = _trees(city, mat, yard, g, front, ftree, feet, [bs[i].footprint for i in ign],
                   (rng_yt, rng_st, rng_ft, rng_size))
    return GroundCover((float(x0), float(y0)), cell, mat, trees, key)


def _stalls(mat, park, owner, foot, g: _Grid, win, rng) -> None:
    """Stall lines in one lot (see the module docstring)."""
    r0, r1, c0, c1 = win
    m = park[r0:r1, c0:c1] == owner
    if not m.any():
        return
    ctr, u, v, hu, hv = _rect_frame(foot)
    rr, cc = np.nonzero(m)
    px = g.x0 + (cc + c0 + 0.5) * g.cell - ctr[0]
    py = g.y0 + (rr + r0 + 0.5) * g.cell - ctr[1]
    a = px * u[0] + py * u[1]          # along the long axis
    b = px * v[0] + py * v[1]          # across
    ea, eb = np.abs(a) - hu, np.abs(b) - hv
    side = eb >= ea                    # beside a long side: bays run out across b
    depth = np.where(side, eb, ea) - 1.0          # 1 m walkway along the wall
    along = np.where(side, a, b)
    period = 2 * STALL_D_M + AISLE_M
    t = np.mod(depth, period)
    in_bay = (depth >= 0) & ((t < STALL_D_M) | (t >= STALL_D_M + AISLE_M))
    phase = float(rng.uniform(0.0, STALL_W_M))
    ang = np.where(side, max(abs(u[0]), abs(u[1])), max(abs(v[0]), abs(v[1])))
    half = np.maximum(MARKING_W_M / 2, 0.5 * g.cell * ang)
    q = np.mod(along - phase + STALL_W_M / 2, STALL_W_M) - STALL_W_M / 2
    line = in_bay & (np.abs(q) < half)
    mat[rr[line] + r0, cc[line] + c0] = MARKING


def _synthetic_streets(mat, g: _Grid, streets) -> None:
    xs, ys = g.xs(), g.ys()
    bands = []
    for axis, c, w, art in streets:
        coord = xs if axis == "x" else ys
        bands.append((axis, np.abs(coord - c)))
    for (axis, d), (_, c, w, _) in zip(bands, streets):      # whole width: sidewalk
        sel = d <= w / 2
        if axis == "x":
            mat[:, sel] = SIDEWALK
        else:
            mat[sel, :] = SIDEWALK
    cross_x = np.zeros(g.nx, dtype=bool)    # columns inside some x street (north-south)
    cross_y = np.zeros(g.ny, dtype=bool)
    for (axis, d), (_, c, w, _) in zip(bands, streets):      # then asphalt on top
        sel = d <= max(0.0, w / 2 - SYNTH_SIDEWALK_M)
        if axis == "x":
            mat[:, sel] = STREET
            cross_x |= d <= w / 2
        else:
            mat[sel, :] = STREET
            cross_y |= d <= w / 2
    for (axis, d), (_, c, w, art) in zip(bands, streets):
        if not art:
            continue
        inner = max(0.0, w / 2 - SYNTH_SIDEWALK_M)
        coord = xs if axis == "x" else ys
        along = ys if axis == "x" else xs
        dash = np.mod(along, DASH_PERIOD_M) < DASH_M
        dash &= ~(cross_y if axis == "x" else cross_x)
        for off in (0.0, -inner / 2, inner / 2):
            # one cell-wide line: the cell whose centre lies within half a cell of it
            sel = np.abs(coord - (c + off)) < g.cell / 2
            if not sel.any():
                continue
            if axis == "x":
                blk = mat[:, sel]
                blk[dash] = np.where(blk[dash] == STREET, MARKING, blk[dash])
                mat[:, sel] = blk
            else:
                blk = mat[sel, :]
                blk[:, dash] = np.where(blk[:, dash] == STREET, MARKING, blk[:, dash])
                mat[sel, :] = blk


def _driveways(city: City, mat, yard, bid, g: _Grid, rng, ign) -> dict[int, np.ndarray]:
    """Paint driveways, garage pads and paths; return per building index the unit vector from
    the footprint toward its driveway's street (the front)."""
    bs = city.buildings
    cell = g.cell
    street = mat == STREET
    front: dict[int, np.ndarray] = {}
    if not street.any():
        return front
    dstreet = _dist_m(street, cell)
    ny, nx = mat.shape
    drive = np.zeros((ny, nx), dtype=np.int32)
    path = np.zeros((ny, nx), dtype=np.int32)
    # garages: IGNORED footprints (>= 15 m2) whose centroid lies in a house's yard
    garage: dict[int, int] = {}
    for i in ign:
        b = bs[i]
        cx, cy = b.centroid
        r, c = g.cell_of(cx, cy)
        if 0 <= r < ny and 0 <= c < nx and yard[r, c] > 0:
            own = int(yard[r, c]) - 1
            g.fill(drive, b.footprint, own + 1)       # the pad itself
            if b.area >= 15.0 and (own not in garage or b.area > bs[garage[own]].area):
                garage[own] = i

    def lookup(pts):
        r = np.clip(np.floor((pts[:, 1] - g.y0) / cell).astype(np.int64), 0, ny - 1)
        c = np.clip(np.floor((pts[:, 0] - g.x0) / cell).astype(np.int64), 0, nx - 1)
        return r, c

    def nearest_street(p, d):
        rad = d + 2 * cell
        r0, r1, c0, c1 = g.window((p[0], p[1], p[0], p[1]), rad)
        rr, cc = np.nonzero(street[r0:r1, c0:c1])
        if not len(rr):
            return None
        qx = g.x0 + (cc + c0 + 0.5) * cell
        qy = g.y0 + (rr + r0 + 0.5) * cell
        k = int(np.argmin((qx - p[0]) ** 2 + (qy - p[1]) ** 2))
        return np.array([qx[k], qy[k]])

    def strip(p0, p1, width, owner, into, extend_in=1.0):
        d = p1 - p0
        n = float(np.hypot(*d))
        if n < 1e-6:
            return
        t = d / n
        nrm = np.array([-t[1], t[0]]) * width / 2
        a = p0 - t * extend_in
        quad = np.array([a - nrm, p1 - nrm, p1 + nrm, a + nrm])
        g.fill_quad(into, quad, owner)

    def crosses(p0, p1, own_idx):
        n = max(2, int(math.hypot(*(p1 - p0)) / (cell / 2)))
        s = p0[None, :] + np.linspace(0.05, 1.0, n)[:, None] * (p1 - p0)[None, :]
        r, c = lookup(s)
        return bool(np.any(bid[r, c] == own_idx + 1))

    u_path = rng.random(len(bs))
    rng_pick = rng.random((len(bs), 2))
    for i, b in enumerate(bs):
        if b.cls not in (BuildingClass.SPARSE, BuildingClass.MEDIUM):
            continue
        pts = _boundary_pts(b.footprint, 1.0)
        r, c = lookup(pts)
        dd = dstreet[r, c]
        k0 = int(np.argmin(dd))
        if dd[k0] > DRIVEWAY_MAX_M:
            continue
        src0 = pts[k0]
        # the strip's start: along the front (the points within 0.75 m of the nearest), 1.5-2.5
        # m in from one end (70 %) or anywhere but the last 1.5 m (a corner start would put
        # half the strip beside the house)
        ks = k0
        q0 = nearest_street(src0, float(dd[k0]))
        near_k = np.flatnonzero(dd <= dd[k0] + 0.75)
        if q0 is not None and len(near_k) > 1:
            t = (q0 - src0) / max(1e-9, float(np.hypot(*(q0 - src0))))
            pr = pts[near_k] @ np.array([-t[1], t[0]])
            lo, hi = float(pr.min()), float(pr.max())
            if hi - lo > 3.0:
                u = rng_pick[i]
                if u[0] < 0.35:
                    ok_k = (pr >= lo + 1.5) & (pr <= lo + 2.5)
                elif u[0] < 0.7:
                    ok_k = (pr >= hi - 2.5) & (pr <= hi - 1.5)
                else:
                    ok_k = (pr >= lo + 1.5) & (pr <= hi - 1.5)
                cand_k = near_k[ok_k]
                if len(cand_k):
                    ks = int(cand_k[min(len(cand_k) - 1, int(u[1] * len(cand_k)))])
        starts = [pts[ks]]
        start_d = [float(dd[ks])]
        legs = []                      # extra strips (a garage's leg beside the house)
        if i in garage:
            gfoot = bs[garage[i]].footprint
            gp = _boundary_pts(gfoot, 1.0)
            gr, gc = lookup(gp)
            gd = dstreet[gr, gc]
            kg = int(np.argmin(gd))
            q = nearest_street(gp[kg], float(gd[kg]))
            if q is not None and gd[kg] <= DRIVEWAY_MAX_M and not crosses(gp[kg], q, i):
                starts[0], start_d[0] = gp[kg], float(gd[kg])
            else:
                # the house stands between garage and street: a leg out to beside the house,
                # then straight to the street
                q0 = nearest_street(pts[k0], float(dd[k0]))
                if q0 is not None:
                    t = (q0 - pts[k0]) / max(1e-9, float(np.hypot(*(q0 - pts[k0]))))
                    nv = np.array([-t[1], t[0]])
                    proj = pts @ nv
                    gcen = np.array(bs[garage[i]].centroid)
                    gn = float(gcen @ nv)
                    off = DRIVEWAY_W_M / 2 + 0.5
                    side = [float(proj.max()) + off, float(proj.min()) - off]
                    side.sort(key=lambda v: abs(v - gn))
                    for sv in side:
                        ps = gcen + (sv - gn) * nv
                        r2, c2 = lookup(ps[None, :])
                        d2 = float(dstreet[r2[0], c2[0]])
                        q2 = nearest_street(ps, d2)
                        if q2 is not None and d2 <= DRIVEWAY_MAX_M and not crosses(ps, q2, i) \
                                and not crosses(gcen, ps, i):
                            legs.append((gcen, ps))
                            starts[0], start_d[0] = ps, d2
                            break
        if b.cls is BuildingClass.MEDIUM:
            far = np.hypot(*(pts - starts[0]).T) >= 6.0
            okk = far & (dd <= dd[k0] + 2.0)
            if okk.any():
                k1 = int(np.flatnonzero(okk)[np.argmin(dd[okk])])
                starts.append(pts[k1])
                start_d.append(float(dd[k1]))
            else:
                q = nearest_street(starts[0], start_d[0])
                if q is not None:
                    t = (q - starts[0]) / max(1e-9, float(np.hypot(*(q - starts[0]))))
                    for sgn in (1.0, -1.0):
                        p2 = starts[0] + sgn * 3.5 * np.array([-t[1], t[0]])
                        r2, c2 = lookup(p2[None, :])
                        if bid[r2[0], c2[0]] != i + 1:
                            starts.append(p2)
                            start_d.append(float(dstreet[r2[0], c2[0]]))
                            break
        for p0, p1 in legs:            # the leg runs on past the corner by half a width
            v = (p1 - p0) / max(1e-9, float(np.hypot(*(p1 - p0))))
            strip(p0, p1 + v * DRIVEWAY_W_M / 2, DRIVEWAY_W_M, i + 1, drive, extend_in=0.0)
        for p0, d0 in zip(starts, start_d):
            q = nearest_street(p0, d0)
            if q is None:
                continue
            strip(p0, q, DRIVEWAY_W_M, i + 1, drive)
        q0 = nearest_street(src0, float(dd[k0]))
        if q0 is not None:
            v = q0 - src0
            front[i] = v / max(1e-9, float(np.hypot(*v)))
        if b.cls is BuildingClass.SPARSE and u_path[i] < 0.6:
            far = np.hypot(*(pts - starts[0]).T) >= 4.0
            okk = far & (dd <= dd[k0] + 1.5)
            if okk.any():
                k2 = int(np.flatnonzero(okk)[np.argmin(dd[okk])])
                q = nearest_street(pts[k2], float(dd[k2]))
                if q is not None:
                    strip(pts[k2], q, PATH_W_M, i + 1, path, extend_in=0.5)
    soft = (mat == GRASS) | (mat == SOIL)
    ok = (drive > 0) & (((mat == LAWN) & (yard == drive)) | soft)
    mat[ok] = DRIVEWAY
    ok = (path > 0) & (((mat == LAWN) & (yard == path)) | (mat == GRASS))
    mat[ok] = PATH
    return front


def _soil(mat, g: _Grid, rng) -> None:
    soft = np.flatnonzero((mat == LAWN).ravel() | (mat == GRASS).ravel())
    if not len(soft):
        return
    area = len(soft) * g.cell ** 2
    mean_blob = math.pi * 1.65 ** 2
    n = int(rng.poisson(SOIL_SHARE * area / mean_blob))
    if n == 0:
        return
    k = soft[rng.integers(0, len(soft), n)]
    rr, cc = np.divmod(k, mat.shape[1])
    ax = rng.uniform(0.8, 2.5, (n, 2)) / g.cell
    ang = rng.uniform(0.0, 180.0, n)
    blob = np.zeros(mat.shape, dtype=np.uint8)
    for j in range(n):
        cv2.ellipse(blob, ((float(cc[j]), float(rr[j])), (float(2 * ax[j, 0]), float(2 * ax[j, 1])), float(ang[j])),
                    1, -1)
    sel = (blob > 0) & ((mat == LAWN) | (mat == GRASS))
    mat[sel] = SOIL


def _sizes(rng, n: int, top_range=(6.0, 20.0)):
    lo, hi = top_range
    top = lo + (hi - lo) * rng.beta(2.0, 3.0, n)
    kind = (rng.random(n) < CONIFER_P).astype(np.uint8)
    r = 2.0 + (top - 6.0) * (4.0 / 14.0) + rng.normal(0.0, 0.5, n)
    r = np.where(kind == 1, r * 0.65, r)
    r = np.clip(r, 2.0, 6.0)
    base = top * rng.uniform(0.3, 0.5, n)
    return r, base, top, kind


def _trees(city: City, mat, yard, g: _Grid, front, ftree, feet, ign_feet, rngs) -> TreeSet:
    rng_yt, rng_st, rng_ft, rng_size = rngs
    bs = city.buildings
    cell = g.cell
    step = max(1, int(round(2.0 / cell)))          # candidate sub-grid: every ~2 m
    ny, nx = mat.shape
    sub_r = np.arange(step // 2, ny, step)
    sub_c = np.arange(step // 2, nx, step)
    R, C = np.meshgrid(sub_r, sub_c, indexing="ij")
    R, C = R.ravel(), C.ravel()
    m_sub = mat[R, C]
    cx = g.x0 + (C + 0.5) * cell
    cy = g.y0 + (R + 0.5) * cell
    xs, ys, src = [], [], []

    # yard trees: weighted sampling without replacement (exponential race) per owner
    own = yard[R, C]
    sel = (own > 0) & (m_sub == LAWN)
    o = own[sel] - 1
    px, py = cx[sel], cy[sel]
    if len(o):
        n_b = len(bs)
        area = np.bincount(o, minlength=n_b) * (step * cell) ** 2
        lam = np.zeros(n_b)
        cap = np.zeros(n_b, dtype=np.int64)
        for i, b in enumerate(bs):
            if b.cls in (BuildingClass.SPARSE, BuildingClass.MEDIUM):
                lam[i], cap[i] = area[i] / 300.0, 3
            elif b.cls is BuildingClass.DENSE:
                lam[i], cap[i] = area[i] / 400.0, 8
        want = np.minimum(rng_yt.poisson(lam), cap)
        cent = np.array([b.centroid for b in bs])
        fr = np.zeros((n_b, 2))
        for i, v in front.items():
            fr[i] = v
        dot = (px - cent[o, 0]) * fr[o, 0] + (py - cent[o, 1]) * fr[o, 1]
        w = np.where(dot < 0, 4.0, 1.0)
        keyv = rng_yt.exponential(1.0, len(o)) / w
        order = np.lexsort((keyv, o))
        oo = o[order]
        first = np.searchsorted(oo, oo, side="left")
        rank = np.arange(len(oo)) - first
        take = order[rank < want[oo]]
        j = rng_yt.uniform(-0.5, 0.5, (len(take), 2)) * step * cell
        xs.append(px[take] + j[:, 0])
        ys.append(py[take] + j[:, 1])
        src.append(np.zeros(len(take), dtype=np.int8))

    # street trees: one slot per ~11.5 m bin of sidewalk (or within 1.5 m of it)
    side = mat == SIDEWALK
    if side.any():
        near = _dist_m(side, cell) <= 1.5
        cand = (side | (near & ((mat == LAWN) | (mat == GRASS))))[R, C]
        sx, sy = cx[cand], cy[cand]
        if len(sx):
            perm = rng_st.permutation(len(sx))
            sx, sy = sx[perm], sy[perm]
            binx = np.floor((sx - g.x0) / STREET_TREE_SLOT_M).astype(np.int64)
            biny = np.floor((sy - g.y0) / STREET_TREE_SLOT_M).astype(np.int64)
            _, first = np.unique(binx * 1_000_003 + biny, return_index=True)
            first = np.sort(first)
            first = first[rng_st.random(len(first)) < STREET_TREE_P]
            xs.append(sx[first])
            ys.append(sy[first])
            src.append(np.ones(len(first), dtype=np.int8))

    # field clumps
    gsel = m_sub == GRASS
    if gsel.any():
        gx, gy = cx[gsel], cy[gsel]
        n_cl = int(rng_ft.poisson(gsel.sum() * (step * cell) ** 2 / FIELD_CLUMP_M2))
        if n_cl:
            k = rng_ft.integers(0, len(gx), n_cl)
            counts = rng_ft.integers(3, 11, n_cl)
            sig = rng_ft.uniform(5.0, 12.0, n_cl)
            kk = np.repeat(k, counts)
            ss = np.repeat(sig, counts)
            off = rng_ft.normal(0.0, 1.0, (len(kk), 2)) * ss[:, None]
            xs.append(gx[kk] + off[:, 0])
            ys.append(gy[kk] + off[:, 1])
            src.append(np.full(len(kk), 2, dtype=np.int8))

    if not xs:
        z = np.zeros(0)
        return TreeSet(z, z.copy(), z.copy(), z.copy(), z.copy(), np.zeros(0, dtype=np.uint8))
    x = np.concatenate(xs)
    y = np.concatenate(ys)
    s = np.concatenate(src)
    r, base, top, kind = _sizes(rng_size, len(x))
    st = s == 1
    if st.any():
        r2, b2, t2, k2 = _sizes(rng_size, int(st.sum()), (6.0, 14.0))
        r[st], base[st], top[st], kind[st] = r2, b2, t2, k2
    # allowed ground under the centre, and the footprint clearance (exact, against polygons)
    m = GroundCover((g.x0, g.y0), cell, mat, None).material_at(x, y)   # type: ignore[arg-type]
    keep = np.isin(m, (LAWN, GRASS, SOIL, SIDEWALK, PATH))
    allf = list(feet) + list(ign_feet)
    if allf and keep.any():
        tr = shapely.STRtree(allf)
        pts = shapely.points(x[keep], y[keep])
        idx, dist = tr.query_nearest(pts, return_distance=True, all_matches=False)
        dmin = np.full(int(keep.sum()), np.inf)
        np.minimum.at(dmin, idx[0], dist)
        ok = dmin >= 0.6 * r[keep]
        kk = np.flatnonzero(keep)
        keep[kk[~ok]] = False
    # spacing: no two crown centres closer than 0.7 x (r_i + r_j); earlier trees win
    kk = np.flatnonzero(keep)
    keep_sp = _spaced(x[kk], y[kk], r[kk], s[kk])
    kk = kk[keep_sp]
    return TreeSet(x[kk].astype(np.float64), y[kk].astype(np.float64), r[kk].astype(np.float64),
                   base[kk].astype(np.float64), top[kk].astype(np.float64), kind[kk].astype(np.uint8))


def _spaced(x, y, r, src) -> np.ndarray:
    """Greedy thinning (in input order): keep a tree unless an earlier kept one is closer than
    0.7 x the sum of their radii, or, between street trees, closer than the 8 m spacing."""
    n = len(x)
    keep = np.ones(n, dtype=bool)
    if n < 2:
        return keep
    reach = max(2 * 0.7 * 6.0, STREET_TREE_MIN_M)
    bx = np.floor(x / reach).astype(np.int64)
    by = np.floor(y / reach).astype(np.int64)
    buckets: dict[tuple[int, int], list[int]] = {}
    for i in range(n):
        ok = True
        for dx in (-1, 0, 1):
            for dy in (-1, 0, 1):
                for j in buckets.get((bx[i] + dx, by[i] + dy), ()):
                    d = math.hypot(x[i] - x[j], y[i] - y[j])
                    lim = 0.7 * (r[i] + r[j])
                    if src[i] == 1 and src[j] == 1:
                        lim = max(lim, STREET_TREE_MIN_M)
                    if d < lim:
                        ok = False
                        break
                if not ok:
                    break
            if not ok:
                break
        if ok:
            buckets.setdefault((bx[i], by[i]), []).append(i)
        else:
            keep[i] = False
    return keep


# --- tree meshes ----------------------------------------------------------------------------

def _icosahedron() -> tuple[np.ndarray, np.ndarray]:
    t = (1.0 + math.sqrt(5.0)) / 2.0
    v = np.array([[-1, t, 0], [1, t, 0], [-1, -t, 0], [1, -t, 0], [0, -1, t], [0, 1, t], [0, -1, -t], [0, 1, -t],
                  [t, 0, -1], [t, 0, 1], [-t, 0, -1], [-t, 0, 1]], dtype=np.float64)
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    f = np.array([[0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11], [1, 5, 9], [5, 11, 4], [11, 10, 2],
                  [10, 7, 6], [7, 1, 8], [3, 9, 4], [3, 4, 2], [3, 2, 6], [3, 6, 8], [3, 8, 9], [4, 9, 5],
                  [2, 4, 11], [6, 2, 10], [8, 6, 7], [9, 8, 1]], dtype=np.int64)
    # orient every face outward (normal along its centroid)
    n = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    flip = np.einsum("ij,ij->i", n, v[f].mean(axis=1)) < 0
    f[flip] = f[flip][:, ::-1]
    return v, f


_ICO_V, _ICO_F = _icosahedron()
_CONE_SEG = 10


def _cone() -> tuple[np.ndarray, np.ndarray]:
    """Unit cone: ring of _CONE_SEG vertices at z=0 radius 1, apex (0,0,1), base centre (0,0,0)."""
    a = np.arange(_CONE_SEG) * 2 * math.pi / _CONE_SEG
    v = np.concatenate([np.stack([np.cos(a), np.sin(a), np.zeros_like(a)], 1), [[0, 0, 1.0], [0, 0, 0.0]]])
    k = np.arange(_CONE_SEG)
    k1 = (k + 1) % _CONE_SEG
    side = np.stack([k, k1, np.full_like(k, _CONE_SEG)], 1)          # CCW seen from outside
    bottom = np.stack([k1, k, np.full_like(k, _CONE_SEG + 1)], 1)    # facing down
    return v, np.concatenate([side, bottom]).astype(np.int64)


_CONE_V, _CONE_F = _cone()


def tree_tiles(trees: TreeSet, tile_m: float = 100.0, seed: int = 0) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Crown meshes merged per ``tile_m`` square tile (tiles of the ENU grid, non-empty ones,
    sorted west-east then south-north): per tile (vertices (n, 3) float64 m, faces (m, 3) int64
    counter-clockwise seen from outside, tree index (m,) int64 into ``trees`` per face).

    Broadleaf: an icosahedron (20 faces) scaled to the ellipsoid of the crown (horizontal radius
    crown_radius_m, from crown_base_m to top_m), its vertices jittered radially by up to 12 %
    and turned by a random yaw. Conifer: a 10-sided cone (20 faces) from the crown base to the
    top, radius jittered 10 %. No trunk (hidden under the crown from above). Shapes depend on
    ``seed`` and the tree's index only, not on the tiling."""
    if not (isinstance(tile_m, (int, float)) and math.isfinite(tile_m) and tile_m > 0):
        raise ValueError(f"tree_tiles: tile_m must be a number > 0 m, got {tile_m!r}")
    n = len(trees.x)
    if n == 0:
        return []
    rng = np.random.default_rng(np.random.SeedSequence([int(seed) & 0xFFFFFFFFFFFFFFFF, 0x7EE5]))
    yaw = rng.uniform(0, 2 * math.pi, n)
    jit_b = rng.uniform(0.88, 1.12, (n, len(_ICO_V)))
    jit_c = rng.uniform(0.9, 1.1, n)
    x, y = np.asarray(trees.x, float), np.asarray(trees.y, float)
    r = np.asarray(trees.crown_radius_m, float)
    zb, zt = np.asarray(trees.crown_base_m, float), np.asarray(trees.top_m, float)
    con = np.asarray(trees.kind) == 1
    cy_, sy_ = np.cos(yaw), np.sin(yaw)

    def place(vu, idx, rad, z0, hz):
        """Unit-shape vertices (k, nv, 3) -> world: scale xy by rad, z by hz from z0, yaw."""
        vx, vy = vu[..., 0] * rad[:, None], vu[..., 1] * rad[:, None]
        wx = cy_[idx, None] * vx - sy_[idx, None] * vy + x[idx, None]
        wy = sy_[idx, None] * vx + cy_[idx, None] * vy + y[idx, None]
        wz = z0[:, None] + vu[..., 2] * hz[:, None]
        return np.stack([wx, wy, wz], axis=-1)

    verts = [None] * n
    ib = np.flatnonzero(~con)
    if len(ib):
        vu = _ICO_V[None, :, :] * jit_b[ib][:, :, None]
        half = np.maximum(0.5, (zt[ib] - zb[ib]) / 2)
        vb = place(vu, ib, r[ib], (zt[ib] + zb[ib]) / 2, half)
    ic = np.flatnonzero(con)
    if len(ic):
        vu = np.broadcast_to(_CONE_V, (len(ic),) + _CONE_V.shape)
        vc = place(vu, ic, r[ic] * jit_c[ic], zb[ic], np.maximum(1.0, zt[ic] - zb[ic]))
    for k, i in enumerate(ib):
        verts[i] = (vb[k], _ICO_F)
    for k, i in enumerate(ic):
        verts[i] = (vc[k], _CONE_F)
    tx = np.floor(x / tile_m).astype(np.int64)
    ty = np.floor(y / tile_m).astype(np.int64)
    order = np.lexsort((ty, tx))
    out = []
    start = 0
    while start < n:
        end = start
        while end < n and tx[order[end]] == tx[order[start]] and ty[order[end]] == ty[order[start]]:
            end += 1
        vs, fs, ts, off = [], [], [], 0
        for i in order[start:end]:
            v, f = verts[i]
            vs.append(v)
            fs.append(f + off)
            ts.append(np.full(len(f), i, dtype=np.int64))
            off += len(v)
        out.append((np.concatenate(vs), np.concatenate(fs).astype(np.int64), np.concatenate(ts)))
        start = end
    return out


# --- cache ----------------------------------------------------------------------------------

def cached_ground_cover(city: City, cache_dir, **kw) -> GroundCover:
    """:func:`ground_cover`, from ``<cache_dir>/ground/<key[:24]>.npz`` when the same inputs were
    seen before (written otherwise, atomically: ``scmp_sim.resources.write_cache_file``); a corrupt
    entry, or one of other inputs (its stored key differs), is rebuilt and overwritten."""
    key = ground_key(city, **kw)
    root = Path(cache_dir) / "ground"
    path = root / f"{key[:24]}.npz"
    if path.exists():
        try:
            with np.load(path, allow_pickle=False) as z:
                if str(z["key"]) == key and int(z["version"]) == GROUND_FORMAT_VERSION:
                    mat = np.ascontiguousarray(z["materials"], dtype=np.uint8)
                    if mat.ndim == 2 and mat.size and int(mat.max(initial=0)) < len(MATERIALS):
                        t = TreeSet(*(np.asarray(z[f"tree_{k}"], np.float64) for k in
                                      ("x", "y", "crown_radius_m", "crown_base_m", "top_m")),
                                    np.asarray(z["tree_kind"], np.uint8))
                        o = z["origin"]
                        return GroundCover((float(o[0]), float(o[1])), float(z["cell_m"]), mat, t, key)
        except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile):
            pass   # rebuilt below
    out = ground_cover(city, **kw)
    buf = io.BytesIO()
    t = out.trees
    np.savez_compressed(buf, key=np.array(key), version=np.array(GROUND_FORMAT_VERSION),
                        origin=np.array(out.origin), cell_m=np.array(out.cell_m), materials=out.materials,
                        tree_x=t.x, tree_y=t.y, tree_crown_radius_m=t.crown_radius_m,
                        tree_crown_base_m=t.crown_base_m, tree_top_m=t.top_m, tree_kind=t.kind)
    write_cache_file(path, buf.getvalue())   # best effort: a read-only cache only costs the rebuild
    return out
