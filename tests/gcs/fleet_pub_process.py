"""A payload stand-in for the ground-app tests: one ``ZenohPublisher`` with synthetic tracks.

Track 1 walks east along latitude ``LAT``; its longitude is chosen so that it crosses the
west edge of the test fence (lon ``FENCE_WEST``) exactly between track-list ``seq``
``enter_at - 1`` (outside) and ``enter_at`` (inside). Track 2 stands still outside. It
publishes the track list at 10 Hz (geolocated), health at 2 Hz, an event frame with the
track boxes, and the payload's own ``intruder_new`` alert for each track when first seen.
``--alerts N --alert-every-s S`` adds N more alerts (new track ids) for latency
measurement. stdout JSON lines: ``ready``, ``alert`` (``alert_id``, ``created_ns``).
"""

from __future__ import annotations

import argparse
import json
import sys
import time

from payload.alerts import Alert, AlertKind, Severity
from payload.config.schema import FrameConfig, ZenohConfig
from payload.events import EventBatch, Sensor, make_events
from payload.frames import EventFrameRenderer
from payload.publish.messages import Health
from payload.publish.zenoh_pub import ZenohPublisher
from payload.track import GeoFix, Track, TrackStatus

EYE = ((1.0, 0.0, 0.0, 0.0), (0.0, 1.0, 0.0, 0.0), (0.0, 0.0, 1.0, 0.0), (0.0, 0.0, 0.0, 1.0))
LAT = 47.0005
FENCE_WEST, FENCE_EAST = 8.0100, 8.0110
FENCE = [[47.0, FENCE_WEST], [47.0, FENCE_EAST], [47.001, FENCE_EAST], [47.001, FENCE_WEST]]
STEP_DEG = 1e-5


def lon_at(seq: int, enter_at: int) -> float:
    """Track 1's longitude in list ``seq``: half a step either side of the fence edge."""
    return FENCE_WEST + (seq - enter_at + 0.5) * STEP_DEG


def _track(tid: int, t_us: int, cx: float, lat: float, lon: float, age_us: int) -> Track:
    return Track(tid, t_us, (cx, 120.0, 5.0, 0.0), EYE, (cx - 12, 108.0, cx + 12, 132.0),
                 TrackStatus.CONFIRMED, 30, age_us, geo=GeoFix(lat, lon, 0.0, 2.0))


def emit(obj: dict) -> None:
    sys.stdout.write(json.dumps(obj) + "\n")
    sys.stdout.flush()


def main(port: int, vehicle: str, enter_at: int, max_s: float, alerts: int,
         alert_every_s: float, degraded_after_s: float, alert_delay_s: float = 1.0) -> None:
    # every list goes out (lists_max_hz = 0): the tests name lists by their seq, and a list
    # coalesced after a stall on a loaded machine would shift the seq the ground sees
    cfg = ZenohConfig(listen=(f"tcp/127.0.0.1:{port}",), frame_max_hz=1000.0, lease_ms=2000,
                      lists_max_hz=0.0)
    sensor = Sensor(346, 260, "davis346")
    fcfg = FrameConfig(period_us=100_000)
    EventFrameRenderer(fcfg, sensor).process(  # warm the kernels before SIGTERM can land
        EventBatch(make_events([1], [1], [1], [1]), sensor, 0, 200_000))
    renderer = EventFrameRenderer(fcfg, sensor)
    pub = ZenohPublisher(cfg, vehicle)
    emit({"event": "ready"})
    t0 = time.monotonic()
    seq, alert_id, extra = 0, 0, 0
    next_alert = t0 + alert_delay_s
    announced: set[int] = set()
    try:
        while time.monotonic() - t0 < max_s:
            t_us = seq * 100_000
            cx = min(40.0 + 4.0 * seq, 330.0)
            tracks = [_track(1, t_us, cx, LAT, lon_at(seq, enter_at), 500_000 + t_us),
                      _track(2, t_us, 60.0, LAT, FENCE_WEST - 0.0005, 900_000 + t_us)]
            for t in tracks:
                if t.track_id not in announced:
                    announced.add(t.track_id)
                    alert_id += 1
                    pub.publish_alert(Alert(alert_id, t_us, AlertKind.INTRUDER_NEW,
                                            Severity.ALERT,
                                            f"Intruder #{t.track_id} confirmed", t.track_id))
            pub.publish_tracks(t_us, tracks)
            if seq % 5 == 0:
                late = degraded_after_s > 0 and time.monotonic() - t0 > degraded_after_s
                # as a payload whose operator engaged keep-in-view (payload/sinks.py)
                kiv = {"engaged": True, "method": "reposition", "state": "reposition (right)"}
                pub.publish_health(Health(t_us, 2.5e6, 0.8 if late else 0.05, "open", "none",
                                          uptime_s=time.monotonic() - t0,
                                          extra={"keep_in_view": kiv}))
            xs = [int(cx) + d for d in range(-10, 11)]
            ev = make_events([t_us + 10 * i for i in range(len(xs))], xs, [120] * len(xs),
                             [1] * len(xs))
            for f in renderer.process(EventBatch(ev, sensor, t_us, t_us + 100_000), tracks):
                pub.publish_frame(f)
            now = time.monotonic()
            if extra < alerts and now >= next_alert:
                extra += 1
                alert_id += 1
                created = time.time_ns()
                pub.publish_alert(Alert(alert_id, t_us, AlertKind.INTRUDER_NEW, Severity.ALERT,
                                        f"Intruder #{100 + extra} confirmed", 100 + extra))
                emit({"event": "alert", "alert_id": alert_id, "created_ns": created,
                      "track_id": 100 + extra})
                next_alert += alert_every_s
            seq += 1
            time.sleep(max(0.0, t0 + seq * 0.1 - time.monotonic()))
    finally:
        pub.close()


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("--port", type=int, required=True)
    ap.add_argument("--vehicle", required=True)
    ap.add_argument("--enter-at", type=int, default=40, help="track-list seq entering the fence")
    ap.add_argument("--max-s", type=float, default=60.0)
    ap.add_argument("--alerts", type=int, default=0)
    ap.add_argument("--alert-every-s", type=float, default=0.2)
    ap.add_argument("--degraded-after-s", type=float, default=0.0,
                    help="report 80 %% discard after this many seconds (0: never)")
    ap.add_argument("--alert-delay-s", type=float, default=1.0, help="first extra alert after")
    a = ap.parse_args()
    main(a.port, a.vehicle, a.enter_at, a.max_s, a.alerts, a.alert_every_s,
         a.degraded_after_s, a.alert_delay_s)
