"""Vehicle telemetry from the autopilot: GLOBAL_POSITION_INT + ATTITUDE -> TelemetrySample.

``alt_m`` and ENU up are the height above home (``relative_alt``), the datum geolocation and
the simulator use; the AMSL offset (``alt - relative_alt``) is kept for ADS-B. ENU is a flat
local frame around an origin: the one the runner sets (the recording's origin), else the
first fix received.

GLOBAL_POSITION_INT has no validity flag: ArduPilot sends latitude and longitude 0 until its
EKF has an origin (and again when the position is lost), and some stacks send INT32_MAX for
"unknown". Such a position would become the ENU origin (Null Island, 5000 km from the
flight) and geolocate intruders there; it is counted (``no_fix_positions``) and stops the
samples until a real fix returns, so geolocation reports stale telemetry instead of a wrong
place. A non-finite ATTITUDE does the same (``invalid_attitudes``).
"""

from __future__ import annotations

import dataclasses
import math
import threading
from collections import deque
from typing import Any

from payload.geodesy import latlon_to_enu
from payload.records import TelemetrySample


class TelemetryAssembler:
    """Combines the latest position and attitude; thread-safe readers."""

    def __init__(self, history: int) -> None:
        self._lock = threading.Lock()
        self._history: deque[TelemetrySample] = deque(maxlen=history)
        self._att: tuple[float, float, float] | None = None
        self._pos: dict[str, Any] | None = None
        self._origin: tuple[float, float] | None = None
        self.amsl_offset_m = 0.0
        self.samples = 0
        self.no_fix_positions = 0
        self.invalid_attitudes = 0
        # (stream µs, monotonic µs) of the first stream-time reference: samples received
        # before it are stamped in monotonic µs and moved onto stream time by it. Without
        # this they kept their monotonic stamps (~1e10 µs), far after a replay's stream
        # time (~0), and the run loop, which takes samples newer than the last it took,
        # never took another: geolocation stalled for the rest of the run
        self._anchor: tuple[int, int] | None = None

    def anchor(self, stream_us: int, mono_us: int) -> None:
        """Set the stream-time reference once (later calls do nothing): every sample
        stamped before it moves from monotonic µs onto stream time."""
        with self._lock:
            if self._anchor is not None:
                return
            self._anchor = (stream_us, mono_us)
            self._history = deque(
                (dataclasses.replace(s, t_us=stream_us + s.t_us - mono_us)
                 for s in self._history), maxlen=self._history.maxlen)

    def set_origin(self, lat_deg: float, lon_deg: float) -> None:
        with self._lock:
            self._origin = (lat_deg, lon_deg)

    @property
    def has_fix(self) -> bool:
        """The last GLOBAL_POSITION_INT was a fix (not 0, 0 or out of range)."""
        return self._pos is not None

    def on_attitude(self, msg: Any, t_us: int, anchored: bool = True
                    ) -> TelemetrySample | None:
        att = (float(msg.roll), float(msg.pitch), float(msg.yaw))
        if not all(math.isfinite(a) for a in att):
            self.invalid_attitudes += 1
            self._att = None
            return None
        self._att = att
        return self._emit(t_us, anchored)

    def on_global_position(self, msg: Any, t_us: int, anchored: bool = True
                           ) -> TelemetrySample | None:
        if (msg.lat == 0 and msg.lon == 0) or abs(msg.lat) > 900_000_000 \
                or abs(msg.lon) > 1_800_000_000:
            self.no_fix_positions += 1
            self._pos = None
            return None
        self._pos = {"lat": msg.lat * 1e-7, "lon": msg.lon * 1e-7, "rel": msg.relative_alt * 1e-3,
                     "amsl": msg.alt * 1e-3, "vn": msg.vx * 1e-2, "ve": msg.vy * 1e-2,
                     "vd": msg.vz * 1e-2}
        return self._emit(t_us, anchored)

    def _emit(self, t_us: int, anchored: bool = True) -> TelemetrySample | None:
        """``anchored`` False: ``t_us`` is monotonic µs (no stream-time reference yet)."""
        if self._att is None or self._pos is None:
            return None
        p = self._pos
        with self._lock:
            if not anchored and self._anchor is not None:  # anchored meanwhile
                t_us = self._anchor[0] + t_us - self._anchor[1]
            if self._origin is None:
                self._origin = (p["lat"], p["lon"])
            east, north = latlon_to_enu(p["lat"], p["lon"], *self._origin)
            self.amsl_offset_m = p["amsl"] - p["rel"]
            s = TelemetrySample(
                t_us=t_us, lat_deg=p["lat"], lon_deg=p["lon"], alt_m=p["rel"],
                enu_m=(east, north, p["rel"]), velocity_enu_mps=(p["ve"], p["vn"], -p["vd"]),
                roll_rad=self._att[0], pitch_rad=self._att[1], yaw_rad=self._att[2])
            self._history.append(s)
            self.samples += 1
        return s

    def latest(self) -> TelemetrySample | None:
        with self._lock:
            return self._history[-1] if self._history else None

    def history(self) -> list[TelemetrySample]:
        with self._lock:
            return list(self._history)
