"""A small autopilot stand-in (no SITL runs here): heartbeat, position, attitude and time.

It speaks as a quadrotor autopilot (system 1, component 1 by default): HEARTBEAT and
SYSTEM_TIME (its GPS time) at 1 Hz, GLOBAL_POSITION_INT and ATTITUDE at their own rates, replaying a list of
:class:`TelemetrySample` (the simulator's telemetry, looped) or holding a fixed pose.
``alt_m`` of a sample is sent as ``relative_alt`` (height above home) and
``alt_m + home_amsl_m`` as ``alt``.

    python -m payload.publish.mavlink.autopilot --connect udpout:127.0.0.1:14550
"""

from __future__ import annotations

import argparse
import bisect
import json
import math
import sys
import threading
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from payload.publish.mavlink._mav import mavlink, open_connection
from payload.records import TelemetrySample


def fixed_pose(lat_deg: float, lon_deg: float, alt_m: float, yaw_rad: float = 0.0
               ) -> TelemetrySample:
    """A hovering vehicle: no velocity, level."""
    return TelemetrySample(0, lat_deg, lon_deg, alt_m, (0.0, 0.0, alt_m), (0.0, 0.0, 0.0),
                           0.0, 0.0, yaw_rad)


def global_position_int(s: TelemetrySample, time_boot_ms: int, home_amsl_m: float) -> Any:
    ve, vn, vu = s.velocity_enu_mps
    hdg = round(math.degrees(s.yaw_rad) % 360 * 100) % 36000
    return mavlink.MAVLink_global_position_int_message(
        time_boot_ms & 0xFFFFFFFF, round(s.lat_deg * 1e7), round(s.lon_deg * 1e7),
        round((s.alt_m + home_amsl_m) * 1000), round(s.alt_m * 1000),
        round(vn * 100), round(ve * 100), round(-vu * 100), hdg)


def attitude(s: TelemetrySample, time_boot_ms: int) -> Any:
    yaw = math.atan2(math.sin(s.yaw_rad), math.cos(s.yaw_rad))  # MAVLink: -pi..pi
    return mavlink.MAVLink_attitude_message(time_boot_ms & 0xFFFFFFFF, s.roll_rad, s.pitch_rad,
                                            yaw, 0.0, 0.0, 0.0)


class AutopilotStandIn:
    """Sends the telemetry of ``samples`` (replayed at wall speed, looped) on a link.

    :param connection: pymavlink connection string.
    :param samples: telemetry to replay; one sample = a fixed pose.
    :param position_hz: GLOBAL_POSITION_INT rate.
    :param attitude_hz: ATTITUDE rate.
    :param signing_key: 32-byte MAVLink 2 key to sign with, or None.
    :param gps_clock_offset_s: its GPS time minus this host's clock, in the SYSTEM_TIME it
        sends at 1 Hz (a companion computer whose clock is off shows as a non-zero offset);
        None sends ``time_unix_usec = 0``, an autopilot without a GPS time yet.
    """

    def __init__(self, connection: str, samples: Sequence[TelemetrySample],
                 position_hz: float = 10.0, attitude_hz: float = 25.0,
                 system_id: int = 1, component_id: int = 1, home_amsl_m: float = 0.0,
                 signing_key: bytes | None = None,
                 gps_clock_offset_s: float | None = 0.0) -> None:
        if not samples:
            raise ValueError("autopilot stand-in needs at least one telemetry sample")
        if position_hz <= 0 or attitude_hz <= 0:
            raise ValueError("position_hz and attitude_hz must be > 0")
        self.samples = sorted(samples, key=lambda s: s.t_us)
        self._times = [s.t_us - self.samples[0].t_us for s in self.samples]
        self._span_us = max(self._times[-1], 1)
        self.position_hz = position_hz
        self.attitude_hz = attitude_hz
        self.home_amsl_m = home_amsl_m
        self.conn = open_connection(connection, system_id, component_id, key="--connect")
        if signing_key is not None:
            self.conn.setup_signing(signing_key, sign_outgoing=True)
        self.gps_clock_offset_s = gps_clock_offset_s
        self.sent = {"HEARTBEAT": 0, "GLOBAL_POSITION_INT": 0, "ATTITUDE": 0,
                     "SYSTEM_TIME": 0}
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def sample_at(self, elapsed_us: int) -> TelemetrySample:
        """The replayed sample at ``elapsed_us`` since start (last one at or before it)."""
        i = bisect.bisect_right(self._times, elapsed_us % (self._span_us + 1)) - 1
        return self.samples[max(i, 0)]

    def run(self, duration_s: float = math.inf) -> None:
        t0 = time.monotonic()
        nxt = {"hb": t0, "pos": t0, "att": t0, "time": t0}
        periods = {"hb": 1.0, "pos": 1.0 / self.position_hz, "att": 1.0 / self.attitude_hz,
                   "time": 1.0}
        while not self._stop.is_set():
            now = time.monotonic()
            if now - t0 >= duration_s:
                break
            boot_ms = int((now - t0) * 1000)
            s = self.sample_at(int((now - t0) * 1e6))
            for name, due in nxt.items():
                if now < due:
                    continue
                nxt[name] = max(due + periods[name], now)
                if name == "hb":
                    msg = mavlink.MAVLink_heartbeat_message(
                        mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_GENERIC,
                        mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 0,
                        mavlink.MAV_STATE_ACTIVE, 3)
                elif name == "pos":
                    msg = global_position_int(s, boot_ms, self.home_amsl_m)
                elif name == "time":
                    off = self.gps_clock_offset_s
                    unix_us = 0 if off is None else int((time.time() + off) * 1e6)
                    msg = mavlink.MAVLink_system_time_message(unix_us, boot_ms)
                else:
                    msg = attitude(s, boot_ms)
                self.conn.mav.send(msg)
                self.sent[msg.get_type()] += 1
            while self.conn.recv_msg() is not None:
                pass  # drain (the camera's heartbeats); nothing to answer
            time.sleep(max(0.0, min(nxt.values()) - time.monotonic()))

    def start(self) -> None:
        self._thread = threading.Thread(target=self.run, name="autopilot", daemon=True)
        self._thread.start()

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(2.0)
        self.conn.close()


def load_telemetry(path: str) -> list[TelemetrySample]:
    """TelemetrySample JSON: a list, or one object per line."""
    text = Path(path).read_text()
    if text.lstrip().startswith("["):
        rows = json.loads(text)
    else:
        rows = [json.loads(line) for line in text.splitlines() if line.strip()]
    return [TelemetrySample.from_json(r) for r in rows]


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--connect", default="udpout:127.0.0.1:14550", help="pymavlink connection")
    p.add_argument("--telemetry", default="", help="TelemetrySample JSON/JSONL to replay")
    p.add_argument("--lat", type=float, default=37.4109, help="fixed pose latitude (deg)")
    p.add_argument("--lon", type=float, default=-6.0016, help="fixed pose longitude (deg)")
    p.add_argument("--alt", type=float, default=20.0, help="height above home (m)")
    p.add_argument("--yaw-deg", type=float, default=0.0, help="heading (deg from North)")
    p.add_argument("--home-amsl", type=float, default=0.0, help="home altitude AMSL (m)")
    p.add_argument("--position-hz", type=float, default=10.0)
    p.add_argument("--attitude-hz", type=float, default=25.0)
    p.add_argument("--system-id", type=int, default=1)
    p.add_argument("--gps-clock-offset-s", type=float, default=0.0,
                   help="SYSTEM_TIME's GPS time minus this host's clock (s)")
    p.add_argument("--duration", type=float, default=math.inf, help="seconds; default forever")
    return p.parse_args(argv)


def main(args: argparse.Namespace) -> int:
    samples = (load_telemetry(args.telemetry) if args.telemetry else
               [fixed_pose(args.lat, args.lon, args.alt, math.radians(args.yaw_deg))])
    ap = AutopilotStandIn(args.connect, samples, args.position_hz, args.attitude_hz,
                          system_id=args.system_id, home_amsl_m=args.home_amsl,
                          gps_clock_offset_s=args.gps_clock_offset_s)
    try:
        ap.run(args.duration)
    except KeyboardInterrupt:
        pass
    finally:
        ap.conn.close()
    print(json.dumps({"sent": ap.sent}))
    return 0


if __name__ == "__main__":
    sys.exit(main(parse_args()))
