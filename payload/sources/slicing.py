"""Re-cut a stream of batches by stream time, event count, or both (OpenEB's slicing modes).

The output batches tile stream time without gaps: each batch's ``t_begin_us`` equals the
previous ``t_end_us``. Side records (truth, telemetry, IMU) go to the batch whose interval holds
their timestamp.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from typing import Any

import numpy as np

from payload.config.schema import SliceMode
from payload.events import EVENT_DTYPE, EventBatch, Sensor, concat_events
from payload.imu import ImuArray, concat_imu, split_imu


class _Pending:
    """Accumulates input events and side records not yet emitted."""

    def __init__(self) -> None:
        self.parts: list[np.ndarray] = []
        self.n = 0
        self.truth: list[Any] = []
        self.telemetry: list[Any] = []
        self.imu: list[ImuArray] = []

    def add(self, batch: EventBatch) -> None:
        if len(batch):
            self.parts.append(batch.events)
            self.n += len(batch)
        self.truth.extend(batch.truth)
        self.telemetry.extend(batch.telemetry)
        if len(batch.imu):
            self.imu.append(batch.imu)

    def events(self) -> np.ndarray:
        if not self.parts:
            return np.empty(0, EVENT_DTYPE)
        if len(self.parts) > 1:
            self.parts = [concat_events(self.parts)]
        return self.parts[0]

    def take(self, sensor: Sensor, t0: int, t1: int, n_max: int | None) -> EventBatch:
        """Remove and return events with t < t1 (and at most ``n_max``), records with t < t1."""
        ev = self.events()
        k = int(np.searchsorted(ev["t"], t1, side="left"))
        if n_max is not None and k > n_max:
            k = n_max
        out, rest = ev[:k], ev[k:]
        self.parts = [rest] if len(rest) else []
        self.n = len(rest)
        truth = [r for r in self.truth if r.t_us < t1]
        self.truth = [r for r in self.truth if r.t_us >= t1]
        tel = [r for r in self.telemetry if r.t_us < t1]
        self.telemetry = [r for r in self.telemetry if r.t_us >= t1]
        imu, rest_imu = split_imu(concat_imu(self.imu), t1)
        self.imu = [rest_imu] if len(rest_imu) else []
        return EventBatch(out, sensor, t0, t1, tuple(truth), tuple(tel), imu)


def slice_batches(
    batches: Iterable[EventBatch],
    mode: SliceMode,
    span_us: int = 10_000,
    count: int = 100_000,
) -> Iterator[EventBatch]:
    """Yield batches of ``span_us`` stream time (TIME), ``count`` events (COUNT), or
    whichever limit is reached first (MIXED).

    A count-limited batch ends just after its ``count``-th event (``t_end_us = t + 1``) and
    so also holds any later events with that same timestamp: intervals never overlap, at the
    price of a batch exceeding ``count`` by the ties (rare: timestamps are µs).
    """
    if span_us <= 0:
        raise ValueError(f"span_us must be > 0, got {span_us}")
    if count <= 0:
        raise ValueError(f"count must be > 0, got {count}")
    use_time = mode in (SliceMode.TIME, SliceMode.MIXED)
    use_count = mode in (SliceMode.COUNT, SliceMode.MIXED)
    pending = _Pending()
    sensor: Sensor | None = None
    t_cursor = 0  # start of the next output batch
    t_avail = 0  # stream time up to which the input is complete

    def next_end() -> int | None:
        ends = []
        if use_time:
            ends.append(t_cursor + span_us)
        if use_count and pending.n >= count:
            ends.append(int(pending.events()["t"][count - 1]) + 1)
        if not ends:
            return None
        end = min(ends)
        return end if end <= t_avail else None

    for batch in batches:
        if sensor is None:
            sensor = batch.sensor
            t_cursor = batch.t_begin_us
        pending.add(batch)
        t_avail = max(t_avail, batch.t_end_us)
        while (t_end := next_end()) is not None:
            out = pending.take(sensor, t_cursor, t_end, None)
            t_cursor = t_end
            yield out
    if sensor is None:
        return
    # End of input: the last batch may be shorter than the span or count.
    while (t_end := next_end()) is not None:
        out = pending.take(sensor, t_cursor, t_end, None)
        t_cursor = t_end
        yield out
    if t_cursor < t_avail or pending.n or pending.truth or pending.telemetry:
        yield pending.take(sensor, t_cursor, max(t_avail, t_cursor), None)
