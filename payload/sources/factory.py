"""Open the source a config asks for, and window it by time and count."""

from __future__ import annotations

from collections.abc import Iterable, Iterator

import numpy as np

from payload.config.schema import PayloadConfig, SourceKind
from payload.events import EventBatch
from payload.imu import in_interval
from payload.sources.base import Source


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
    ``duration_us`` of stream time and ``max_events`` events (0 = no limit)."""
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
            ev = ev[: max_events - n_out]
            if len(ev):
                t_end = min(t_end, int(ev["t"][-1]) + 1)
            stop = True
        n_out += len(ev)
        truth = tuple(r for r in b.truth if t_begin <= r.t_us < t_end) if t_begin != b.t_begin_us or t_end != b.t_end_us else b.truth
        tel = tuple(r for r in b.telemetry if t_begin <= r.t_us < t_end) if t_begin != b.t_begin_us or t_end != b.t_end_us else b.telemetry
        imu = in_interval(b.imu, t_begin, t_end) if t_begin != b.t_begin_us or t_end != b.t_end_us else b.imu
        yield EventBatch(ev, b.sensor, t_begin, t_end, truth, tel, imu)
        if stop:
            return
