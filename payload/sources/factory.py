"""Open the source a config asks for, and window it by time and count."""

from __future__ import annotations

from collections.abc import Iterable, Iterator

import numpy as np

from payload.config.schema import PayloadConfig, SourceKind
from payload.events import EventBatch
from payload.imu import in_interval
from payload.sources.base import Source

_BEFORE_ANY_US = -(2**63)  # int64 min: a bound no timestamp lies below


def open_source(cfg: PayloadConfig) -> Source:
    """The simulator, a file (any registered format) or the live camera."""
    if cfg.source.kind is SourceKind.SIM:
        if cfg.source.sim_process:
            from payload.sources.sim.process import SimProcessSource

            return SimProcessSource(cfg.sim)
        from payload.sources.sim import SimSource

        return SimSource(cfg.sim)
    if cfg.source.kind is SourceKind.FILE:
        from payload.sources.file_base import FileSource
        from payload.sources.registry import open_file

        src = open_file(cfg.source.path)
        if isinstance(src, FileSource):
            src.max_gap_us = int(cfg.source.max_gap_s * 1e6)
        return src
    from payload.sources.camera import CameraSource  # optional hardware path

    return CameraSource(cfg.camera)  # type: ignore[attr-defined]


def window(
    batches: Iterable[EventBatch],
    start_us: int = 0,
    duration_us: int = 0,
    max_events: int = 0,
) -> Iterator[EventBatch]:
    """Keep the part of the stream from ``start_us`` after its first timestamp, for at most
    ``duration_us`` of stream time and ``max_events`` events (0 = no limit).

    A count cut ends the stream after the timestamp of the ``max_events``-th event, and keeps
    every event of that timestamp: the last batch ends there (``t + 1``, exclusive) and, like
    every batch, holds all the events of its interval. The window then holds more than
    ``max_events`` events by those that share the last one's microsecond (a tie; none are
    dropped inside the window). The side records (truth, telemetry, IMU) of a batch cut at
    either end are those inside its cut interval; a first batch's records from before the
    stream began stay with it unless ``start_us`` cut its beginning.
    """
    t_first: int | None = None
    n_out = 0
    for b in batches:
        if t_first is None:
            t_first = b.t_begin_us
        lo = t_first + start_us
        hi = t_first + start_us + duration_us if duration_us else None
        if b.t_end_us <= lo:
            continue
        if hi is not None and b.t_begin_us >= hi:
            return
        t_begin = max(b.t_begin_us, lo)
        t_end = min(b.t_end_us, hi) if hi is not None else b.t_end_us
        ev = b.events
        if t_begin != b.t_begin_us or t_end != b.t_end_us:
            t = ev["t"]
            ev = ev[int(np.searchsorted(t, t_begin)) : int(np.searchsorted(t, t_end))]
        stop = False
        if max_events and n_out + len(ev) >= max_events:
            # n_out < max_events here (the stream stops at the cut), so ev has the cut event
            t_cut = int(ev["t"][max_events - n_out - 1])
            # cut after the tie, not inside it: ending at t_cut + 1 while dropping events at
            # t_cut broke the batch contract (every event of [t_begin, t_end) in the batch)
            ev = ev[: int(np.searchsorted(ev["t"], t_cut, side="right"))]
            t_end = min(t_end, t_cut + 1)
            stop = True
        n_out += len(ev)
        if t_begin != b.t_begin_us or t_end != b.t_end_us:
            # the lower bound only where start_us moved it: a stream's first batch also holds
            # the records from before its first event (EventBatch), kept by a count cut
            side_lo = t_begin if t_begin != b.t_begin_us else _BEFORE_ANY_US
            truth = tuple(r for r in b.truth if side_lo <= r.t_us < t_end)
            tel = tuple(r for r in b.telemetry if side_lo <= r.t_us < t_end)
            imu = in_interval(b.imu, side_lo, t_end)
            b = EventBatch(ev, b.sensor, t_begin, t_end, truth, tel, imu)
        yield b
        if stop:
            return
