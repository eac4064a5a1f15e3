"""Footprint geometry: one source building's lon/lat rings -> a valid shapely footprint in metres,
and a building's footprint -> the oriented polygons that solids are built on.

:class:`RawFeature` is what every reader hands over (outer rings with their holes, plus loose
inner rings of OSM relations); :func:`footprint` projects the rings into the local frame, drops
degenerate rings, repairs invalid ones with ``shapely.make_valid`` (polygonal part kept), cuts
the holes out and joins the parts (a MultiPolygon where they do not touch). What it repaired or
dropped goes to a list of short notes; a feature with no polygon left raises
:class:`FeatureError` (the importer skips it with one warning line). Nothing here classifies.

:func:`footprint_polygons`: a :class:`~scmp_sim.world.city.Building`'s footprint as valid
polygons, exterior counter-clockwise, the one cleaner of the extruded collision meshes
(:mod:`scmp_sim.world.mesh`) and the rendered roofs (:mod:`scmp_sim.sim.look.roofs`), so the two
stand on the same outline; :func:`polygon_parts` flattens any geometry to its polygons.

Imports: numpy, shapely, this package's geo and city.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import shapely
from shapely.geometry import MultiPolygon, Polygon
from shapely.geometry.base import BaseGeometry
from shapely.geometry.polygon import orient

from .city import Building, WorldDataError
from .geo import GeoFrame

__all__ = ["FeatureError", "RawFeature", "default_frame", "footprint", "footprint_polygons", "polygon_parts"]


@dataclass
class RawFeature:
    """One source building before projection: rings as (n, 2) lon/lat arrays.

    parts: [(shell, [holes])] (GeoJSON polygons, OSM outer rings with no holes yet);
    loose_inners: inner rings to assign to the smallest part containing them (OSM relations).
    file: the file name used in warnings; fid: 'way/-12', 'relation/-5', 'feature/3'.
    """

    file: str
    fid: str
    tags: dict
    parts: list[tuple[np.ndarray, list[np.ndarray]]]
    loose_inners: list[np.ndarray] = field(default_factory=list)
    source_id: str = ""

    def lonlat_bounds(self) -> tuple[float, float, float, float]:
        a = np.concatenate([p[0] for p in self.parts])
        return float(a[:, 0].min()), float(a[:, 1].min()), float(a[:, 0].max()), float(a[:, 1].max())


#: Rings enclosing less than this (m2) are degenerate (collinear points, slivers of rounding).
_MIN_RING_AREA = 0.01


class FeatureError(Exception):
    """A problem with one feature: skipped, reported as one warning line."""


def _ring_polygon(xy: np.ndarray, what: str, notes: list[str]) -> BaseGeometry | None:
    """A valid polygonal geometry from one ring in metres, or None (reason in ``notes``)."""
    if not np.all(np.isfinite(xy)):
        notes.append(f"{what}: not projectable (too far from the frame origin)")
        return None
    keep = np.ones(len(xy), bool)
    keep[1:] = np.any(np.diff(xy, axis=0) != 0, axis=1)
    xy = xy[keep]
    if len(xy) > 1 and np.array_equal(xy[0], xy[-1]):
        xy = xy[:-1]
    if len(np.unique(xy, axis=0)) < 3:
        notes.append(f"{what}: degenerate ring ({len(xy)} distinct points)")
        return None
    poly = Polygon(xy)
    if poly.is_valid:
        if poly.area < _MIN_RING_AREA:
            notes.append(f"{what}: degenerate ring (zero area)")
            return None
        return poly
    why = shapely.is_valid_reason(poly).split("[")[0].strip()
    fixed = _polygonal(shapely.make_valid(poly))
    if fixed is None or fixed.area < _MIN_RING_AREA:
        notes.append(f"{what}: degenerate ring ({why}), dropped")
        return None
    notes.append(f"{what}: invalid ring repaired with make_valid ({why})")
    return fixed


def _polygonal(g: BaseGeometry) -> BaseGeometry | None:
    """Only the polygonal part of g (Polygon or MultiPolygon), None if there is none."""
    if g is None or g.is_empty:
        return None
    if isinstance(g, (Polygon, MultiPolygon)):
        return g
    polys: list[Polygon] = []
    for sub in getattr(g, "geoms", []):
        p = _polygonal(sub)
        if p is not None:
            polys.extend(p.geoms if isinstance(p, MultiPolygon) else [p])
    if not polys:
        return None
    return polys[0] if len(polys) == 1 else shapely.union_all(polys)


def footprint(feat: RawFeature, frame: GeoFrame, notes: list[str]) -> BaseGeometry:
    """The feature's validated footprint in metres (holes removed); FeatureError if none is left.

    Repairs and dropped rings are appended to ``notes`` (one short phrase each)."""

    def proj(ring: np.ndarray) -> np.ndarray:
        e, n = frame.to_local(ring[:, 0], ring[:, 1])
        return np.column_stack([np.atleast_1d(e), np.atleast_1d(n)])

    shells: list[BaseGeometry] = []
    for i, (shell, holes) in enumerate(feat.parts):
        what = "outer ring" if len(feat.parts) == 1 else f"outer ring {i + 1}"
        g = _ring_polygon(proj(shell), what, notes)
        if g is None:
            continue
        for j, h in enumerate(holes):
            hg = _ring_polygon(proj(h), f"inner ring {j + 1}" if len(holes) > 1 else "inner ring", notes)
            if hg is not None:
                g = g.difference(hg)
        g = _polygonal(g)
        if g is not None:
            shells.append(g)
    if not shells:
        raise FeatureError(notes.pop() if notes else "no polygon")
    if feat.loose_inners:
        # each inner ring goes to the smallest outer ring that holds most of it
        original = list(shells)
        order = sorted(range(len(shells)), key=lambda k: original[k].area)
        for j, h in enumerate(feat.loose_inners):
            what = "inner ring" if len(feat.loose_inners) == 1 else f"inner ring {j + 1}"
            hg = _ring_polygon(proj(h), what, notes)
            if hg is None:
                continue
            k = next((k for k in order if original[k].intersection(hg).area > 0.5 * hg.area), None)
            if k is None:
                notes.append(f"{what}: outside every outer ring, ignored")
                continue
            g = _polygonal(shells[k].difference(hg))
            if g is None:
                notes.append(f"{what}: covers its whole outer ring, ignored")
            else:
                shells[k] = g
    g = shells[0] if len(shells) == 1 else _polygonal(shapely.union_all(shells))
    if g is None or g.is_empty or g.area <= 0.0:
        raise FeatureError("empty footprint after removing inner rings")
    return g


def default_frame(feats: Sequence[RawFeature], alt: float = 0.0) -> GeoFrame:
    """Centre of the lon/lat bounding box of the features, at altitude ``alt``."""
    b = np.array([f.lonlat_bounds() for f in feats])
    return GeoFrame(lat=float((b[:, 1].min() + b[:, 3].max()) / 2), lon=float((b[:, 0].min() + b[:, 2].max()) / 2),
                    alt=alt)


def footprint_polygons(b: Building) -> list[Polygon]:
    """The footprint's polygons, valid, exterior counter-clockwise (holes clockwise); a one-line
    WorldDataError for an empty, non-polygon or area-less footprint. Shared by the extruded
    meshes (:mod:`scmp_sim.world.mesh`) and the rendered roofs (:mod:`scmp_sim.sim.look.roofs`)."""
    g = b.footprint
    if g is None or g.is_empty:
        raise WorldDataError(f"building {b.source_id}: empty footprint")
    if not isinstance(g, (Polygon, MultiPolygon)):
        raise WorldDataError(f"building {b.source_id}: footprint is a {g.geom_type}, not a polygon")
    if not g.is_valid:
        g = shapely.make_valid(g)
    g = shapely.remove_repeated_points(g, 1e-6)
    parts = [orient(p, 1.0) for p in polygon_parts(g) if p.area > 1e-9]
    if not parts:
        raise WorldDataError(f"building {b.source_id}: footprint has no area")
    return parts


def polygon_parts(g: BaseGeometry | None) -> list[Polygon]:
    """Every Polygon inside a geometry (collections flattened, lines and points dropped)."""
    if g is None or g.is_empty:
        return []
    if isinstance(g, Polygon):
        return [g]
    out: list[Polygon] = []
    for p in getattr(g, "geoms", ()):
        out += polygon_parts(p)
    return out
