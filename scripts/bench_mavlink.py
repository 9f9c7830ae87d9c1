"""MAVLink camera component figures on loopback UDP: achieved status rates, update()/alert()
to send latency (p50/p99), and the cost of update() in the processing loop.

    .venv/bin/python scripts/bench_mavlink.py
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from collections.abc import Sequence
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from payload.alerts import Alert, AlertKind, Severity
from payload.config.schema import MavlinkConfig
from payload.events import Sensor
from payload.publish.mavlink import MavlinkCamera
from payload.publish.mavlink._mav import mavutil
from tests.publish.mavlink_helpers import free_udp_port, track


def _pct(v: list[float], q: float) -> float:
    return sorted(v)[min(len(v) - 1, int(q * len(v)))] if v else float("nan")


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    return ap.parse_args(argv)


def main(argv: Sequence[str] | None = None) -> int:
    parse_args(argv)
    port = free_udp_port()
    cam = MavlinkCamera(MavlinkConfig(enabled=True, connection=f"udpout:127.0.0.1:{port}",
                                      system_id=1), Sensor(346, 260, "DAVIS346"))
    peer = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}")
    cam.start()
    peer.recv_match(type="HEARTBEAT", blocking=True, timeout=3)  # learn the camera's address
    tracks = [track(i, 20.0 + 30 * i, 100.0, age_us=1000 * i) for i in range(1, 9)]
    print(f"{'requested Hz':>12} {'received Hz':>12} {'update->send p50 ms':>20} {'p99 ms':>8}")
    for hz in (10, 20, 50):
        peer.mav.command_long_send(1, 100, 511, 0, 275, 1e6 / hz, 0, 0, 0, 0, 0)
        time.sleep(0.3)
        while peer.recv_match(blocking=False):
            pass  # what arrived while the new interval settled
        n0 = len(cam.send_latencies_s())
        got, t_end = 0, time.monotonic() + 2.0
        costs = []
        while time.monotonic() < t_end:
            t = time.perf_counter_ns()
            cam.update(tracks, 0)  # at the pipeline's package rate (~500 Hz)
            costs.append(time.perf_counter_ns() - t)
            while peer.recv_match(type="CAMERA_TRACKING_IMAGE_STATUS", blocking=False):
                got += 1
            time.sleep(0.002)
        lat = [x * 1e3 for x in cam.send_latencies_s()[n0:]]
        print(f"{hz:>12} {got / 2.0:>12.1f} {_pct(lat, 0.5):>20.2f} {_pct(lat, 0.99):>8.2f}")
    print(f"update() cost in the loop: median {statistics.median(costs) / 1e3:.1f} µs, "
          f"p99 {_pct(costs, 0.99) / 1e3:.1f} µs (8 tracks)")
    lat_alert = []
    for i in range(5):
        n0 = len(cam.send_latencies_s())
        cam.alert(Alert(i, 0, AlertKind.INTRUDER_NEW, Severity.ALERT, "x" * 120))
        time.sleep(0.05)
        lat_alert += [x * 1e3 for x in cam.send_latencies_s()[n0:]]
    print(f"alert()->first STATUSTEXT chunk: p50 {_pct(lat_alert, 0.5):.2f} ms, "
          f"max {max(lat_alert):.2f} ms ({len(lat_alert)} alerts)")
    cam.close()
    peer.close()
    print(cam.snapshot())
    return 0


if __name__ == "__main__":
    sys.exit(main())
