"""Event-camera surveillance payload for drones.

Data flow (one sub-package per stage, wired top to bottom in ``payload.pipeline``)::

    sources  -> rate (meter + random-discard control) -> packaging (closed loop)
             -> apm (attention priority map filter) -> corners (eFAST / Arc*)
             -> cornertracks -> clustering -> detections -> tracking (Kalman)
             -> geolocation -> publish (zenoh, MAVLink) | recording (MCAP)

Contracts shared by every stage: ``payload.events`` (the one event dtype and batch type),
``payload.stage`` (``process`` + counters), ``payload.config`` (the one schema).
"""

from __future__ import annotations

from importlib.metadata import PackageNotFoundError, version

from payload.events import EVENT_DTYPE, EventBatch, Sensor

try:
    __version__ = version("uas-event-payload")
except PackageNotFoundError:  # running from a source tree without install
    __version__ = "0.0.0+src"

__all__ = ["EVENT_DTYPE", "EventBatch", "Sensor", "__version__"]
