"""Private areas as the views draw them: grouped by the region's class, triangulated flat on the ground.

A private area (:mod:`scmp_sim.world.private_areas`) is one shapely (Multi)Polygon per planner
region, ENU metres of the city's frame, on the ground (z = 0); a yard often has holes (a
neighbour's footprint inside it). Every view draws them the same way:

- ``scmp-sim world map`` fills them, translucent, under the buildings, in the map's class
  colours (:data:`CLASS_RGB`, shared with :func:`scmp_sim.cli.world.top_down_image`);
- the 3D views (live meshcat, static HTML) draw ONE flat translucent mesh per class
  (``world/private_areas/<class>``, :data:`AREA_Z_M` above the ground: 1,483 yards of
  portland-gateway-100 as 1,483 objects would cost a round trip each and slow the browser).

Triangulation: GEOS's constrained Delaunay triangulation (shapely >= 2.1), which keeps every
ring's edges, so holes stay open and the triangles tile the polygon exactly; as a safety net
(and for the plain-Delaunay fallback on older shapely) only triangles whose centroid lies inside
the polygon are kept. The fallback for shapely < 2.1 is trimesh's earcut (also exact).

Imports: numpy and shapely only (no meshcat, no matplotlib: the map and the 3D views both use it).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

import numpy as np
import shapely
from shapely.geometry import Polygon
from shapely.geometry.base import BaseGeometry

#: RGB floats (light end = one layer, dark end = tall) of each class on the map; the private
#: areas use the dark end (translucent). 'obstacle' has no private area but keeps its colour here.
CLASS_RGB: dict[str, tuple[tuple[float, float, float], tuple[float, float, float]]] = {
    "sparse": ((1.0, 0.72, 0.72), (0.62, 0.0, 0.0)),
    "medium": ((1.0, 0.80, 0.62), (0.70, 0.22, 0.0)),
    "dense": ((0.98, 0.70, 0.86), (0.55, 0.0, 0.30)),
    "obstacle": ((0.72, 0.80, 1.0), (0.0, 0.10, 0.55)),
}
#: Colour of a class not in CLASS_RGB (a grid world's custom risk class name).
OTHER_RGB = (0.45, 0.45, 0.45)
#: Fill opacity of the areas on the map (under opaque building cells).
AREA_ALPHA_MAP = 0.2
#: Opacity of the 3D area meshes (the ground shows through; the buildings stand on top).
AREA_OPACITY_3D = 0.45
#: Height (m) of the 3D area meshes above z = 0: over the ground slab (top at -0.05 m) without
#: z-fighting, well under anything else drawn.
AREA_Z_M = 0.05
#: Legend label of the private-area layer (map and static HTML).
AREA_LABEL = "private area (yard)"


def area_rgb(cls: str) -> tuple[float, float, float]:
    """RGB floats 0..1 of a class's private areas (the map's dark class colour)."""
    return CLASS_RGB.get(str(cls), (OTHER_RGB, OTHER_RGB))[1]


def polygon_parts(geom: BaseGeometry | None) -> list[Polygon]:
    """The non-empty Polygons of a (Multi)Polygon / collection (lines and points dropped);
    an invalid one is repaired first (``make_valid``)."""
    if geom is None or geom.is_empty:
        return []
    if not geom.is_valid:
        geom = shapely.make_valid(geom)
    out = []
    for p in shapely.get_parts(geom):
        if isinstance(p, Polygon):
            if not p.is_empty and p.area > 0:
                out.append(p)
        elif hasattr(p, "geoms"):
            out.extend(polygon_parts(p))
    return out


def areas_by_class(polygons: Sequence[BaseGeometry], classes: Sequence[str]) -> dict[str, list[Polygon]]:
    """class name -> the Polygons of the regions of that class (``polygons[i]`` is region i's
    area, ``classes[i]`` its class); empty areas (the upper cells of a column) are left out.
    Regions beyond the shorter of the two sequences are left out."""
    out: dict[str, list[Polygon]] = {}
    for geom, cls in zip(polygons, classes):
        parts = polygon_parts(geom)
        if parts:
            out.setdefault(str(cls), []).extend(parts)
    return out


def scenario_region_classes(sc) -> list[str]:
    """The class name of every region of a scenario's planner world (its region order)."""
    w = sc.mission.world
    names = [rc.name for rc in w.risk_classes]
    return [names[int(k)] for k in np.asarray(w.region_classes).reshape(-1)]


def scenario_areas(sc) -> dict[str, list[Polygon]] | None:
    """class -> Polygons of a scenario's private areas (``Scenario.private_areas()``), None for a
    pure grid world (no city, no areas)."""
    pa = sc.private_areas()
    if pa is None:
        return None
    return areas_by_class(pa.polygons, scenario_region_classes(sc))


def _triangles_cdt(parts: list[Polygon]) -> tuple[np.ndarray, np.ndarray]:
    """(T, 3, 2) triangle corners and (T,) owner part of the constrained Delaunay triangulation."""
    tris = shapely.constrained_delaunay_triangles(np.asarray(parts, dtype=object))
    pieces, owner = shapely.get_parts(tris, return_index=True)
    if len(pieces) == 0:
        return np.zeros((0, 3, 2)), np.zeros(0, dtype=np.int64)
    ring = shapely.get_exterior_ring(pieces)
    coords, which = shapely.get_coordinates(ring, return_index=True)
    counts = np.bincount(which, minlength=len(pieces))
    ok = counts == 4                                 # closed triangle rings: 3 corners + the first again
    if not ok.all():
        keep = np.repeat(ok, counts)
        coords = coords[keep]
        owner = owner[ok]
    return coords.reshape(-1, 4, 2)[:, :3, :], owner


def _triangles_earcut(parts: list[Polygon]) -> tuple[np.ndarray, np.ndarray]:
    import trimesh  # trimesh (its earcut triangulation): heavy, only when areas are drawn

    corners, owner = [], []
    for k, p in enumerate(parts):
        v, f = trimesh.creation.triangulate_polygon(p, engine="earcut")
        if len(f):
            corners.append(np.asarray(v, dtype=float)[np.asarray(f)])
            owner.append(np.full(len(f), k))
    if not corners:
        return np.zeros((0, 3, 2)), np.zeros(0, dtype=np.int64)
    return np.concatenate(corners), np.concatenate(owner)


def triangulate(geoms: Iterable[BaseGeometry]) -> tuple[np.ndarray, np.ndarray]:
    """One merged triangulation of ``geoms`` (Polygons / MultiPolygons, holes kept open):
    (vertices (n, 2) m, faces (m, 3) int64, counter-clockwise seen from above). Triangles whose
    centroid falls outside their polygon (none with the constrained triangulation) are dropped;
    vertices shared within 1 mm are merged."""
    parts = [p for g in geoms for p in polygon_parts(g)]
    if not parts:
        return np.zeros((0, 2)), np.zeros((0, 3), dtype=np.int64)
    if hasattr(shapely, "constrained_delaunay_triangles"):
        tri, owner = _triangles_cdt(parts)
    else:                                            # shapely < 2.1
        tri, owner = _triangles_earcut(parts)
    if len(tri) == 0:
        return np.zeros((0, 2)), np.zeros((0, 3), dtype=np.int64)
    c = tri.mean(axis=1)
    inside = shapely.contains_xy(np.asarray(parts, dtype=object)[owner], c[:, 0], c[:, 1])
    tri = tri[inside]
    # counter-clockwise (normal +z): flip the clockwise ones
    a, b, d = tri[:, 0], tri[:, 1], tri[:, 2]
    cross = (b[:, 0] - a[:, 0]) * (d[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (d[:, 0] - a[:, 0])
    cw = cross < 0
    tri[cw] = tri[cw][:, ::-1]
    tri = tri[cross != 0]                            # degenerate slivers cover nothing
    flat = tri.reshape(-1, 2)
    verts, inverse = np.unique(np.round(flat, 3), axis=0, return_inverse=True)
    return verts.astype(np.float64), inverse.reshape(-1, 3).astype(np.int64)


def triangles_area(vertices: np.ndarray, faces: np.ndarray) -> float:
    """Total area (m^2) of a 2D or 3D triangle mesh (for checking a triangulation)."""
    v = np.asarray(vertices, dtype=float)
    f = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    if len(f) == 0:
        return 0.0
    if v.shape[1] == 2:
        v = np.column_stack([v, np.zeros(len(v))])
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    return float(0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1).sum())


def ground_mesh(geoms: Iterable[BaseGeometry], z_m: float = AREA_Z_M) -> tuple[np.ndarray, np.ndarray] | None:
    """Flat mesh (vertices (n, 3) ENU m at height ``z_m``, faces (m, 3)) of ``geoms``, or None if
    they cover nothing."""
    v, f = triangulate(geoms)
    if len(f) == 0:
        return None
    return np.column_stack([v, np.full(len(v), float(z_m))]), f
