"""The one local-tangent-plane convention of the project: flat-earth ENU <-> WGS84.

Also the attitude convention (NED z-y-x, as MAVLink). Every part that converts (simulator,
geolocation, MAVLink telemetry, Foxglove locations)
uses these functions, so a position written by one is read back exactly by another.
Equirectangular about the origin: < 1 cm error within a few km of it, plenty for a
surveillance flight. Longitude differences go the short way round and longitudes come back
in [-180, 180], so a flight across the antimeridian stays a few metres from its origin
(not 40 000 km); near the poles the flat-earth model itself fails.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

EARTH_RADIUS_M = 6_378_137.0
"""WGS84 equatorial radius (m): the flat-earth scale used throughout."""

ENU_FROM_NED = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
"""ENU from NED: swap the horizontal axes, flip z (MAVLink attitudes are NED)."""


def rot_zyx(roll_rad: float, pitch_rad: float, yaw_rad: float) -> npt.NDArray[np.float64]:
    """Body (FRD) -> NED rotation of an attitude, aerospace z-y-x order (as MAVLink ATTITUDE)."""
    cr, sr = math.cos(roll_rad), math.sin(roll_rad)
    cp, sp = math.cos(pitch_rad), math.sin(pitch_rad)
    cy, sy = math.cos(yaw_rad), math.sin(yaw_rad)
    return np.array([
        [cp * cy, sr * sp * cy - cr * sy, cr * sp * cy + sr * sy],
        [cp * sy, sr * sp * sy + cr * cy, cr * sp * sy - sr * cy],
        [-sp, sr * cp, cr * cp],
    ])


def wrap_lon_deg(lon_deg: float) -> float:
    """A longitude (or a difference of two) in [-180, 180]: exact, the identity inside it;
    nan and inf as they are."""
    return math.remainder(lon_deg, 360.0) if math.isfinite(lon_deg) else lon_deg


def enu_to_latlon(east_m: float, north_m: float, lat0_deg: float,
                  lon0_deg: float) -> tuple[float, float]:
    """Local (east, north) metres about ``(lat0, lon0)`` -> (lat, lon) degrees."""
    lat = lat0_deg + math.degrees(north_m / EARTH_RADIUS_M)
    lon = lon0_deg + math.degrees(east_m / (EARTH_RADIUS_M * math.cos(math.radians(lat0_deg))))
    return lat, wrap_lon_deg(lon)


def latlon_to_enu(lat_deg: float, lon_deg: float, lat0_deg: float,
                  lon0_deg: float) -> tuple[float, float]:
    """Inverse of :func:`enu_to_latlon`: (east, north) metres."""
    north = math.radians(lat_deg - lat0_deg) * EARTH_RADIUS_M
    dlon = wrap_lon_deg(lon_deg - lon0_deg)  # the short way across the antimeridian
    east = math.radians(dlon) * EARTH_RADIUS_M * math.cos(math.radians(lat0_deg))
    return east, north
