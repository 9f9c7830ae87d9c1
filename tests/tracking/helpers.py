"""Constructed detections for tracker tests."""

from __future__ import annotations

from payload.detection import Detection
from payload.events import Sensor

SENSOR = Sensor(346, 260, "test")
STEP_US = 10_000


def det(t_us: int, x: float, y: float, size: float = 10.0, score: float = 1.0) -> Detection:
    h = size / 2
    return Detection(t_us=t_us, box_px=(x - h, y - h, x + h, y + h), centroid_px=(x, y),
                     n_events=50, n_corner_tracks=3, score=score)
