"""A seeded synthetic city: a street grid, lots along the streets, buildings on the lots.

Made to look like the paper's Portland worlds (plat 1N2E34, Gateway / Parkrose, east Portland):
mostly one- and two-storey detached houses on long lots, a few duplexes, apartment blocks and
commercial or industrial buildings along the arterials, and garages and sheds in the back yards.
The default shares follow the 1N2E34 building data: about 62 % houses, 15 % garages and sheds,
5 % apartments, 15 % other (commercial, industrial, institutional) and the rest duplexes.

Layout (all in the local ENU frame, metres, the city spanning ``[0, W] x [0, H]``):

* Along each axis: an edge margin, then blocks of 80-120 m separated by streets 12-20 m wide.
  About one street per ``arterial_spacing`` metres per axis (at least one where there is an
  interior street) is an arterial, 24-30 m wide, placed near the middle (or evenly spaced).
* Each block is split into two back-to-back rows of lots, each row fronting one street. Rows
  run along the block's longer side, except that a block beside an arterial turns its rows to
  front it. A row is cut into lots of 13-18 m frontage; its depth is half the block.
* Lots are grouped into parcels, one building each, with a use drawn per parcel: on rows that
  front an arterial mostly commercial / industrial and apartments, elsewhere mostly houses. A
  building sits inside its parcel behind front, side and rear setbacks, so no two buildings
  touch; a garage or shed (< 30 m2, class IGNORED) may stand in a house's back yard.
* Footprints are rectangles or L-shapes (a rectangle with a back corner cut away); large
  apartment blocks may have a courtyard (a hole). Heights come from storeys; every building's
  ``height_rule`` is ``'generated'``.

Same seed, size and parameters: the identical city (numpy's PCG64 stream, nothing else random).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np
from shapely import affinity
from shapely.geometry import Polygon, box
from shapely.geometry.polygon import orient

from .city import Building, BuildingClass, City
from .geo import GeoFrame

#: Default origin of synthetic cities: Portland Gateway (the paper's plat 1N2E34).
PORTLAND_GATEWAY = GeoFrame(45.5263, -122.5480)

#: Reason recorded on generated garages and sheds (class IGNORED).
SHED_REASON = "footprint < 30 m2"


@dataclass(frozen=True)
class SyntheticParams:
    """Parameters of :func:`synthetic_city`. Pairs ``(lo, hi)`` are uniform ranges unless noted.

    Street grid
        block_size: block side length, m (80-120). street_width: ordinary streets, m (12-20).
        arterial_width: m (24-30). arterial_spacing: one arterial per this many metres of city
        extent per axis, at least one (1000 m: one each way in a 1 km city).
        edge_margin: free strip along the city's edges, m (half an edge street).
    Lots
        lot_frontage: m (13-18); the row depth is half the block. setback_front / setback_side /
        setback_rear: m, from the lot lines (5, 1.5, 3).
    Uses (per parcel; each group is normalised to sum 1)
        arterial_*: on rows fronting an arterial (commercial 0.5, apartment 0.22, house 0.25,
        duplex 0.03). interior_*: elsewhere (house 0.86, duplex 0.03, apartment 0.01, other
        0.10: shops, churches, schools, workshops).
        shed_rate: probability that a house lot gets a garage or shed in its back yard (0.3).
    Buildings (areas are footprint areas, m2; heights m above ground)
        house_area_median 120, house_area_sigma 0.1 (log-normal), clipped to house_area_range
        (100-150). house_two_storey 0.3; one storey 3.6-5.0 m, two 6.0-7.5 m (median ~4.6 m).
        duplex_area (150-250), duplex_height (6-8). apartment_area (400-1500), storeys
        apartment_storeys (2-5, inclusive), storey height 3.0-3.4 m plus a 0.5-1 m roof,
        capped at apartment_height_max (18). courtyard_rate: share of apartment blocks over
        1000 m2 that get a courtyard (0.5). commercial_area (250-2500, log-uniform),
        commercial_height (4-12). other_area (200-600) for interior 'other' buildings.
        shed_area (10-28), shed_height (2.4-3.4). l_shape_rate: share of houses, duplexes and
        commercial buildings drawn as L-shapes (0.3).
    """

    block_size: tuple[float, float] = (80.0, 120.0)
    street_width: tuple[float, float] = (12.0, 20.0)
    arterial_width: tuple[float, float] = (24.0, 30.0)
    arterial_spacing: float = 1000.0
    edge_margin: float = 8.0
    lot_frontage: tuple[float, float] = (13.0, 18.0)
    setback_front: float = 5.0
    setback_side: float = 1.5
    setback_rear: float = 3.0
    arterial_commercial: float = 0.56
    arterial_apartment: float = 0.30
    arterial_house: float = 0.11
    arterial_duplex: float = 0.03
    interior_house: float = 0.88
    interior_duplex: float = 0.03
    interior_apartment: float = 0.01
    interior_other: float = 0.08
    shed_rate: float = 0.25
    house_area_median: float = 120.0
    house_area_sigma: float = 0.1
    house_area_range: tuple[float, float] = (100.0, 150.0)
    house_two_storey: float = 0.3
    house_height_one: tuple[float, float] = (3.6, 5.0)
    house_height_two: tuple[float, float] = (6.0, 7.5)
    duplex_area: tuple[float, float] = (150.0, 250.0)
    duplex_height: tuple[float, float] = (6.0, 8.0)
    apartment_area: tuple[float, float] = (400.0, 1500.0)
    apartment_storeys: tuple[int, int] = (2, 5)
    apartment_height_max: float = 18.0
    courtyard_rate: float = 0.5
    commercial_area: tuple[float, float] = (200.0, 1500.0)
    commercial_height: tuple[float, float] = (4.0, 12.0)
    other_area: tuple[float, float] = (200.0, 600.0)
    shed_area: tuple[float, float] = (10.0, 28.0)
    shed_height: tuple[float, float] = (2.4, 3.4)
    l_shape_rate: float = 0.3

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            vals = v if isinstance(v, tuple) else (v,)
            if not all(isinstance(x, (int, float)) and math.isfinite(x) and x >= 0 for x in vals):
                raise ValueError(f"synthetic params: {f.name} must be finite and >= 0, got {v!r}")
            if isinstance(v, tuple) and (len(v) != 2 or v[0] > v[1]):
                raise ValueError(f"synthetic params: {f.name} must be a (lo, hi) pair, lo <= hi, got {v!r}")
        if self.block_size[0] < 30 or self.lot_frontage[0] < 8:
            raise ValueError("synthetic params: blocks must be >= 30 m and lots >= 8 m wide")
        if self.shed_area[1] >= 30:
            raise ValueError("synthetic params: sheds must stay under 30 m2 (they are the ignored class)")
        if self.arterial_spacing <= 0:
            raise ValueError("synthetic params: arterial_spacing must be > 0")


@dataclass(frozen=True)
class Street:
    """A straight street across the whole city. axis 'x': runs north-south at east = centre;
    axis 'y': runs east-west at north = centre."""

    axis: str
    centre: float
    width: float
    arterial: bool


@dataclass(frozen=True)
class SyntheticLayout:
    """The street grid of a synthetic city: streets between blocks, and the blocks."""

    size: tuple[float, float]
    streets: tuple[Street, ...]
    blocks: tuple[tuple[float, float, float, float], ...]  # (x0, y0, x1, y1)

    @property
    def arterials(self) -> tuple[Street, ...]:
        return tuple(s for s in self.streets if s.arterial)

    def distance_to_arterial(self, x: float, y: float) -> float:
        """Distance (m) from a point to the nearest arterial's edge (0 on it; inf if none)."""
        d = [max(0.0, abs((x if s.axis == "x" else y) - s.centre) - s.width / 2) for s in self.arterials]
        return min(d) if d else math.inf


def _axis_layout(rng: np.random.Generator, length: float, p: SyntheticParams):
    """Blocks (lo, hi) and the streets between them along one axis, arterials widened."""
    lo_b, hi_b = p.block_size
    sizes, widths = [], []
    pos = p.edge_margin
    end = length - p.edge_margin
    while True:
        b = float(rng.uniform(lo_b, hi_b))
        if pos + b > end:
            if end - pos >= 0.5 * lo_b:   # a last, shorter block fills the rest
                sizes.append(end - pos)
            break
        sizes.append(b)
        pos += b
        w = float(rng.uniform(*p.street_width))
        widths.append(w)
        pos += w
    widths = widths[: max(0, len(sizes) - 1)]
    # arterials: interior streets nearest to evenly spaced targets, jittered
    n_art = max(1, int(round(length / p.arterial_spacing))) if widths else 0
    arterial = [False] * len(widths)
    if n_art:
        starts = p.edge_margin + np.cumsum(np.array(sizes[:-1]) + np.r_[0.0, widths[:-1]])
        centres = starts + np.array(widths) / 2
        for k in range(n_art):
            target = length * (k + 1) / (n_art + 1) + rng.uniform(-0.1, 0.1) * length / (n_art + 1)
            order = np.argsort(np.abs(centres - target))
            for i in order:
                if not arterial[i]:
                    arterial[i] = True
                    widths[i] = float(rng.uniform(*p.arterial_width))
                    break
    # lay out again with the widened arterials; drop blocks that no longer fit
    blocks, streets = [], []
    pos = p.edge_margin
    for i, b in enumerate(sizes):
        b = min(b, end - pos)
        if b < 0.5 * lo_b:
            break
        blocks.append((pos, pos + b))
        pos += b
        if i < len(widths):
            streets.append((pos + widths[i] / 2, widths[i], arterial[i]))
            pos += widths[i]
    streets = [s for s in streets if s[0] < blocks[-1][1]] if blocks else []
    return blocks, streets


def synthetic_layout(seed: int, size_m: tuple[float, float] = (1000.0, 1000.0),
                     params: SyntheticParams | None = None) -> SyntheticLayout:
    """The street grid :func:`synthetic_city` builds on (same seed, same layout)."""
    return _layout(np.random.default_rng(_seed_seq(seed)), size_m, params or SyntheticParams())


def _seed_seq(seed: int) -> np.random.SeedSequence:
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)):
        raise TypeError(f"seed must be an integer, got {seed!r}")
    return np.random.SeedSequence([int(seed) & 0xFFFFFFFFFFFFFFFF, 0x5C3D])


def _layout(rng: np.random.Generator, size_m, p: SyntheticParams) -> SyntheticLayout:
    w, h = float(size_m[0]), float(size_m[1])
    if not (math.isfinite(w) and math.isfinite(h)) or w < 60 or h < 60:
        raise ValueError(f"synthetic city size must be at least 60 m x 60 m, got {size_m!r}")
    xb, xs = _axis_layout(rng, w, p)
    yb, ys = _axis_layout(rng, h, p)
    streets = tuple([Street("x", c, wd, a) for c, wd, a in xs] + [Street("y", c, wd, a) for c, wd, a in ys])
    blocks = tuple((x0, y0, x1, y1) for (x0, x1) in xb for (y0, y1) in yb)
    return SyntheticLayout((w, h), streets, blocks)


# --- rows, lots, parcels ---------------------------------------------------------------------

@dataclass(frozen=True)
class _Row:
    x0: float
    y0: float
    x1: float
    y1: float
    side: str        # which side the fronting street is on: 'S', 'N', 'W', 'E'
    arterial: bool   # fronts an arterial

    @property
    def length(self) -> float:
        return (self.x1 - self.x0) if self.side in "SN" else (self.y1 - self.y0)

    @property
    def depth(self) -> float:
        return (self.y1 - self.y0) if self.side in "SN" else (self.x1 - self.x0)

    def to_world(self, g: Polygon, u0: float) -> Polygon:
        """Local lot coordinates (u along the frontage from u0, v into the lot) -> ENU."""
        g = affinity.translate(g, u0, 0.0)
        m = {"S": (1, 0, 0, 1, self.x0, self.y0), "N": (1, 0, 0, -1, self.x0, self.y1),
             "W": (0, 1, 1, 0, self.x0, self.y0), "E": (0, -1, 1, 0, self.x1, self.y0)}[self.side]
        return orient(affinity.affine_transform(g, m), 1.0)


def _rows(block, layout: SyntheticLayout) -> list[_Row]:
    x0, y0, x1, y1 = block
    art = layout.arterials
    tol = 1e-6

    def fronts(side: str) -> bool:
        for s in art:
            if s.axis == "x" and side in "WE":
                edge = x0 if side == "W" else x1
                if abs(abs(edge - s.centre) - s.width / 2) < tol:
                    return True
            if s.axis == "y" and side in "SN":
                edge = y0 if side == "S" else y1
                if abs(abs(edge - s.centre) - s.width / 2) < tol:
                    return True
        return False

    ew = fronts("W") or fronts("E")   # beside a north-south arterial
    ns = fronts("S") or fronts("N")
    if ew and not ns:
        along_y = True                 # rows run north-south, fronting west and east
    elif ns and not ew:
        along_y = False
    else:
        along_y = (y1 - y0) > (x1 - x0)
    if along_y:
        xm = (x0 + x1) / 2
        return [_Row(x0, y0, xm, y1, "W", fronts("W")), _Row(xm, y0, x1, y1, "E", fronts("E"))]
    ym = (y0 + y1) / 2
    return [_Row(x0, y0, x1, ym, "S", fronts("S")), _Row(x0, ym, x1, y1, "N", fronts("N"))]


# --- footprints in local lot coordinates (u: 0..width along the street, v: depth) --------------

def _rect_or_l(rng, area: float, w_max: float, l_max: float, aspect: tuple[float, float],
               l_rate: float) -> Polygon | None:
    """A rectangle or L-shape of about ``area`` m2 inside [0, w_max] x [0, l_max], at the origin."""
    if w_max < 3 or l_max < 3:
        return None
    is_l = rng.random() < l_rate
    a, b = (float(rng.uniform(0.3, 0.5)), float(rng.uniform(0.3, 0.5))) if is_l else (0.0, 0.0)
    bbox_area = area / (1.0 - a * b)
    r = float(rng.uniform(*aspect))           # depth / width
    w = math.sqrt(bbox_area / r)
    w = min(w, w_max)
    ln = min(bbox_area / w, l_max)
    w = min(w_max, bbox_area / ln)
    if is_l:
        nw, nl = a * w, b * ln
        left = rng.random() < 0.5              # which back corner is cut away
        if left:
            pts = [(0, 0), (w, 0), (w, ln), (nw, ln), (nw, ln - nl), (0, ln - nl)]
        else:
            pts = [(0, 0), (w, 0), (w, ln - nl), (w - nw, ln - nl), (w - nw, ln), (0, ln)]
        return Polygon(pts)
    return box(0.0, 0.0, w, ln)


def _courtyard(area: float, w_max: float, l_max: float) -> Polygon | None:
    """An outer rectangle with a centred rectangular hole (ring >= 8 m, hole >= 8 m), ~area."""
    for scale in (1.0, 0.9, 0.8):
        wo, lo = w_max * scale, l_max * scale
        disc = (wo + lo) ** 2 - 4 * area
        if disc < 0:
            continue
        r = ((wo + lo) - math.sqrt(disc)) / 4    # ring width giving the target area
        if r >= 8.0 and wo - 2 * r >= 8.0 and lo - 2 * r >= 8.0:
            return Polygon([(0, 0), (wo, 0), (wo, lo), (0, lo)],
                           [[(r, r), (r, lo - r), (wo - r, lo - r), (wo - r, r)]])
    return None


def _place(g: Polygon, u_lo: float, u_hi: float, v_lo: float, v_hi: float, rng) -> Polygon:
    """Move footprint ``g`` (at the origin) to a random spot with u in [u_lo, u_hi], v from v_lo."""
    minx, miny, maxx, maxy = g.bounds
    du = max(0.0, (u_hi - u_lo) - (maxx - minx))
    return affinity.translate(g, u_lo - minx + float(rng.uniform(0, du)) if du > 0 else u_lo - minx,
                              v_lo - miny)


# --- the city ---------------------------------------------------------------------------------

_KIND_CLASS = {
    "house": BuildingClass.SPARSE, "duplex": BuildingClass.MEDIUM, "apartments": BuildingClass.DENSE,
    "commercial": BuildingClass.OBSTACLE, "industrial": BuildingClass.OBSTACLE,
    "retail": BuildingClass.OBSTACLE, "church": BuildingClass.OBSTACLE, "school": BuildingClass.OBSTACLE,
    "garage": BuildingClass.IGNORED, "shed": BuildingClass.IGNORED,
}


def synthetic_city(seed: int, size_m: tuple[float, float] = (1000, 1000),
                   params: SyntheticParams | None = None, frame: GeoFrame | None = None) -> City:
    """A synthetic city (see the module docstring), deterministic in (seed, size_m, params).

    Buildings lie inside ``[0, size_m[0]] x [0, size_m[1]]`` of the local frame ``frame``
    (default: Portland Gateway). Tags: ``building`` (house, duplex, apartments, commercial,
    industrial, retail, church, school, garage, shed), ``building:levels``, ``synthetic:arterial``
    ('yes' on parcels fronting an arterial).
    """
    p = params or SyntheticParams()
    rng = np.random.default_rng(_seed_seq(seed))
    layout = _layout(rng, size_m, p)
    out: list[Building] = []

    def add(fp: Polygon, row: _Row, u0: float, kind: str, height: float, levels: int) -> None:
        cls = _KIND_CLASS[kind]
        out.append(Building(
            footprint=row.to_world(fp, u0), height=round(float(height), 2), cls=cls,
            source_id=f"synthetic/{len(out)}", base=0.0, height_rule="generated",
            tags={"building": kind, "building:levels": str(levels),
                  "synthetic:arterial": "yes" if row.arterial else "no"},
            ignored_reason=SHED_REASON if cls is BuildingClass.IGNORED else ""))

    art_w = np.array([p.arterial_commercial, p.arterial_apartment, p.arterial_house, p.arterial_duplex])
    int_w = np.array([p.interior_house, p.interior_duplex, p.interior_apartment, p.interior_other])
    art_w, int_w = art_w / art_w.sum(), int_w / int_w.sum()
    sb, ss, sr = p.setback_front, p.setback_side, p.setback_rear

    for block in layout.blocks:
        for row in _rows(block, layout):
            n_lots = max(1, int(round(row.length / float(rng.uniform(*p.lot_frontage)))))
            f = row.length / n_lots
            d = row.depth
            i = 0
            while i < n_lots:
                if row.arterial:
                    use = ("commercial", "apartments", "house", "duplex")[rng.choice(4, p=art_w)]
                else:
                    use = ("house", "duplex", "apartments", "other")[rng.choice(4, p=int_w)]
                if use == "apartments" and ((n_lots - i) * f - 2 * ss) * (d - sb - sr) < p.apartment_area[0]:
                    use = "house"      # not enough room left in this row for an apartment block
                u0 = i * f
                if use in ("house", "duplex"):
                    i += 1
                    width = f
                    if use == "house":
                        area = float(np.clip(p.house_area_median * math.exp(rng.normal(0, p.house_area_sigma)),
                                             *p.house_area_range))
                        two = rng.random() < p.house_two_storey
                        height = rng.uniform(*(p.house_height_two if two else p.house_height_one))
                        levels = 2 if two else 1
                    else:
                        area = float(rng.uniform(*p.duplex_area))
                        height, levels = rng.uniform(*p.duplex_height), 2
                    l_max = min(d - sb - sr, 0.6 * d)
                    g = _rect_or_l(rng, area, width - 2 * ss, l_max, (0.9, 1.6), p.l_shape_rate)
                    if g is None:
                        continue
                    g = _place(g, ss, width - ss, sb + float(rng.uniform(0, 3)), d - sr, rng)
                    add(g, row, u0, use, height, levels)
                    if use == "house" and rng.random() < p.shed_rate:
                        back = g.bounds[3] + 2.0
                        s_area = float(rng.uniform(*p.shed_area))
                        sw = math.sqrt(s_area * float(rng.uniform(0.6, 1.4)))
                        sl = s_area / sw
                        if back + sl <= d - 1.0 and sw <= width - 2 * ss:
                            sg = _place(box(0, 0, sw, sl), ss, width - ss, back + float(rng.uniform(0, 2)), d, rng)
                            if sg.bounds[3] <= d - 1.0:
                                kind = "garage" if s_area >= 18 else "shed"
                                add(sg, row, u0, kind, rng.uniform(*p.shed_height), 1)
                    continue
                # bigger buildings span one or more lots
                l_max = d - sb - sr
                if use == "apartments":
                    area = float(rng.uniform(*p.apartment_area))
                    storeys = int(rng.integers(p.apartment_storeys[0], p.apartment_storeys[1] + 1))
                    height = min(p.apartment_height_max, storeys * rng.uniform(3.0, 3.4) + rng.uniform(0.5, 1.0))
                    kind, levels = "apartments", storeys
                elif use == "commercial":
                    lo, hi = p.commercial_area
                    area = float(math.exp(rng.uniform(math.log(max(lo, 1.0)), math.log(max(hi, 1.0)))))
                    height = rng.uniform(*p.commercial_height)
                    kind = "commercial" if rng.random() < 0.6 else "industrial"
                    levels = max(1, int(height // 4))
                else:  # interior 'other'
                    area = float(rng.uniform(*p.other_area))
                    height = rng.uniform(*p.commercial_height)
                    kind = ("retail", "church", "school", "industrial")[int(rng.integers(4))]
                    levels = max(1, int(height // 4))
                k = max(1, math.ceil((area / l_max + 2 * ss) / f))
                k = min(k, n_lots - i)
                width = k * f
                i += k
                w_max = width - 2 * ss
                g = None
                if use == "apartments" and area > 1000 and rng.random() < p.courtyard_rate:
                    g = _courtyard(area, w_max, l_max)
                if g is None:
                    aspect = (0.5, 1.5)
                    g = _rect_or_l(rng, area, w_max, l_max, aspect, 0.0 if use == "apartments" else p.l_shape_rate)
                if g is None:
                    continue
                g = _place(g, ss, width - ss, sb, d - sr, rng)
                add(g, row, u0, kind, height, levels)

    return City(name=f"synthetic-{seed}", frame=frame or PORTLAND_GATEWAY, buildings=tuple(out),
                source=f"synthetic_city(seed={seed}, size_m=({float(size_m[0]):g}, {float(size_m[1]):g}))",
                synthetic=True)
