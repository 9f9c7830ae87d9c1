"""Geolocation: tracks in the image -> latitude, longitude and a 95 % horizontal accuracy.

>>> geo = Geolocator(cfg.geolocation, info.camera, (info.origin_lat_deg, info.origin_lon_deg))  # doctest: +SKIP
>>> history.extend(batch.telemetry)                     # doctest: +SKIP
>>> fix = geo.locate(track, history)                    # doctest: +SKIP
"""

from payload.geolocation.geolocator import Geolocator
from payload.geolocation.telemetry import TelemetryHistory, VehiclePose

__all__ = ["Geolocator", "TelemetryHistory", "VehiclePose"]
