"""The one local-tangent-plane convention of the project: flat-earth ENU <-> WGS84.

Also the attitude convention (NED z-y-x, as MAVLink). Every part that converts (simulator,
geolocation, MAVLink telemetry, Foxglove locations)
uses these functions, so a position written by one is read back exactly by another.
Equirectangular about the origin: < 1 cm error within a few km of it, plenty for a
surveillance flight.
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


def enu_to_latlon(east_m: float, north_m: float, lat0_deg: float,
                  lon0_deg: float) -> tuple[float, float]:
    """Local (east, north) metres about ``(lat0, lon0)`` -> (lat, lon) degrees."""
    lat = lat0_deg + math.degrees(north_m / EARTH_RADIUS_M)
    lon = lon0_deg + math.degrees(east_m / (EARTH_RADIUS_M * math.cos(math.radians(lat0_deg))))
    return lat, lon


def latlon_to_enu(lat_deg: float, lon_deg: float, lat0_deg: float,
                  lon0_deg: float) -> tuple[float, float]:
    """Inverse of :func:`enu_to_latlon`: (east, north) metres."""
    north = math.radians(lat_deg - lat0_deg) * EARTH_RADIUS_M
    east = math.radians(lon_deg - lon0_deg) * EARTH_RADIUS_M * math.cos(math.radians(lat0_deg))
    return east, north
