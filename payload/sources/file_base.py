"""Shared machinery for file sources: chunks of decoded events -> contiguous batches.

A reader subclasses :class:`FileSource` and implements ``_chunks()``, a generator of
``EVENT_DTYPE`` arrays in file order. This base turns them into batches that tile stream time
without gaps, attaches a ground-truth sidecar when one exists, and guarantees that when the
reader raises :class:`~payload.errors.CorruptFileError` every event decoded before the damage
has already been yielded. Stream time is checked on the way (:mod:`payload.sources._time_order`):
jitter is sorted, a timestamp reset or a jump ahead beyond ``max_gap_us`` is reported as damage
at that event. Readers of formats that carry the camera's IMU append the decoded samples to
``_imu_parts`` from ``_chunks()``; each batch takes those before its end (``info.extra``:
``imu_samples`` attached, ``imu_after_last_event`` dropped past the last event); a sidecar's
truth and telemetry past the last event are dropped and counted alike (``snapshot()``).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from payload.errors import CorruptFileError
from payload.events import EventArray, EventBatch, Sensor, concat_events
from payload.imu import NO_IMU, ImuArray, concat_imu, sort_imu, split_imu
from payload.records import RecordingInfo
from payload.sources._time_order import (
    DEFAULT_MAX_GAP_US,
    MAX_DISORDER_US,
    TimeOrder,
    max_step_back_us,
)
from payload.sources.base import SourceBase
from payload.sources.sidecar import (
    IMU_AFTER_LAST_EVENT,
    IMU_SAMPLES,
    attach_side_records,
    read_sidecar,
    sidecar_path,
)


class FileSource(SourceBase, ABC):
    """Base of every file reader. Subclasses set ``_sensor`` and ``_info`` in ``__init__``."""

    format_name = "file"
    max_gap_us: int = DEFAULT_MAX_GAP_US
    """Largest forward jump (µs) between consecutive events read as one stream (0 = no
    limit); :func:`payload.sources.factory.open_source` sets it from ``source.max_gap_s``."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self._order: TimeOrder | None = None  # the stream-time check of the current read
        self._sensor: Sensor
        self._info: RecordingInfo
        self._truth: list = []
        self._telemetry: list = []
        self._imu_parts: list[ImuArray] = []
        """IMU samples a reader decoded in ``_chunks()`` and not yet attached to a batch:
        readers of formats that carry the camera's IMU append arrays here as they decode
        them; each batch takes those before its end."""
        self._imu_samples = 0
        self._side_dropped: dict[str, int] = {}
        """Sidecar samples past the stream's end, once a read reached it
        (:func:`~payload.sources.sidecar.attach_side_records`)."""

    def _load_sidecar(self) -> None:
        """Call at the end of a subclass ``__init__``: merges truth and the recording info."""
        sc = sidecar_path(self.path)
        if sc.exists():
            info, self._truth, self._telemetry = read_sidecar(sc)
            self._info = RecordingInfo(
                source_kind=self._info.source_kind,
                sensor_name=self._info.sensor_name,
                width_px=self._info.width_px,
                height_px=self._info.height_px,
                lighting=info.lighting,
                motion=info.motion,
                has_truth=bool(self._truth),
                camera=info.camera,
                origin_lat_deg=info.origin_lat_deg,
                origin_lon_deg=info.origin_lon_deg,
                extra={**info.extra, **self._info.extra},
            )

    def snapshot(self) -> dict[str, Any] | None:
        """``late_events_clamped``: jittered events of a later chunk moved up to the
        stream's time (none dropped); with an IMU, ``imu_samples`` attached so far and, once
        the read ended, the samples dropped after the last event (IMU, and a sidecar's
        truth and telemetry)."""
        late = self._order.late_events_clamped if self._order is not None else 0
        gauges: dict[str, Any] = {"late_events_clamped": late}
        dropped: dict[str, int] = {}
        if self._imu_samples:
            gauges["imu_samples"] = self._imu_samples
        if after := self._info.extra.get(IMU_AFTER_LAST_EVENT, 0):
            dropped[IMU_AFTER_LAST_EVENT] = int(after)
        dropped.update(self._side_dropped)
        return {"stage": "source", "dropped": dropped, "gauges": gauges}

    @abstractmethod
    def _chunks(self) -> Iterator[EventArray]:
        ...

    def _take_imu(self, t_end_us: int) -> ImuArray:
        """The pending IMU samples before ``t_end_us`` (time-sorted), removed from pending."""
        if not self._imu_parts:
            return NO_IMU
        imu, rest = split_imu(sort_imu(concat_imu(self._imu_parts)), t_end_us)
        self._imu_parts = [rest] if len(rest) else []
        self._imu_samples += len(imu)
        return imu

    def _batch(self, events: EventArray, t_begin_us: int, t_end_us: int) -> EventBatch:
        return EventBatch(events, self._sensor, t_begin_us, t_end_us,
                          imu=self._take_imu(t_end_us))

    def _finish_imu(self) -> None:
        """Count what the read attached, and the samples after the last event (they
        describe time the event stream never reached: dropped, counted)."""
        late = sum(len(p) for p in self._imu_parts)
        self._imu_parts = []
        if self._imu_samples or late:
            self._info.extra[IMU_SAMPLES] = self._imu_samples
        if late:
            self._info.extra[IMU_AFTER_LAST_EVENT] = late

    def _batches(self) -> Iterator[EventBatch]:
        try:
            yield from self._event_batches()
        finally:
            self._finish_imu()

    def _event_batches(self) -> Iterator[EventBatch]:
        prev: EventArray | None = None
        t_begin = 0
        self._imu_parts, self._imu_samples = [], 0
        # a new read: the last read's counts describe that read, not this one
        for key in (IMU_SAMPLES, IMU_AFTER_LAST_EVENT):
            self._info.extra.pop(key, None)
        order = self._order = TimeOrder(str(self.path), self.max_gap_us)
        chunks = self._chunks()
        while True:
            try:
                chunk = next(chunks)
            except StopIteration:
                break
            except CorruptFileError:
                # Deliver what was decoded before the damage, then report it.
                if prev is not None:
                    yield self._batch(prev, t_begin, int(prev["t"][-1]) + 1)
                raise
            if len(chunk) == 0:
                continue
            chunk, damage = order.check(chunk)
            if prev is not None and len(chunk) and chunk["t"][0] <= prev["t"][-1]:
                # events at the previous chunk's last time (a tie across the boundary, or
                # late ones moved up to it) belong to its batch: the next batch starts after
                k = int(np.searchsorted(chunk["t"], prev["t"][-1], side="right"))
                prev, chunk = concat_events([prev, chunk[:k]]), chunk[k:]
            if len(chunk):
                if prev is not None:
                    t_end = max(int(chunk["t"][0]), int(prev["t"][-1]) + 1)
                    yield self._batch(prev, t_begin, t_end)
                    t_begin = t_end
                else:
                    t_begin = int(chunk["t"][0])
                prev = chunk
            if damage is not None:
                if prev is not None:
                    yield self._batch(prev, t_begin, int(prev["t"][-1]) + 1)
                raise damage
        if prev is not None:
            yield self._batch(prev, t_begin, int(prev["t"][-1]) + 1)

    def __iter__(self) -> Iterator[EventBatch]:
        if self._truth or self._telemetry:
            return attach_side_records(self._batches(), self._truth, self._telemetry,
                                       self._side_dropped)
        return self._batches()


def sort_if_needed(ev: EventArray) -> EventArray:
    """Stable-sort by time when a decoder's output jitters (some cameras do). A chunk that
    goes back by more than ``MAX_DISORDER_US`` holds a timestamp reset: it is returned as
    it is, and :class:`FileSource` reports the reset at its event instead of sorting two
    time bases into one."""
    t = ev["t"]
    if len(t) > 1 and np.any(t[1:] < t[:-1]) and max_step_back_us(t) <= MAX_DISORDER_US:
        return ev[np.argsort(t, kind="stable")]
    return ev
