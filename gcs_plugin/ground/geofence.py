"""Geofence polygons in WGS84 lat/lon and the point-in-polygon test.

Fences are small (hundreds of metres), so the polygon is treated as planar in (lon, lat)
degrees: the error against a geodesic polygon is far below GPS and geolocation accuracy at
those sizes. Fences across the antimeridian or a pole are rejected.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class Geofence:
    """A named polygon; ``vertices`` are ``(lat_deg, lon_deg)``, closed implicitly."""

    name: str
    vertices: tuple[tuple[float, float], ...]

    def __post_init__(self) -> None:
        if len(self.vertices) < 3:
            raise ValueError(f"geofence {self.name!r} needs at least 3 vertices, got "
                             f"{len(self.vertices)}")
        for lat, lon in self.vertices:
            if not (math.isfinite(lat) and math.isfinite(lon) and -90 < lat < 90
                    and -180 <= lon <= 180):
                raise ValueError(f"geofence {self.name!r}: vertex ({lat}, {lon}) is not a "
                                 "valid (lat_deg, lon_deg)")
        lons = [v[1] for v in self.vertices]
        if max(lons) - min(lons) > 180:
            raise ValueError(f"geofence {self.name!r} spans the antimeridian; split it")

    def contains(self, lat_deg: float, lon_deg: float) -> bool:
        """True when the point is inside (points on an edge count as inside when the
        crossing test says so; edges are measure-zero for real fixes)."""
        return point_in_polygon(lat_deg, lon_deg, self.vertices)


def point_in_polygon(lat: float, lon: float, poly: Sequence[tuple[float, float]]) -> bool:
    """Even-odd ray casting along +lon."""
    inside = False
    n = len(poly)
    j = n - 1
    for i in range(n):
        lat_i, lon_i = poly[i]
        lat_j, lon_j = poly[j]
        if (lat_i > lat) != (lat_j > lat):
            lon_cross = lon_i + (lat - lat_i) * (lon_j - lon_i) / (lat_j - lat_i)
            if lon < lon_cross:
                inside = not inside
        j = i
    return inside
