"""Shared helpers for the MAVLink tests: free UDP ports, tracks with known geometry."""

from __future__ import annotations

import socket
import time
from collections.abc import Callable

from payload.track import GeoFix, Track, TrackStatus

EYE = ((1.0, 0.0, 0.0, 0.0), (0.0, 1.0, 0.0, 0.0), (0.0, 0.0, 1.0, 0.0), (0.0, 0.0, 0.0, 1.0))


def free_udp_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return int(port)


def track(track_id: int, cx: float, cy: float, half: float = 10.0, age_us: int = 500_000,
          status: TrackStatus = TrackStatus.CONFIRMED, geo: GeoFix | None = None) -> Track:
    return Track(track_id, 1_000_000, (cx, cy, 0.0, 0.0), EYE,
                 (cx - half, cy - half, cx + half, cy + half), status, 10, age_us, geo=geo)


def wait_for(pred: Callable[[], bool], timeout_s: float = 5.0) -> bool:
    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end:
        if pred():
            return True
        time.sleep(0.01)
    return pred()
