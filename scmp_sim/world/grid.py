"""Discretise a city into the planner's grid, and map cells to local metres and GPS.

Rules (the paper's abstraction of the Portland data, made exact):

* The grid is ``shape`` = (X, Y, Z) cells of ``cell_size`` metres; cell (i, j, k) spans east
  [e0 + i c, e0 + (i+1) c), north [n0 + j c, n0 + (j+1) c) and up [k c, (k+1) c) from the
  grid's south-west ground corner (e0, n0) in the city's local frame.
* A building occupies the cells of column (i, j) whose centre its footprint covers (holes are
  not covered), from layer floor(base / c) up to ceil((base + height) / c) - 1: a 4.6 m house
  fills one 10 m layer, an 18 m apartment block two.
* Cells of residential buildings become private-region centres of that class (one region per
  cell: a larger block carries more risk) and, being buildings, obstacles too; cells of
  obstacle buildings go to O only. Where footprints overlap a cell centre, residential beats
  obstacle and the higher impact class wins.
* lambda_o and lambda_p are reported as in planner.generate: the fraction of all grid cells that
  are obstacle-only cells and private-region cells respectively.
* Flight clearance: a cell that a building reaches into without covering its centre (it overlaps
  the cell's square by more than ``PARTIAL_OVERLAP_M2``, in a layer the building's height spans)
  is no building cell and no region, but it is not free to fly either (``GridMap.partial``, part of
  ``obstacles``). The vehicle flies straight between the centres of free cells, so a flown
  segment then never comes nearer than half a cell to a building. Without this rule a path low
  between houses (the camera risk model makes such paths cheap) flew into walls that reach into a
  "free" cell: two of three demo flights on portland-gateway-100 did.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import shapely

from planner.model import DEFAULT_RISK_CLASSES, BlockedEndpoint, GridWorld, RiskClass, nearest_free_cell

from .city import BuildingClass, City, WorldDataError
from .geo import GeoFrame

#: Cell codes of GridMap.cell_class (order = priority when footprints overlap).
CODE = {None: 0, BuildingClass.OBSTACLE: 1, BuildingClass.DENSE: 2, BuildingClass.MEDIUM: 3,
        BuildingClass.SPARSE: 4}
CLASS_OF_CODE = {v: k for k, v in CODE.items()}
#: A building overlapping a cell's square by more than this (m^2) blocks the cell for flight;
#: footprints that only touch a cell's edge (box worlds aligned with the grid) do not.
PARTIAL_OVERLAP_M2 = 0.01


@dataclass(frozen=True)
class GridSpec:
    """Where the grid lies: south-west ground corner (east, north) metres, cell size, shape."""

    origin: tuple[float, float]
    cell_size: float
    shape: tuple[int, int, int]

    def __post_init__(self) -> None:
        if not (self.cell_size > 0 and math.isfinite(self.cell_size)):
            raise WorldDataError(f"grid cell size must be > 0 m, got {self.cell_size}")
        if len(self.shape) != 3 or min(self.shape) < 1:
            raise WorldDataError(f"grid shape must be three positive integers, got {self.shape}")

    @staticmethod
    def centred(centre: tuple[float, float], cell_size: float, shape: tuple[int, int, int]) -> "GridSpec":
        e = centre[0] - shape[0] * cell_size / 2
        n = centre[1] - shape[1] * cell_size / 2
        return GridSpec((e, n), cell_size, tuple(int(s) for s in shape))  # type: ignore[arg-type]

    @property
    def extent(self) -> tuple[float, float, float, float]:
        e0, n0 = self.origin
        return (e0, n0, e0 + self.shape[0] * self.cell_size, n0 + self.shape[1] * self.cell_size)


@dataclass(frozen=True, eq=False)
class GridMap:
    """A discretised city: per-cell class codes, the building index of each cell, and the frame."""

    spec: GridSpec
    frame: GeoFrame
    cell_class: np.ndarray      # uint8 (X, Y, Z), CODE values
    cell_building: np.ndarray   # int32 (X, Y, Z), index into city.buildings, -1 for none
    city: City
    #: bool (X, Y, Z): cells a building reaches into without covering the centre (flight clearance)
    partial: np.ndarray | None = None

    @property
    def shape(self) -> tuple[int, int, int]:
        return self.spec.shape

    @property
    def obstacles(self) -> np.ndarray:
        """Cells not free to fly: building cells and the cells buildings reach into."""
        occ = self.cell_class > 0
        return occ if self.partial is None else occ | self.partial

    def stats(self) -> dict:
        total = self.cell_class.size
        occ = {c.value: int(np.sum(self.cell_class == code)) for c, code in CODE.items() if c is not None}
        buildings = np.unique(self.cell_building[self.cell_building >= 0])
        return {
            "cells": total,
            "cells_per_class": occ,
            "lambda_o": occ["obstacle"] / total,
            "lambda_p": (occ["sparse"] + occ["medium"] + occ["dense"]) / total,
            "buildings_in_grid": int(len(buildings)),
            "cells_partly_covered": int(self.partial.sum()) if self.partial is not None else 0,
            "columns_occupied": int(np.sum(self.cell_class.max(axis=2) > 0)),
        }

    # --- cell <-> metres <-> GPS -------------------------------------------------------------
    def cell_centre_local(self, cell) -> np.ndarray:
        """(east, north, up) metres of cell centres; cell may be (3,) or (N, 3)."""
        c = np.asarray(cell, dtype=np.float64)
        cs = self.spec.cell_size
        e0, n0 = self.spec.origin
        return np.stack([e0 + (c[..., 0] + 0.5) * cs, n0 + (c[..., 1] + 0.5) * cs, (c[..., 2] + 0.5) * cs], axis=-1)

    def local_to_cell(self, enu) -> np.ndarray:
        p = np.asarray(enu, dtype=np.float64)
        cs = self.spec.cell_size
        e0, n0 = self.spec.origin
        return np.stack([np.floor((p[..., 0] - e0) / cs), np.floor((p[..., 1] - n0) / cs),
                         np.floor(p[..., 2] / cs)], axis=-1).astype(np.int64)

    def cell_to_gps(self, cell) -> np.ndarray:
        """(lat, lon, alt) of cell centres: alt in metres above the frame origin's altitude."""
        p = self.cell_centre_local(cell)
        lon, lat = self.frame.to_lonlat(p[..., 0], p[..., 1])
        return np.stack([lat, lon, p[..., 2] + self.frame.alt], axis=-1)

    def gps_to_cell(self, lat, lon, alt) -> np.ndarray:
        e, n = self.frame.to_local(lon, lat)
        return self.local_to_cell(np.stack([e, n, np.asarray(alt, dtype=np.float64) - self.frame.alt], axis=-1))

    # --- what blocks a cell ------------------------------------------------------------------
    def cell_cover(self, cell) -> list[tuple[int, float, bool]]:
        """The buildings that make ``cell`` (x, y, z) an obstacle: (index into city.buildings,
        m2 of the cell's square its footprint covers, whether it covers the cell's centre) for
        each building whose layers (discretise's rule) include the cell's and whose footprint
        overlaps the square by more than ``PARTIAL_OVERLAP_M2``; largest cover first."""
        i, j, k = (int(v) for v in cell)
        cs = self.spec.cell_size
        e0, n0 = self.spec.origin
        sq = shapely.box(e0 + i * cs, n0 + j * cs, e0 + (i + 1) * cs, n0 + (j + 1) * cs)
        centre = (e0 + (i + 0.5) * cs, n0 + (j + 0.5) * cs)
        out = []
        for bi, b in enumerate(self.city.buildings):
            k0, k1 = _layers(b, cs, self.shape[2])
            if b.cls is BuildingClass.IGNORED or not k0 <= k <= k1 or not b.footprint.intersects(sq):
                continue
            a = float(b.footprint.intersection(sq).area)
            if a > PARTIAL_OVERLAP_M2:
                out.append((bi, a, bool(shapely.contains_xy(b.footprint, *centre))))
        return sorted(out, key=lambda t: (not t[2], -t[1]))

    def blocked_endpoint(self, what: str, cell) -> BlockedEndpoint | None:
        """Why ``cell`` (a start or goal, ``what``) is not free to fly, or None if it is: the
        building whose footprint covers the cell's centre, or the buildings that reach into it
        (how many m2 of the cell, and the flight-clearance rule of the module docstring), with
        the nearest free cell (same layer first)."""
        c = tuple(int(v) for v in cell)
        if not self.obstacles[c]:
            return None
        cs = self.spec.cell_size
        cell_m2 = cs * cs
        cover = self.cell_cover(c)
        b = int(self.cell_building[c])
        if b >= 0:
            bld = self.city.buildings[b]
            a = next((x[1] for x in cover if x[0] == b), cell_m2)
            cause = (f"is inside building {bld.source_id} ({bld.cls.value}, {bld.height:.1f} m): its footprint covers "
                     f"the cell's centre ({a:.0f} of the cell's {cell_m2:.0f} m2)")
        else:
            one = len(cover) == 1
            parts = [f"{self.city.buildings[bi].source_id} ({self.city.buildings[bi].cls.value}, "
                     f"{self.city.buildings[bi].height:.1f} m{'' if one else f', {a:.0f} m2'})" for bi, a, _ in cover]
            names = " and ".join(parts[:2]) + (f" and {len(parts) - 2} more" if len(parts) > 2 else "")
            total = sum(a for _, a, _ in cover)
            cause = (f"is not free: building{'' if one else 's'} {names} cover{'s' if one else ''} "
                     f"{total:.0f} m2 ({100 * total / cell_m2:.0f} %) of the {cell_m2:.0f} m2 cell but not its centre; "
                     f"by the flight-clearance rule a cell a building reaches into (by more than "
                     f"{PARTIAL_OVERLAP_M2:g} m2, in a layer its height spans) is not free to fly, so that paths keep "
                     f"half a cell ({cs / 2:g} m) from walls")
        return BlockedEndpoint(what, c, cause, nearest_free_cell(self.obstacles, c))

    # --- planner world -----------------------------------------------------------------------
    def grid_world(self, start, goal, risk_classes: tuple[RiskClass, ...] = DEFAULT_RISK_CLASSES, *,
                   check: bool = True) -> GridWorld:
        """The planner's GridWorld: O = all building cells and the cells buildings reach into;
        residential cells = region centres.

        Raises WorldDataError if start or goal lies outside the grid, or (``check``) is not free
        to fly: :meth:`blocked_endpoint`'s line, with the fix (``grid.start = [...]``).
        """
        names = [rc.name for rc in risk_classes]
        for what, c in (("start", start), ("goal", goal)):
            c = tuple(int(v) for v in c)
            if not all(0 <= c[i] < self.shape[i] for i in range(3)):
                raise WorldDataError(f"{what} {c} lies outside the grid {self.shape}")
            blocked = self.blocked_endpoint(what, c) if check else None
            if blocked is not None:
                raise WorldDataError(blocked.message(f"grid.{what}"))
        centres, classes = [], []
        for cls in (BuildingClass.SPARSE, BuildingClass.MEDIUM, BuildingClass.DENSE):
            idx = np.argwhere(self.cell_class == CODE[cls])
            if len(idx) == 0:
                continue
            if cls.value not in names:
                raise WorldDataError(f"risk class table has no class {cls.value!r}")
            centres.append(idx)
            classes.append(np.full(len(idx), names.index(cls.value)))
        c = np.concatenate(centres) if centres else np.zeros((0, 3), dtype=np.int64)
        k = np.concatenate(classes) if classes else np.zeros(0, dtype=np.int64)
        return GridWorld(self.obstacles, c, k, tuple(start), tuple(goal), risk_classes)


def _layers(b, cs: float, z: int) -> tuple[int, int]:
    """The first and last grid layer building ``b`` occupies: floor(base / cs) up to
    ceil((base + height) / cs) - 1, clipped to the grid's ``z`` layers (last < first: none)."""
    return max(int(math.floor(b.base / cs)), 0), min(int(math.ceil((b.base + b.height) / cs)) - 1, z - 1)


def discretise(city: City, spec: GridSpec) -> GridMap:
    """Rasterise the city's modelled buildings into ``spec`` (rules in the module docstring)."""
    X, Y, Z = spec.shape
    cs = spec.cell_size
    e0, n0 = spec.origin
    cell_class = np.zeros(spec.shape, dtype=np.uint8)
    cell_building = np.full(spec.shape, -1, dtype=np.int32)
    partial = np.zeros(spec.shape, dtype=bool)
    grid_box = shapely.box(e0, n0, e0 + X * cs, n0 + Y * cs)
    for bi, b in enumerate(city.buildings):
        if b.cls is BuildingClass.IGNORED:
            continue
        minx, miny, maxx, maxy = b.footprint.bounds
        if maxx < e0 or maxy < n0 or minx > e0 + X * cs or miny > n0 + Y * cs:
            continue
        if not b.footprint.intersects(grid_box):
            continue
        i0 = max(int(math.floor((minx - e0) / cs - 0.5)), 0)
        i1 = min(int(math.ceil((maxx - e0) / cs - 0.5)), X - 1)
        j0 = max(int(math.floor((miny - n0) / cs - 0.5)), 0)
        j1 = min(int(math.ceil((maxy - n0) / cs - 0.5)), Y - 1)
        if i1 < i0 or j1 < j0:
            continue
        ii, jj = np.meshgrid(np.arange(i0, i1 + 1), np.arange(j0, j1 + 1), indexing="ij")
        xs = e0 + (ii + 0.5) * cs
        ys = n0 + (jj + 0.5) * cs
        inside = shapely.contains_xy(b.footprint, xs, ys)
        k0, k1 = _layers(b, cs, Z)
        if k1 < k0:
            continue
        # cells it reaches into (any cell of the bbox, one more ring for the rounding above)
        pi0, pi1 = max(int(math.floor((minx - e0) / cs)), 0), min(int(math.floor((maxx - e0) / cs)), X - 1)
        pj0, pj1 = max(int(math.floor((miny - n0) / cs)), 0), min(int(math.floor((maxy - n0) / cs)), Y - 1)
        if pi1 >= pi0 and pj1 >= pj0:
            pii, pjj = np.meshgrid(np.arange(pi0, pi1 + 1), np.arange(pj0, pj1 + 1), indexing="ij")
            sq = shapely.box(e0 + pii.ravel() * cs, n0 + pjj.ravel() * cs, e0 + (pii.ravel() + 1) * cs,
                             n0 + (pjj.ravel() + 1) * cs)
            over = shapely.area(shapely.intersection(b.footprint, sq)) > PARTIAL_OVERLAP_M2
            if over.any():
                partial[pii.ravel()[over], pjj.ravel()[over], k0:k1 + 1] = True
        if not inside.any():
            continue
        code = CODE[b.cls]
        ci, cj = ii[inside], jj[inside]
        for k in range(k0, k1 + 1):
            cur = cell_class[ci, cj, k]
            win = code > cur
            cell_class[ci[win], cj[win], k] = code
            cell_building[ci[win], cj[win], k] = bi
    partial &= cell_class == 0
    return GridMap(spec, city.frame, cell_class, cell_building, city, partial)
