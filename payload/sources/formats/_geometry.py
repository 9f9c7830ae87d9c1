"""Sensor geometry for formats that do not store it (text, MATLAB, N-MNIST).

The smallest well-known sensor that holds every coordinate is taken: a recording whose
events reach x = 303, y = 239 came from a 304x240 ATIS, not from a 304x240 crop of
something bigger. When no known sensor fits, the bounding size ``max + 1`` is used.
"""

from __future__ import annotations

from payload.events import Sensor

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
