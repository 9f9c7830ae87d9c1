"""The 95 % radius of a fix whose ray is within a finite-difference step of the off-nadir
limit (constructed camera and telemetry, no simulator)."""

from __future__ import annotations

import math

import pytest

from payload.config.schema import GeolocationConfig
from payload.geodesy import enu_to_latlon
from payload.geolocation import Geolocator, TelemetryHistory
from payload.records import CameraModel, TelemetrySample
from payload.track import Track, TrackStatus

ORIGIN = (37.0, -6.0)
CAMERA = CameraModel(346, 260, 300.0, 300.0, 173.0, 130.0)


def _accuracy(u_px: float, east_m: float) -> float:
    """95 % radius of a fix at pixel (u, 130) from a level hover 30 m up, ``east_m`` east of
    the origin, with rays beyond 30 deg off nadir rejected."""
    geo = Geolocator(GeolocationConfig(max_off_nadir_deg=30.0), CAMERA, ORIGIN)
    lat, lon = enu_to_latlon(east_m, 0.0, *ORIGIN)
    hist = TelemetryHistory(
        TelemetrySample(t, lat, lon, 30.0, (east_m, 0.0, 30.0), (0.0, 0.0, 0.0), 0.0, 0.0, 0.0)
        for t in range(0, 1_000_001, 20_000))
    cov = tuple(tuple(1.0 if i == j else 0.0 for j in range(4)) for i in range(4))
    tr = Track(1, 500_000, (u_px, 130.0, 0.0, 0.0), cov,  # type: ignore[arg-type]
               (u_px - 5, 125.0, u_px + 5, 135.0), TrackStatus.CONFIRMED, 10, 0)
    fix = geo.locate(tr, hist)
    assert fix is not None
    return fix.horizontal_accuracy_m


@pytest.mark.parametrize("east_m", [0.0, 1000.0, -3000.0])
def test_ray_next_to_the_off_nadir_limit_keeps_a_local_accuracy(east_m: float) -> None:
    # GIVEN a pixel 0.3 px inside the 30 deg limit: its +0.5 px neighbour's ray misses
    u_edge = CAMERA.cx_px + CAMERA.fx_px * math.tan(math.radians(30.0)) - 0.3
    u_inside = u_edge - 2.0
    # THEN its accuracy is that of a pixel 2 px further in (both ~2.8 m here), wherever the
    # vehicle is relative to the ENU origin (a missed ray taken as the origin made it
    # 37 m at the origin and 2.2 km at 1 km from it)
    assert _accuracy(u_edge, east_m) == pytest.approx(_accuracy(u_inside, east_m), rel=0.05)
