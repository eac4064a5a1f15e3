"""Geo-referencing: WGS84 lon/lat <-> local East-North-Up metres around a stated origin.

The local frame is a transverse Mercator projection centred on the origin (scale 1 there), so
over a few kilometres east/north distances are true to well under a millimetre per metre. Heights
(up) are metres above the origin's ellipsoidal height, taken as the ``ele`` of the data when given.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
from pyproj import Transformer


@dataclass(frozen=True)
class GeoFrame:
    """A local ENU frame: origin at (lat, lon) degrees, altitude ``alt`` metres (WGS84)."""

    lat: float
    lon: float
    alt: float = 0.0

    def __post_init__(self) -> None:
        if not (-90.0 <= self.lat <= 90.0) or not (-180.0 <= self.lon <= 180.0):
            raise ValueError(f"origin lat/lon out of range: {self.lat}, {self.lon}")

    @cached_property
    def _fwd(self) -> Transformer:
        proj = (f"+proj=tmerc +lat_0={self.lat!r} +lon_0={self.lon!r} +k=1 +x_0=0 +y_0=0 "
                "+ellps=WGS84 +units=m +no_defs")
        return Transformer.from_crs("EPSG:4326", proj, always_xy=True)

    @cached_property
    def _inv(self) -> Transformer:
        proj = (f"+proj=tmerc +lat_0={self.lat!r} +lon_0={self.lon!r} +k=1 +x_0=0 +y_0=0 "
                "+ellps=WGS84 +units=m +no_defs")
        return Transformer.from_crs(proj, "EPSG:4326", always_xy=True)

    def to_local(self, lon, lat) -> tuple[np.ndarray, np.ndarray]:
        """lon/lat degrees (arrays or scalars) -> east, north metres."""
        e, n = self._fwd.transform(np.asarray(lon, dtype=np.float64), np.asarray(lat, dtype=np.float64))
        return np.asarray(e), np.asarray(n)

    def to_lonlat(self, east, north) -> tuple[np.ndarray, np.ndarray]:
        """east, north metres -> lon, lat degrees."""
        lon, lat = self._inv.transform(np.asarray(east, dtype=np.float64), np.asarray(north, dtype=np.float64))
        return np.asarray(lon), np.asarray(lat)
