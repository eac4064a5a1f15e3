"""Private areas: the ground a residential building's privacy extends over (the camera risk model).

A private area is the building's yard: its footprint grown by ``yard_m`` metres, cut to the
building's Voronoi cell among its neighbours (the ground nearer to it than to any other modelled
building), minus every building footprint, its own included. Its own footprint is left out
because the ground under a roof is never in view: keeping it would only scale every visible
fraction of that region by the same constant (yard / (yard + footprint)).

The planner's regions are building cells (``GridMap.grid_world``: one region per residential
cell), so a building's area is split among its regions: among its columns by nearest column
centre (a Voronoi split), each column's piece to the column's lowest region cell; the cells above
it in the column get an empty area (they keep their r_low zone). Every region of the grid world
thus has one polygon, in the grid world's region order; the pieces of one building tile its area.

Default ``yard_m`` = 10 m: Portland's R5/R7 single-dwelling zones require front setbacks of
10-15 ft (3-4.5 m) and rear setbacks of 5-15 ft, and typical lots (5,000 sq ft, 50 x 100 ft) put
a 171 m^2 house (the median sparse footprint of portland-gateway-100) 5-15 m from its lot lines
(estimate from the zoning code's setback tables; the Voronoi cut and the neighbours' footprints
bound it where lots are smaller). Units: metres, local ENU of the city's frame.

Imports: numpy, shapely, :mod:`scmp_sim.resources` (the cache), this package's city and grid modules.
"""

from __future__ import annotations

import hashlib
import io
import math
import struct
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import shapely
import shapely.errors
from shapely.geometry import MultiPoint, Polygon
from shapely.geometry.base import BaseGeometry

from ..resources import cache_dir, write_cache_file
from .city import BuildingClass, WorldDataError
from .grid import CODE, GridMap

#: Default yard width (m) around a residential footprint (see the module docstring).
DEFAULT_YARD_M = 10.0
#: Spacing (m) of the boundary points whose Voronoi cells approximate each building's cell.
_VORONOI_SPACING_M = 2.0


@dataclass(frozen=True, eq=False)
class PrivateAreas:
    """One private area per planner region (grid world order), ENU metres.

    polygons: shapely (Multi)Polygon or an empty geometry per region; building: the region's
    building (index into ``city.buildings``); yard_m: the yard width used."""

    polygons: tuple[BaseGeometry, ...]
    building: np.ndarray
    yard_m: float

    def __len__(self) -> int:
        return len(self.polygons)

    @property
    def area_m2(self) -> np.ndarray:
        return np.array([float(p.area) for p in self.polygons], dtype=np.float64)

    def wkb(self) -> list[bytes]:
        return [shapely.to_wkb(p, output_dimension=2, byte_order=1) for p in self.polygons]


#: Bump when the areas' construction or the cache layout changes.
AREAS_FORMAT_VERSION = 1


def areas_key(gmap: GridMap, yard_m: float) -> str:
    """sha256 over the buildings (source id, class, height, base, footprint WKB), the grid and
    the yard width: what the areas depend on."""
    h = hashlib.sha256()
    h.update(f"scmp-sim private areas v{AREAS_FORMAT_VERSION}\n".encode())
    h.update(repr((gmap.spec.origin, gmap.spec.cell_size, gmap.spec.shape, float(yard_m))).encode())
    bs = gmap.city.buildings
    wkbs = shapely.to_wkb(np.array([b.footprint for b in bs], dtype=object), output_dimension=2,
                          byte_order=1) if bs else []
    for b, w in zip(bs, wkbs):
        sid = b.source_id.encode()
        h.update(struct.pack("<I", len(sid)) + sid + b.cls.value.encode() + b"\0")
        h.update(struct.pack("<dd", float(b.height), float(b.base)) + struct.pack("<I", len(w)) + w)
    return h.hexdigest()


def cached_private_areas(gmap: GridMap, yard_m: float = DEFAULT_YARD_M, cache=None) -> PrivateAreas:
    """:func:`private_areas`, from ``<cache>/areas/<key>.npz`` when the same city, grid and yard
    were seen before (written otherwise); a broken entry is rebuilt."""
    root = Path(cache) if cache is not None else cache_dir() / "areas"
    path = root / f"{areas_key(gmap, yard_m)[:24]}.npz"
    if path.exists():
        try:
            with np.load(path, allow_pickle=False) as z:
                blob, ptr = z["wkb"], z["ptr"]
                polys = tuple(shapely.from_wkb(blob[ptr[i]:ptr[i + 1]].tobytes()) for i in range(len(ptr) - 1))
                out = PrivateAreas(polys, z["building"], float(z["yard_m"]))
            if len(out) == len(region_cells(gmap)):
                return out
        except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile, shapely.errors.GEOSException):
            pass   # a broken entry is rebuilt and overwritten
    out = private_areas(gmap, yard_m)
    wkb = out.wkb()
    ptr = np.concatenate([[0], np.cumsum([len(w) for w in wkb])]).astype(np.int64)
    buf = io.BytesIO()
    np.savez(buf, wkb=np.frombuffer(b"".join(wkb), dtype=np.uint8), ptr=ptr, building=out.building,
             yard_m=np.array(out.yard_m))
    write_cache_file(path, buf.getvalue())   # best effort: a read-only cache only costs the rebuild
    return out


def region_cells(gmap: GridMap) -> np.ndarray:
    """The grid world's region cells (N, 3) in its order (as ``GridMap.grid_world`` lists them)."""
    out = [np.argwhere(gmap.cell_class == CODE[c]) for c in (BuildingClass.SPARSE, BuildingClass.MEDIUM,
                                                                BuildingClass.DENSE)]
    out = [o for o in out if len(o)]
    return np.concatenate(out).astype(np.int64) if out else np.zeros((0, 3), dtype=np.int64)


def _boundary_points(geom: BaseGeometry, spacing: float) -> np.ndarray:
    line = geom.boundary
    n = max(int(math.ceil(line.length / spacing)), 4)
    pts = shapely.line_interpolate_point(line, np.linspace(0.0, line.length, n, endpoint=False)) \
        if line.geom_type == "LineString" else None
    if pts is None:  # MultiLineString (holes, multipolygons): densify each part
        parts = []
        for g in getattr(line, "geoms", [line]):
            k = max(int(math.ceil(g.length / spacing)), 3)
            parts.append(shapely.get_coordinates(shapely.line_interpolate_point(
                g, np.linspace(0.0, g.length, k, endpoint=False))))
        return np.concatenate(parts)
    return shapely.get_coordinates(pts)


def building_cells(footprints: list[BaseGeometry], extent: tuple[float, float, float, float]) -> list[BaseGeometry]:
    """Each footprint's Voronoi cell among the others: the union of the Voronoi cells of points
    spaced ~2 m along its boundary (a discrete approximation of the polygons' Voronoi diagram)."""
    if not footprints:
        return []
    pts, owner = [], []
    for i, f in enumerate(footprints):
        p = _boundary_points(f, _VORONOI_SPACING_M)
        pts.append(p)
        owner.append(np.full(len(p), i))
    pts_a = np.concatenate(pts)
    owner_a = np.concatenate(owner)
    pts_a, first = np.unique(np.round(pts_a, 3), axis=0, return_index=True)
    owner_a = owner_a[first]
    if len(footprints) == 1 or len(pts_a) < 3:
        return [shapely.box(*extent)] * len(footprints)
    env = shapely.box(*extent)
    cells = shapely.voronoi_polygons(MultiPoint(pts_a), extend_to=env, ordered=True)
    # GEOS returns a few Voronoi cells of nearly collinear points as invalid (self-touching
    # slivers); buffer(0) repairs them without moving valid edges
    polys = [g if g.is_valid else g.buffer(0) for g in cells.geoms]
    groups: list[list] = [[] for _ in footprints]
    for k, poly in enumerate(polys):
        groups[int(owner_a[k])].append(poly)
    # fixed-precision union (1 mm): Voronoi cells of nearly collinear points can meet at slivers
    # that a floating union rejects as a topology conflict
    return [_union(g).intersection(env) if g else Polygon() for g in groups]


def _union(parts):
    """Union of one building's Voronoi cells: exact when GEOS manages it; Voronoi cells of nearly
    collinear points can meet in slivers a floating union rejects, then each cell is repaired and
    the union done at 1 cm precision."""
    try:
        return shapely.union_all(parts)
    except shapely.errors.GEOSException:
        fixed = [shapely.make_valid(shapely.set_precision(p, 1e-2)) for p in parts]
        return shapely.union_all([f for f in fixed if not f.is_empty], grid_size=1e-2)


def private_areas(gmap: GridMap, yard_m: float = DEFAULT_YARD_M) -> PrivateAreas:
    """The private area of every region of ``gmap``'s grid world (rules in the module docstring)."""
    if not (isinstance(yard_m, (int, float)) and math.isfinite(yard_m) and yard_m >= 0):
        raise WorldDataError(f"risk.yard_m must be a number >= 0 m, got {yard_m!r}")
    cells = region_cells(gmap)
    bidx = gmap.cell_building[cells[:, 0], cells[:, 1], cells[:, 2]].astype(np.int64) if len(cells) else \
        np.zeros(0, dtype=np.int64)
    city = gmap.city
    e0, n0, e1, n1 = gmap.spec.extent
    margin = yard_m + 20.0
    extent = (e0 - margin, n0 - margin, e1 + margin, n1 + margin)
    near = [i for i, b in enumerate(city.buildings)
            if b.cls is not BuildingClass.IGNORED and shapely.intersects(b.footprint, shapely.box(*extent))]
    feet = [city.buildings[i].footprint for i in near]
    pos = {b: k for k, b in enumerate(near)}
    vor = building_cells(feet, extent)
    tree = shapely.STRtree(feet) if feet else None
    polys: list[BaseGeometry] = [Polygon()] * len(cells)
    cs = gmap.spec.cell_size
    for b in np.unique(bidx):
        b = int(b)
        k = pos.get(b)
        if k is None:
            continue
        foot = feet[k]
        grown = foot.buffer(yard_m) if yard_m > 0 else Polygon()
        area = grown.intersection(vor[k])
        if not area.is_empty and tree is not None:
            hits = tree.query(area)
            if len(hits):
                area = area.difference(shapely.union_all([feet[h] for h in hits]))
        area = shapely.make_valid(area) if not area.is_valid else area
        mine = np.flatnonzero(bidx == b)
        cols: dict[tuple[int, int], int] = {}
        for r in mine:  # each column's piece goes to its lowest region cell
            key = (int(cells[r, 0]), int(cells[r, 1]))
            if key not in cols or cells[r, 2] < cells[cols[key], 2]:
                cols[key] = int(r)
        if len(cols) == 1:
            polys[next(iter(cols.values()))] = area
            continue
        centres = np.array([gmap.cell_centre_local((i, j, 0))[:2] for i, j in cols])
        minx, miny, maxx, maxy = area.bounds if not area.is_empty else foot.bounds
        env = shapely.box(minx - cs, miny - cs, maxx + cs, maxy + cs)
        vc = shapely.voronoi_polygons(MultiPoint(centres), extend_to=env, ordered=True)
        for piece, r in zip(vc.geoms, cols.values()):
            polys[r] = area.intersection(piece)
    return PrivateAreas(tuple(polys), bidx, float(yard_m))
