"""The presence registry: where a drone's mere presence near a private region is denied.

Eq (1) denies the cells within r_low of a region's centre cell (risk inf: presence there is not
acceptable at all, whatever the camera does). A presence model says which cells *beyond* that
centre disc are denied too, as data the camera risk model writes into its stencils
(:mod:`scmp_sim.world.exposure`): ``factory(area, gmap, r_low_m) -> (n, 3) int cells``, ``area``
the region's private area (a shapely polygon, or None), ``r_low_m`` the world's r_low in metres.

``centre``: none beyond the centre disc (eq 1's distance, the paper's meaning; the default of
assets/m100/params.toml [privacy] presence). ``yard``: also every cell whose centre lies within
r_low (3-D distance) of the yard itself, so a cell 5 m straight over a garden is denied.

A world names its model in ``[risk] presence`` (params.toml's ``[privacy] presence`` by
default); :func:`check_presence` turns a bad name into the world's one-line error.

Imports: numpy, shapely, :mod:`planner.registry`, :mod:`.grid`, :mod:`.city` (the error type).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import shapely

from planner.registry import Registry

from .city import WorldDataError
from .grid import GridMap


@dataclass(frozen=True)
class PresenceTraits:
    """uses_area: the denied cells depend on the region's private area (False: on its centre only)."""

    uses_area: bool


def _no_cells(area, gmap: GridMap, r_low_m: float) -> np.ndarray:
    """``centre``: nothing beyond the centre disc of eq (1)."""
    return np.zeros((0, 3), dtype=np.int64)


def near_area(poly, gmap: GridMap, r_low_m: float) -> np.ndarray:
    """Cells (n, 3) whose centre lies within ``r_low_m`` (3-D distance) of the private area on
    the ground: presence is denied near the yard itself, not only near the region's centre cell
    (a cell centre 5 m straight over a yard is at 5 m: with the default r_low_m = 5 m it is
    denied)."""
    if poly is None or poly.is_empty:
        return np.zeros((0, 3), dtype=np.int64)
    cs = gmap.spec.cell_size
    e0, n0 = gmap.spec.origin
    X, Y, Z = gmap.shape
    x0, y0, x1, y1 = poly.bounds
    i0, i1 = max(int(math.floor((x0 - r_low_m - e0) / cs)), 0), min(int(math.floor((x1 + r_low_m - e0) / cs)), X - 1)
    j0, j1 = max(int(math.floor((y0 - r_low_m - n0) / cs)), 0), min(int(math.floor((y1 + r_low_m - n0) / cs)), Y - 1)
    kmax = min(int(math.floor(r_low_m / cs - 0.5)), Z - 1)   # layers whose centre height is <= r_low_m
    if i1 < i0 or j1 < j0 or kmax < 0:
        return np.zeros((0, 3), dtype=np.int64)
    ii, jj = np.meshgrid(np.arange(i0, i1 + 1), np.arange(j0, j1 + 1), indexing="ij")
    ii, jj = ii.ravel(), jj.ravel()
    dh = shapely.distance(poly, shapely.points(e0 + (ii + 0.5) * cs, n0 + (jj + 0.5) * cs))
    out = []
    for k in range(kmax + 1):
        z = (k + 0.5) * cs
        hit = np.sqrt(dh * dh + z * z) <= r_low_m + 1e-9
        if hit.any():
            out.append(np.stack([ii[hit], jj[hit], np.full(int(hit.sum()), k)], axis=1))
    return np.concatenate(out).astype(np.int64) if out else np.zeros((0, 3), dtype=np.int64)


#: The presence models: factory(area, gmap, r_low_m) -> (n, 3) denied cells beyond the centre disc.
PRESENCE_MODELS: Registry[PresenceTraits] = Registry("presence model", WorldDataError, capabilities=PresenceTraits)
PRESENCE_MODELS.register("centre", _no_cells, "presence denied within r_low of the region's centre cell (eq 1)",
                         capabilities=PresenceTraits(uses_area=False))
PRESENCE_MODELS.register("yard", near_area, "presence also denied within r_low of the private area (yard) itself",
                         capabilities=PresenceTraits(uses_area=True))


def check_presence(name: str, where: str) -> str:
    """The canonical presence model ``name``, or a one-line WorldDataError naming ``where`` (the
    file's table.key) and the known models."""
    entry = PRESENCE_MODELS.find(name)
    if entry is None:
        raise WorldDataError(f"{where} {name!r} is not one of {', '.join(PRESENCE_MODELS)}{PRESENCE_MODELS.hint(name)}")
    return entry.name
