"""Vehicle pose at an arbitrary stream time, interpolated from the telemetry stream."""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from payload.records import TelemetrySample


@dataclass(frozen=True, slots=True)
class VehiclePose:
    """Interpolated vehicle state: WGS84 position, height above ground, MAVLink attitude."""

    t_us: int
    lat_deg: float
    lon_deg: float
    alt_m: float
    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    gap_us: int  # how far t_us lies outside the sampled span (0 when interpolated)


class TelemetryHistory:
    """Bounded, time-ordered telemetry buffer with linear interpolation.

    Position and roll/pitch interpolate linearly; yaw interpolates along the short way round
    (unwrapped). Outside the sampled span the nearest sample is held (attitude extrapolation
    amplifies vibration) and ``gap_us`` says how far it was held.

    :param max_samples: samples kept (default 3000: 60 s of a 50 Hz stream).
    """

    def __init__(self, samples: Iterable[TelemetrySample] = (), max_samples: int = 3000) -> None:
        if max_samples < 1:
            raise ValueError(f"max_samples must be >= 1, got {max_samples}")
        self._buf: deque[TelemetrySample] = deque(maxlen=max_samples)
        self._arrays: np.ndarray | None = None
        self.out_of_order = 0  # samples dropped because they went back in time
        self.extend(samples)

    def __len__(self) -> int:
        return len(self._buf)

    def extend(self, samples: Iterable[TelemetrySample]) -> None:
        for s in samples:
            if self._buf and s.t_us <= self._buf[-1].t_us:
                self.out_of_order += 1
                continue
            self._buf.append(s)
            self._arrays = None

    def _table(self) -> np.ndarray:
        if self._arrays is None:
            a = np.array([(s.t_us, s.lat_deg, s.lon_deg, s.alt_m, s.roll_rad, s.pitch_rad,
                           s.yaw_rad) for s in self._buf], dtype=np.float64).reshape(-1, 7)
            a[:, 6] = np.unwrap(a[:, 6])
            self._arrays = a
        return self._arrays

    def pose_at(self, t_us: int) -> VehiclePose | None:
        """Pose at ``t_us`` (µs), or ``None`` when there is no telemetry at all."""
        if not self._buf:
            return None
        a = self._table()
        t = a[:, 0]
        gap = int(max(t[0] - t_us, t_us - t[-1], 0))
        v = [float(np.interp(t_us, t, a[:, k])) for k in range(1, 7)]
        yaw = math.remainder(v[5], 2 * math.pi)
        return VehiclePose(int(t_us), v[0], v[1], v[2], v[3], v[4], yaw, gap)
