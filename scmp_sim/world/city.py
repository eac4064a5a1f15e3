"""The city model: a list of buildings in local ENU metres, each with a class.

Classes are the paper's three privacy levels of residential buildings (sparse, medium, dense:
houses, duplexes, apartments), obstacles (commercial / industrial / anything else one may not
fly through, no privacy risk) and ignored (tiny sheds, garages: kept with the reason, so counts
can be checked against the source).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from shapely.geometry import MultiPolygon, Polygon
from shapely.geometry.base import BaseGeometry

from ..errors import UserError
from .geo import GeoFrame


class WorldDataError(UserError, ValueError):
    """Bad world data or world file. The message is one line naming the file (and feature id)."""


def check_data_file(path, what: str):
    """The path of an existing, non-empty data file, else a one-line WorldDataError.

    what: the kind of file expected, for the message ('an OSM file', 'a GeoJSON file')."""
    p = Path(path)
    if not p.exists():
        raise WorldDataError(f"{path}: no such file")
    if p.is_dir():
        raise WorldDataError(f"{path}: is a directory, not {what}")
    try:
        empty = p.stat().st_size == 0
    except OSError as e:
        raise WorldDataError(f"{path}: cannot read ({e.strerror or e})") from None
    if empty:
        raise WorldDataError(f"{path}: empty file")
    return p


class BuildingClass(str, enum.Enum):
    SPARSE = "sparse"      # detached houses: high impact (h = 8), r_high = 2 cells
    MEDIUM = "medium"      # duplexes, terraces: moderate (h = 5), r_high = 1.5
    DENSE = "dense"        # apartments, dormitories: low (h = 2), r_high = 1
    OBSTACLE = "obstacle"  # commercial, industrial, institutional: blocks flight, no privacy risk
    IGNORED = "ignored"    # not modelled (sheds, garages, slivers): see Building.ignored_reason

    @property
    def residential(self) -> bool:
        return self in (BuildingClass.SPARSE, BuildingClass.MEDIUM, BuildingClass.DENSE)


#: How a building's height was obtained (recorded per building, counted in `world info`).
HEIGHT_RULES = ("height", "levels", "class_default", "generated")


@dataclass(frozen=True, eq=False)
class Building:
    """One building. ``footprint``: shapely Polygon or MultiPolygon (holes kept), ENU metres.

    base: base elevation (m, up, relative to the frame origin); height: metres above base;
    height_rule: one of HEIGHT_RULES; source_id: e.g. 'way/-123', 'relation/-5', 'feature/17'.
    """

    footprint: BaseGeometry
    height: float
    cls: BuildingClass
    source_id: str
    base: float = 0.0
    height_rule: str = "height"
    tags: dict = field(default_factory=dict)
    ignored_reason: str = ""

    @property
    def area(self) -> float:
        return float(self.footprint.area)

    @property
    def centroid(self) -> tuple[float, float]:
        c = self.footprint.centroid
        return float(c.x), float(c.y)

    def polygons(self) -> list[Polygon]:
        g = self.footprint
        return list(g.geoms) if isinstance(g, MultiPolygon) else [g]


@dataclass(frozen=True, eq=False)
class City:
    """Buildings of one area, in the local frame ``frame``; ``name`` and ``source`` say where from.

    ``warnings`` collects one line per feature that could not be imported (file and id named).
    """

    name: str
    frame: GeoFrame
    buildings: tuple[Building, ...]
    source: str = ""
    synthetic: bool = False
    warnings: tuple[str, ...] = ()

    def of_class(self, cls: BuildingClass) -> list[Building]:
        return [b for b in self.buildings if b.cls is cls]

    def modelled(self) -> list[Building]:
        """Buildings that enter the grid and meshes (all but the ignored ones)."""
        return [b for b in self.buildings if b.cls is not BuildingClass.IGNORED]

    def counts(self) -> dict[str, int]:
        return {c.value: sum(1 for b in self.buildings if b.cls is c) for c in BuildingClass}

    def bounds(self) -> tuple[float, float, float, float]:
        """(min east, min north, max east, max north) of the modelled buildings, metres."""
        bs = self.modelled() or list(self.buildings)
        if not bs:
            return (0.0, 0.0, 0.0, 0.0)
        b = np.array([x.footprint.bounds for x in bs])
        return (float(b[:, 0].min()), float(b[:, 1].min()), float(b[:, 2].max()), float(b[:, 3].max()))
