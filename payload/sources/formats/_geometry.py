"""Sensor geometry for formats that do not store it (text, MATLAB, N-MNIST).

The smallest well-known sensor that holds every coordinate is taken: a recording whose
events reach x = 303, y = 239 came from a 304x240 ATIS, not from a 304x240 crop of
something bigger. When no known sensor fits, the bounding size ``max + 1`` is used.
"""

from __future__ import annotations

import numpy as np

from payload.events import MAX_HEIGHT_PX, MAX_WIDTH_PX, Sensor

# (width, height, name), smallest first; ties broken by order.
KNOWN_SENSORS: tuple[tuple[int, int, str], ...] = (
    (34, 34, "N-MNIST (ATIS crop)"),
    (128, 128, "DVS128"),
    (240, 180, "DAVIS240"),
    (304, 240, "ATIS"),
    (320, 240, "DVXplorer Lite"),
    (346, 260, "DAVIS346"),
    (640, 480, "VGA (DVXplorer / Prophesee Gen3)"),
    (1280, 720, "HD (Prophesee Gen4 / IMX636)"),
)


def infer_sensor(max_x: int, max_y: int, fallback_name: str = "unknown") -> Sensor:
    """The smallest known sensor containing pixel ``(max_x, max_y)``."""
    for w, h, name in KNOWN_SENSORS:
        if max_x < w and max_y < h:
            return Sensor(w, h, name)
    return Sensor(max(1, max_x + 1), max(1, max_y + 1), fallback_name)


def max_xy_on_any_sensor(x: np.ndarray, y: np.ndarray) -> tuple[int, int] | None:
    """Largest x and y over the events that could lie on some sensor (0 <= x <
    ``MAX_WIDTH_PX``, 0 <= y < ``MAX_HEIGHT_PX``), None when none could. A damaged coordinate
    (x = 60000) is damage, not geometry: left out of the guess, the reader's range check
    then reports it at its own event, after yielding every event before it (it made a
    60001 px "sensor" refused with a bare ValueError)."""
    ok = (x >= 0) & (x < MAX_WIDTH_PX) & (y >= 0) & (y < MAX_HEIGHT_PX)
    if not ok.any():
        return None
    return int(x[ok].max()), int(y[ok].max())


def infer_sensor_of(x: np.ndarray, y: np.ndarray, fallback_name: str = "unknown") -> Sensor:
    """:func:`infer_sensor` of the coordinates that could lie on a sensor
    (:func:`max_xy_on_any_sensor`); (0, 0) when none could."""
    m = max_xy_on_any_sensor(x, y)
    return infer_sensor(*(m or (0, 0)), fallback_name)
