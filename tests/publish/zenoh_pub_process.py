"""A payload stand-in for the cross-process zenoh tests: publishes every message kind in a
loop until killed (or ``--max-s`` passes). Prints ``READY`` once the session is up."""

from __future__ import annotations

import argparse
import json
import sys
import time

from payload.alerts import Alert, AlertKind, Severity
from payload.config.schema import FrameConfig, ZenohConfig
from payload.detection import Detection
from payload.events import EventBatch, Sensor, make_events
from payload.frames import EventFrameRenderer
from payload.publish.messages import Health
from payload.publish.zenoh_pub import ZenohPublisher
from payload.track import Track, TrackStatus

_COV = ((1.0, 0.0, 0.0, 0.0), (0.0, 1.0, 0.0, 0.0), (0.0, 0.0, 1.0, 0.0), (0.0, 0.0, 0.0, 1.0))


def main(port: int, vehicle: str, max_s: float, ros2: bool = False) -> None:
    cfg = ZenohConfig(listen=(f"tcp/127.0.0.1:{port}",), frame_max_hz=1000.0,
                      ros2_tracks=ros2, ros2_frames=ros2,
                      ros2_domain_id=7 if ros2 else 0)
    sensor = Sensor(64, 48, "test")
    # warm the kernels up first (as the payload does before arming): a signal that lands
    # inside numba's compile/cache-load callbacks is swallowed there
    EventFrameRenderer(FrameConfig(period_us=10_000), sensor).process(
        EventBatch(make_events([1], [1], [1], [1]), sensor, 0, 20_000))
    renderer = EventFrameRenderer(FrameConfig(period_us=10_000), sensor)
    pub = ZenohPublisher(cfg, vehicle)
    pub.set_status({"state": "running", "source": "test"})
    pub.set_config_json(json.dumps({"run": {"vehicle": vehicle}, "zenoh": {"lease_ms": 10000}}))
    print("READY", flush=True)
    t_us, k = 0, 0
    t_stop = time.monotonic() + max_s
    try:
        while time.monotonic() < t_stop:
            tr = Track(7, t_us, (10.0, 10.0, 1.0, 0.0), _COV, (5.0, 5.0, 15.0, 15.0),
                       TrackStatus.CONFIRMED, 5, 1000, score=0.75)
            young = Track(8, t_us, (30.0, 20.0, 0.0, 0.0), _COV, (28.0, 18.0, 32.0, 22.0),
                          TrackStatus.TENTATIVE, 1, 0)
            det = Detection(t_us, (5.0, 5.0, 15.0, 15.0), (10.0, 10.0), 40, 3, 0.5, 1)
            pub.publish_tracks(t_us, [tr, young])
            pub.publish_detections(t_us, [det])
            pub.publish_alert(Alert(k + 1, t_us, AlertKind.INTRUDER_NEW, Severity.ALERT,
                                    "Intruder #7 confirmed", 7))
            pub.publish_health(Health(t_us, 1e6, 0.05, "open", "none"))
            ev = make_events([t_us + 100], [10], [10], [1])
            for f in renderer.process(EventBatch(ev, sensor, t_us, t_us + 20_000), [tr]):
                pub.publish_frame(f)
            t_us += 20_000
            k += 1
            time.sleep(0.05)
    finally:
        pub.close()


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("--port", type=int, required=True)
    ap.add_argument("--vehicle", default="tv")
    ap.add_argument("--max-s", type=float, default=30.0)
    ap.add_argument("--ros2", action="store_true", help="also the ROS 2 topics, domain 7")
    a = ap.parse_args()
    main(a.port, a.vehicle, a.max_s, a.ros2)
    sys.exit(0)
