"""The demo's ground side: what a ground station hears from the payload on loopback.

A zenoh peer (subscribes ``<prefix>/<vehicle>/payload/**`` and the liveliness token) and a
MAVLink ground station (pymavlink ``udpin`` on the GCS port: sends GCS heartbeats, asks for
CAMERA_INFORMATION) run until SIGTERM/SIGINT or ``--duration``, then print a short report:
messages per zenoh key, MAVLink messages per type from the camera, alert texts.

    python scripts/demo_ground.py --zenoh tcp/127.0.0.1:7447 --mavlink udpin:127.0.0.1:14550

Prints ``READY`` once both links are open; a port already in use is a one-line error (exit 2).
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import sys
import threading
import time
from collections import Counter
from typing import Any

os.environ["MAVLINK20"] = "1"  # before pymavlink is imported: messages 275/276 need v2

import zenoh
from pymavlink import mavutil

from gcs_plugin.ground.app import ground_config


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--zenoh", default="tcp/127.0.0.1:7447", help="payload's zenoh endpoint")
    p.add_argument("--mavlink", default="udpin:127.0.0.1:14550", help="GCS MAVLink endpoint")
    p.add_argument("--prefix", default="uas")
    p.add_argument("--vehicle", default="uas1")
    p.add_argument("--duration", type=float, default=600.0, help="seconds at most")
    return p.parse_args(argv)


class Ground:
    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.zenoh: Counter[str] = Counter()
        self.mav: Counter[str] = Counter()
        self.alerts: list[str] = []
        self.statustext: list[str] = []
        self.alive: list[str] = []
        self.confirmed: set[int] = set()
        self.camera: dict[str, Any] = {}
        self.primary_seen = 0

    def on_sample(self, s: zenoh.Sample) -> None:
        kind = str(s.key_expr).rsplit("/", 1)[-1]
        try:
            msg = json.loads(s.payload.to_bytes())
        except ValueError:
            msg = {}
        with self.lock:
            self.zenoh[kind] += 1
            if kind == "alerts":
                self.alerts.append(str(msg.get("alert", {}).get("text", "?")))
            elif kind == "tracks":
                self.confirmed.update(t["track_id"] for t in msg.get("tracks", ())
                                      if t.get("status") == "confirmed")

    def on_alive(self, s: zenoh.Sample) -> None:
        with self.lock:
            self.alive.append("up" if s.kind == zenoh.SampleKind.PUT else "gone")

    def report(self) -> str:
        with self.lock:
            lines = ["ground station (scripts/demo_ground.py) heard on loopback:",
                     f"  zenoh     {dict(self.zenoh)}; liveliness {' -> '.join(self.alive)}",
                     f"            confirmed tracks {sorted(self.confirmed)[:12]}",
                     f"  mavlink   from the camera: {dict(self.mav)}"]
            if self.camera:
                lines.append(f"            CAMERA_INFORMATION {self.camera}")
            lines.append(f"            tracking status with an active track: "
                         f"{self.primary_seen}")
            for t in self.statustext[:6]:
                lines.append(f"  STATUSTEXT {t}")
            for t in self.alerts[:6]:
                lines.append(f"  zenoh alert {t}")
        return "\n".join(lines)


def main(args: argparse.Namespace) -> int:
    g = Ground()
    try:
        mav = mavutil.mavlink_connection(args.mavlink, source_system=255, source_component=190)
    except OSError as exc:
        print(f"demo_ground: cannot open MAVLink {args.mavlink}: {exc}", file=sys.stderr)
        return 2
    conf = ground_config([args.zenoh])  # the ground app's session: fast connect retries
    stop = threading.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: stop.set())
    base = f"{args.prefix}/{args.vehicle}/payload"
    with zenoh.open(conf) as session:
        session.declare_subscriber(f"{base}/**", g.on_sample)
        session.liveliness().declare_subscriber(f"{base}/alive", g.on_alive, history=True)
        print("READY", flush=True)
        t_end = time.monotonic() + args.duration
        next_hb = 0.0
        asked = False
        while not stop.is_set() and time.monotonic() < t_end:
            msg = mav.recv_match(blocking=True, timeout=0.1)
            now = time.monotonic()
            if now >= next_hb and mav.target_system:
                mav.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS,
                                       mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
                next_hb = now + 1.0
            if msg is None or msg.get_srcComponent() != 100:
                continue
            mtype = msg.get_type()
            with g.lock:
                g.mav[mtype] += 1
            if not asked:  # ask the camera what it is, as a GCS does on discovery
                mav.target_system = msg.get_srcSystem()
                mav.mav.command_long_send(msg.get_srcSystem(), 100,
                                          mavutil.mavlink.MAV_CMD_REQUEST_MESSAGE, 0,
                                          259, 0, 0, 0, 0, 0, 0)
                asked = True
            if mtype == "STATUSTEXT":
                with g.lock:
                    g.statustext.append(msg.text)
            elif mtype == "CAMERA_INFORMATION":
                g.camera = {"model": bytes(msg.model_name).rstrip(b"\0").decode(errors="replace"),
                            "resolution": f"{msg.resolution_h}x{msg.resolution_v}",
                            "flags": msg.flags}
            elif mtype == "CAMERA_TRACKING_IMAGE_STATUS" and msg.tracking_status == 1:
                g.primary_seen += 1
        time.sleep(0.5)  # the payload's token removal after its shutdown
    print(g.report(), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(parse_args()))
