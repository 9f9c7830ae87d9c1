"""The live camera's IMU: dv-processing's samples in SI units, and the queue that puts them
on the stream clock and hands each batch those before its end (see the
:mod:`payload.sources.camera` docstring)."""

from __future__ import annotations

from typing import Any

import numpy as np

from payload.imu import (
    NO_IMU,
    ImuArray,
    concat_imu,
    make_imu_g_dps,
    sort_imu,
    split_imu,
)

# A device may also have ``read_imu() -> ImuArray | None``: the IMU samples (``IMU_DTYPE``,
# device time) read since the last call, or None. ``CameraSource`` uses it when it is there.
IMU_MAX_BATCHES_PER_READ = 64  # getNextImuBatch() calls per read_imu(): bounded, never spins
IMU_MAX_PENDING = 1 << 16  # samples held for the next batch (~1 min at 1 kHz without events)


def dv_imu_samples(imus: Any) -> ImuArray:
    """dv-processing IMU samples (``dv.IMU``: timestamp µs, temperature °C, accelerometer g,
    gyroscope °/s) as ``IMU_DTYPE`` in SI units, time-sorted."""
    n = len(imus)
    if n == 0:
        return NO_IMU
    t = np.empty(n, np.int64)
    v = np.empty((n, 7), np.float64)
    for i, m in enumerate(imus):
        t[i] = m.timestamp
        v[i] = (m.accelerometerX, m.accelerometerY, m.accelerometerZ, m.gyroscopeX,
                m.gyroscopeY, m.gyroscopeZ, m.temperature)
    return make_imu_g_dps(t, v[:, 0:3], v[:, 3:6], v[:, 6])


class ImuQueue:
    """Samples waiting for the batch that covers their time; ``counters``: ``imu_samples``
    delivered, ``imu_dropped`` (ahead of the stream by more than a clock step, older than one
    delivered, or beyond ``IMU_MAX_PENDING`` waiting)."""

    def __init__(self) -> None:
        self._pending: list[ImuArray] = []
        self._last_t: int | None = None  # time of the last delivered sample
        self.counters: dict[str, int] = {"imu_samples": 0, "imu_dropped": 0}

    def put(self, imu: ImuArray, offset_us: int, horizon_us: int | None) -> None:
        """Device-time samples, shifted by ``offset_us`` onto the stream clock; those after
        ``horizon_us`` (None: no bound yet) are dropped."""
        if offset_us:
            imu = imu.copy()
            imu["t"] += offset_us
        if horizon_us is not None:
            ok = imu["t"] <= horizon_us
            if not ok.all():
                self.counters["imu_dropped"] += int(len(imu) - ok.sum())
                imu = imu[ok]
        self._pending.append(imu)
        n = sum(len(p) for p in self._pending)
        if n > IMU_MAX_PENDING:  # no batch for a long while: keep the newest
            merged = sort_imu(concat_imu(self._pending))
            self.counters["imu_dropped"] += n - IMU_MAX_PENDING
            self._pending = [merged[n - IMU_MAX_PENDING:]]

    def take(self, t_end_us: int) -> ImuArray:
        """The held samples before ``t_end_us`` (sorted; none older than one delivered)."""
        if not self._pending:
            return NO_IMU
        imu, rest = split_imu(sort_imu(concat_imu(self._pending)), t_end_us)
        self._pending = [rest] if len(rest) else []
        if len(imu) and self._last_t is not None and int(imu["t"][0]) < self._last_t:
            keep = imu["t"] >= self._last_t
            self.counters["imu_dropped"] += int(len(imu) - keep.sum())
            imu = imu[keep]
        if not len(imu):
            return NO_IMU
        self._last_t = int(imu["t"][-1])
        self.counters["imu_samples"] += len(imu)
        return imu
