"""Batches with truth and telemetry for the recorder tests (deterministic per seed), a file
that fills up and one whose data cannot be made durable."""

from __future__ import annotations

import errno
import io
import os
from pathlib import Path

import numpy as np

from payload.events import EventBatch, Sensor, make_events
from payload.records import (
    RecordingInfo,
    TargetKind,
    TargetTruth,
    TelemetrySample,
    TruthSample,
)

SENSOR = Sensor(346, 260, "test")
INFO = RecordingInfo("test", "test", 346, 260, has_truth=True, extra={"seed": 7})


def truth_at(t_us: int, k: int) -> TruthSample:
    return TruthSample(t_us, (TargetTruth(k, TargetKind.PERSON, (1.5, 2.0, 11.25, 30.0),
                                          (3.0, -4.5, 0.0), (1.2, 0.1), k % 2 == 0),))


def telemetry_at(t_us: int) -> TelemetrySample:
    return TelemetrySample(t_us, 37.41, -6.0, 20.0 + t_us * 1e-9, (0.1, 0.2, 20.0),
                           (0.0, 0.5, 0.0), 0.01, -0.02, 1.5)


def make_batches(n_batches: int, events_per_batch: int, seed: int = 0,
                 span_us: int = 10_000) -> list[EventBatch]:
    """Gap-free batches of random events, each with one truth and one telemetry sample."""
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n_batches):
        a = i * span_us
        n = int(rng.integers(0, events_per_batch + 1))
        t = np.sort(rng.integers(a, a + span_us, n))
        ev = make_events(t, rng.integers(0, 346, n), rng.integers(0, 260, n),
                         rng.integers(0, 2, n))
        out.append(EventBatch(ev, SENSOR, a, a + span_us, (truth_at(a + 5, i),),
                              (telemetry_at(a + 7),)))
    return out


def same_batch(a: EventBatch, b: EventBatch) -> bool:
    return (np.array_equal(a.events, b.events) and a.t_begin_us == b.t_begin_us
            and a.t_end_us == b.t_end_us and tuple(a.truth) == tuple(b.truth)
            and tuple(a.telemetry) == tuple(b.telemetry))


class FullDisk(io.FileIO):
    """A real file that fails with ENOSPC once ``limit`` bytes have been written."""

    def __init__(self, path: Path, limit: int) -> None:
        super().__init__(path, "wb")
        self.limit = limit

    def write(self, b: bytes) -> int:  # type: ignore[override]
        if self.tell() + len(b) > self.limit:
            raise OSError(errno.ENOSPC, "No space left on device")
        return super().write(b)


class SyncFails(io.FileIO):
    """A real file that takes every write but, once ``after`` bytes are written, cannot be
    synced, as a failing card answers fdatasync with EIO: the recorder's sync then reaches
    the kernel with a pipe's descriptor, which it refuses (EINVAL)."""

    def __init__(self, path: Path, after: int) -> None:
        super().__init__(path, "wb")
        self.after = after
        self._pipe = os.pipe()

    def fileno(self) -> int:
        return self._pipe[1] if self.tell() >= self.after else super().fileno()

    def close(self) -> None:
        if not self.closed:
            for fd in self._pipe:
                os.close(fd)
        super().close()
