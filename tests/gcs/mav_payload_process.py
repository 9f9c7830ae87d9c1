"""Payload stand-in for the MAVProxy tests: a real ``MavlinkCamera`` (system 1, component
100) fed with three synthetic tracks at 20 Hz, sending alerts on request.

stdout, one JSON object a line: ``{"event": "ready"}``; ``{"event": "alert", "alert_id",
"created_ns"}`` when an alert is handed to the camera; ``{"event": "command", "command",
"params"}`` for every COMMAND_LONG received; ``{"event": "primary", "track_id"}`` whenever
the camera's primary track changes. Alerts: ``--alert-every-s`` > 0 sends one that often
(``--alerts`` of them), the first after ``--alert-delay-s``.
"""

from __future__ import annotations

import argparse
import json
import sys
import threading
import time
from typing import Any

from payload.alerts import Alert, AlertKind, Severity
from payload.config.schema import MavlinkConfig
from payload.events import Sensor
from payload.publish.mavlink import MavlinkCamera
from payload.track import GeoFix, Track, TrackStatus

EYE = ((1.0, 0.0, 0.0, 0.0), (0.0, 1.0, 0.0, 0.0), (0.0, 0.0, 1.0, 0.0), (0.0, 0.0, 0.0, 1.0))
LONG_TEXT = ("Intruder #{n} confirmed: person walking north-east at 1.4 m/s, "
             "score 0.93, near the east fence")
_out = threading.Lock()


def emit(obj: dict[str, Any]) -> None:
    with _out:
        sys.stdout.write(json.dumps(obj) + "\n")
        sys.stdout.flush()


def tracks(t_us: int) -> list[Track]:
    """Track 3 (oldest, automatic primary), 5 (geolocated) and 8, all confirmed."""
    out = []
    for tid, cx, cy, age_us, geo in (
            (3, 60.0, 50.0, 9_000_000, None),
            (5, 200.0, 130.0, 4_000_000, GeoFix(47.3977, 8.5456, 0.0, 3.0)),
            (8, 300.0, 220.0, 1_500_000, None)):
        out.append(Track(tid, t_us, (cx, cy, 0.0, 0.0), EYE,
                         (cx - 10, cy - 8, cx + 10, cy + 8), TrackStatus.CONFIRMED, 20,
                         age_us + t_us, geo=geo))
    return out


def main(port: int, max_s: float, alerts: int, alert_every_s: float, alert_delay_s: float,
         rate_hz: float) -> None:
    cfg = MavlinkConfig(enabled=True, connection=f"udpout:127.0.0.1:{port}", system_id=1,
                        statustext_rate_hz=rate_hz, statustext_burst=10,
                        track_list_period_s=0.2, onboard_status_period_s=0.0)
    cam = MavlinkCamera(cfg, Sensor(346, 260, "davis346"))

    def hook(direction: str, d: dict[str, Any]) -> None:
        if direction == "in" and d.get("mavpackettype") == "COMMAND_LONG":
            emit({"event": "command", "command": d["command"],
                  "params": [d["param1"], d["param2"], d["param3"], d["param4"]]})

    cam.on_message = hook
    cam.start()
    emit({"event": "ready"})
    t0 = time.monotonic()
    next_alert = t0 + alert_delay_s
    n_sent, primary = 0, None
    while time.monotonic() - t0 < max_s:
        now = time.monotonic()
        t_us = int((now - t0) * 1e6)
        cam.update(tracks(t_us), t_us)
        if n_sent < alerts and now >= next_alert:
            n_sent += 1
            text = LONG_TEXT.format(n=n_sent) if n_sent % 2 else f"Intruder #{n_sent} new"
            created = time.time_ns()
            cam.alert(Alert(n_sent, t_us, AlertKind.INTRUDER_NEW, Severity.ALERT, text, 5))
            emit({"event": "alert", "alert_id": n_sent, "created_ns": created, "text": text})
            next_alert += alert_every_s
        p = cam.primary_track_id
        if p != primary:
            primary = p
            emit({"event": "primary", "track_id": p})
        time.sleep(0.05)
    cam.close()


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("--port", type=int, required=True, help="UDP port MAVProxy listens on")
    ap.add_argument("--max-s", type=float, default=30.0)
    ap.add_argument("--alerts", type=int, default=1)
    ap.add_argument("--alert-every-s", type=float, default=1.0)
    ap.add_argument("--alert-delay-s", type=float, default=1.0)
    ap.add_argument("--rate-hz", type=float, default=5.0, help="STATUSTEXT alerts per s")
    a = ap.parse_args()
    main(a.port, a.max_s, a.alerts, a.alert_every_s, a.alert_delay_s, a.rate_hz)
