"""ns/event of the APM filter beside dv-processing's BackgroundActivityNoiseFilter, on the
same stream, plus the corner and corner-track stages that run after it.

``python -m payload.apm.bench`` prints a table for 346x260 and 1280x720;
``python -m payload.apm.bench --spans 0,500,2000,10000`` prints the APM alone and dv's filter
on the sparse 346x260 streams re-packaged at fixed spans (per-package cost against span);
``python -m payload.apm.bench --cpu`` prints, per simulated bench stream of ``payload bench``,
each pipeline stage's *CPU* ns per event (``time.thread_time_ns`` around its ``process``, so a
neighbour's load on the shared cores does not count) and the whole pipeline's CPU Mev/s, with
the APM alone and dv-processing's BA filter (CPU time too) on the same events. Figures are
printed, never asserted (the machine is shared).
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable, Sequence
from datetime import timedelta
from typing import Any

import numpy as np

from payload.apm.filter import ApmFilter
from payload.config.schema import ApmConfig, CornerConfig, CornerMethod, CornerTrackConfig
from payload.corners import make_detector
from payload.cornertracks import CornerTracker
from payload.events import EventArray, EventBatch, Sensor, concat_events, make_events


def synthetic_stream(width: int, height: int, rate_mev_s: float = 12.0, duration_s: float = 0.5,
                     seed: int = 0) -> EventArray:
    """Night-like shot noise (20 %) plus moving 20 px patches (80 %) at ``rate_mev_s``."""
    rng = np.random.default_rng(seed)
    n = int(rate_mev_s * 1e6 * duration_s)
    dur_us = int(duration_s * 1e6)
    t = np.sort(rng.integers(0, dur_us, n))
    is_noise = rng.random(n) < 0.2
    k = rng.integers(0, 8, n)
    x0 = rng.uniform(0, width - 40, 8)
    y0 = rng.uniform(0, height - 40, 8)
    v = rng.uniform(-100, 100, (8, 2)) * 1e-6
    x = np.clip(x0[k] + v[k, 0] * t + rng.integers(0, 20, n), 0, width - 1)
    y = np.clip(y0[k] + v[k, 1] * t + rng.integers(0, 20, n), 0, height - 1)
    x = np.where(is_noise, rng.integers(0, width, n), x).astype(np.int16)
    y = np.where(is_noise, rng.integers(0, height, n), y).astype(np.int16)
    return make_events(t, x, y, rng.integers(0, 2, n))


def _batches(ev: EventArray, sensor: Sensor, span_us: int) -> list[EventBatch]:
    edges = np.arange(0, int(ev["t"][-1]) + span_us + 1, span_us)
    idx = np.searchsorted(ev["t"], edges)
    return [EventBatch(ev[idx[i]:idx[i + 1]], sensor, int(edges[i]), int(edges[i + 1]))
            for i in range(len(edges) - 1)]


def _dv_ns_per_event(ev: EventArray, sensor: Sensor, span_us: int) -> float | None:
    try:
        import dv_processing as dv
    except ImportError:
        return None
    # numpy -> EventStore has no bulk path: build the stores first, time only the filter.
    stores = []
    for b in _batches(ev, sensor, span_us):
        store = dv.EventStore()
        for t, x, y, p in zip(b.events["t"].tolist(), b.events["x"].tolist(),
                              b.events["y"].tolist(), b.events["p"].tolist(), strict=True):
            store.push_back(t, x, y, bool(p))
        stores.append(store)
    filt = dv.noise.BackgroundActivityNoiseFilter(
        (sensor.width_px, sensor.height_px), backgroundActivityDuration=timedelta(milliseconds=2))
    t0 = time.perf_counter_ns()
    for store in stores:
        filt.accept(store)
        filt.generateEvents()
    return (time.perf_counter_ns() - t0) / len(ev)


def bench_apm(width: int = 346, height: int = 260, rate_mev_s: float = 12.0,
              duration_s: float = 0.5, span_us: int = 10_000, seed: int = 0,
              with_dv: bool = True) -> dict[str, Any]:
    """ns/event of APM (ours), dv-processing's BA filter, eFAST, Arc* and corner tracks.

    The corner stages run on the APM output and the tracks on the eFAST output, as in the
    pipeline; each figure is that stage's busy time over *its own* input events, and
    ``*_per_input_event`` over the stream's events (what the 80 ns budget is about).
    """
    sensor = Sensor(width, height)
    ev = synthetic_stream(width, height, rate_mev_s, duration_s, seed)
    warm = _batches(ev[:20_000], sensor, span_us)
    apm = ApmFilter(ApmConfig(), sensor)
    for b in warm:  # compile / load the numba cache outside the timing
        apm.process(b)
    apm = ApmFilter(ApmConfig(), sensor)
    dets = {m: make_detector(CornerConfig(method=m), sensor) for m in CornerMethod}
    for d in dets.values():
        d.process(warm[0])
    dets = {m: make_detector(CornerConfig(method=m), sensor) for m in CornerMethod}
    CornerTracker(CornerTrackConfig(), sensor).process(warm[0])  # its kernels too
    tracker = CornerTracker(CornerTrackConfig(), sensor)
    for b in _batches(ev, sensor, span_us):
        kept = apm.process(b)
        corners = dets[CornerMethod.EFAST].process(kept)
        dets[CornerMethod.ARC_STAR].process(kept)
        tracker.process(corners)
    n = len(ev)
    out: dict[str, Any] = {
        "sensor": f"{width}x{height}", "events": n, "rate_mev_s": rate_mev_s,
        "apm_ns_per_event": round(apm.stats.ns_per_event, 2),
        "apm_keep_fraction": round(apm.stats.events_out / n, 3),
    }
    for m, d in dets.items():
        out[f"{m.value}_ns_per_event"] = round(d.stats.ns_per_event, 2)
        out[f"{m.value}_ns_per_input_event"] = round(d.stats.busy_ns / n, 2)
        out[f"{m.value}_corner_fraction"] = round(d.stats.events_out / max(d.stats.events_in, 1), 4)
    out["corner_tracks_ns_per_event"] = round(tracker.stats.ns_per_event, 2)
    out["corner_tracks_ns_per_input_event"] = round(tracker.stats.busy_ns / n, 2)
    if with_dv:
        dv_ns = _dv_ns_per_event(ev, sensor, span_us)
        out["dv_ba_filter_ns_per_event"] = None if dv_ns is None else round(dv_ns, 2)
    return out


def _cpu_timed(stage: Any, acc: dict[str, list[int]]) -> None:
    """Wrap ``stage.process`` (instance attribute) to add its thread CPU ns and input
    events to ``acc[stage.name]``."""
    inner: Callable[..., Any] = stage.process
    slot = acc.setdefault(stage.name, [0, 0])

    def process(item: Any, *args: Any, **kwargs: Any) -> Any:
        t0 = time.thread_time_ns()
        out = inner(item, *args, **kwargs)
        slot[0] += time.thread_time_ns() - t0
        slot[1] += len(item) if isinstance(item, EventBatch) else 0
        return out

    stage.process = process


def cpu_profile(stream: Any, dv_events: int = 1_000_000) -> dict[str, Any]:
    """CPU ns/event of every stage (of its own input and of the stream's events) and the
    whole pipeline's CPU Mev/s on a :class:`payload.bench_pipeline.Stream`."""
    from payload import bench_pipeline as bp

    pipe = bp.build_pipeline(bp._config(), stream.sensor, stream.info)
    acc: dict[str, list[int]] = {}
    for st in pipe.stages():
        _cpu_timed(st, acc)
    n = stream.n_events
    t0 = time.thread_time_ns()
    for b in stream.batches:
        pipe.feed(b)
    pipe.flush()
    cpu_ns = time.thread_time_ns() - t0
    row: dict[str, Any] = {"stream": stream.name,
                           "sensor": f"{stream.sensor.width_px}x{stream.sensor.height_px}",
                           "events": n, "pipeline_cpu_Mev_s": round(n / cpu_ns * 1e3, 2)}
    for name, (ns, n_in) in acc.items():
        row[f"{name}_ns_per_in"] = round(ns / n_in, 1) if n_in else None
        row[f"{name}_ns_per_stream_ev"] = round(ns / n, 1)
    # The APM alone and dv's BA filter on the same first events, as bench_pipeline does.
    batches = bp._take(stream.batches, dv_events)
    apm = ApmFilter(bp.PayloadConfig().apm, stream.sensor)
    t0 = time.thread_time_ns()
    for b in batches:
        apm.process(b)
    row["apm_alone_cpu_ns"] = round((time.thread_time_ns() - t0) / apm.stats.events_in, 1)
    dv = _dv_cpu_ns(batches, stream.sensor)
    row["dv_ba_cpu_ns"] = None if dv is None else round(dv, 1)
    return row


def _dv_cpu_ns(batches: list[EventBatch], sensor: Sensor) -> float | None:
    try:
        import dv_processing as dv
    except ImportError:
        return None
    stores = []
    n = 0
    for b in batches:
        store = dv.EventStore()
        for t, x, y, p in zip(b.events["t"].tolist(), b.events["x"].tolist(),
                              b.events["y"].tolist(), b.events["p"].tolist(), strict=True):
            store.push_back(t, x, y, bool(p))
        stores.append(store)
        n += len(b)
    filt = dv.noise.BackgroundActivityNoiseFilter(
        (sensor.width_px, sensor.height_px), backgroundActivityDuration=timedelta(milliseconds=2))
    t0 = time.thread_time_ns()
    for store in stores:
        filt.accept(store)
        filt.generateEvents()
    return (time.thread_time_ns() - t0) / max(n, 1)


def _rebatch(batches: list[EventBatch], span_us: int) -> list[EventBatch]:
    """The batches' events cut into fixed ``span_us`` packages (same events, same order)."""
    ev = concat_events([b.events for b in batches])
    edges = np.arange(batches[0].t_begin_us, batches[-1].t_end_us + span_us, span_us)
    idx = np.searchsorted(ev["t"], edges)
    sensor = batches[0].sensor
    return [EventBatch(ev[idx[i]:idx[i + 1]], sensor, int(edges[i]), int(edges[i + 1]))
            for i in range(len(edges) - 1)]


def span_profile(stream: Any, spans_us: Sequence[int], max_events: int = 1_000_000
                 ) -> list[dict[str, Any]]:
    """CPU ns/event of the APM alone and of dv's BA filter on the stream's first
    ``max_events`` events re-packaged at each fixed span (0 = the stream's own batches):
    how much of the figure is per-package cost (the pipeline's spans are closed-loop)."""
    from payload import bench_pipeline as bp

    base = bp._take(stream.batches, max_events)
    rows = []
    for span_us in spans_us:
        batches = base if span_us == 0 else _rebatch(base, span_us)
        apm = ApmFilter(bp.PayloadConfig().apm, stream.sensor)
        t0 = time.thread_time_ns()
        for b in batches:
            apm.process(b)
        apm_ns = (time.thread_time_ns() - t0) / max(apm.stats.events_in, 1)
        dv = _dv_cpu_ns(batches, stream.sensor)
        rows.append({"stream": stream.name,
                     "sensor": f"{stream.sensor.width_px}x{stream.sensor.height_px}",
                     "span_us": span_us or "stream", "packages": len(batches),
                     "events_per_package": round(apm.stats.events_in / len(batches)),
                     "apm_alone_cpu_ns": round(apm_ns, 1),
                     "dv_ba_cpu_ns": None if dv is None else round(dv, 1)})
    return rows


def cpu_streams(quick: bool = False) -> list[Any]:
    """The streams of ``payload bench --only pipeline`` (same seeds and lengths)."""
    from payload import bench_pipeline as bp
    from payload.records import Lighting, MotionLevel

    s346, s_hd = (0.3, 0.05) if quick else (2.0, 0.4)
    out = [bp.sim_stream(li, MotionLevel.HOVER, 346, 260, s346)
           for li in (Lighting.DAY, Lighting.NIGHT, Lighting.DYNAMIC)]
    out += [bp.sim_stream(li, MotionLevel.HOVER, 1280, 720, s_hd)
            for li in (Lighting.DAY, Lighting.NIGHT, Lighting.DYNAMIC)]
    base = bp.sim_stream(Lighting.DAY, MotionLevel.PATROL, 346, 260, 0.3 if quick else 1.5)
    out.append(bp.dense_stream(base, bp.PEAK_MEV_S, 0.4 if quick else 2.0))
    return out


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m payload.apm.bench")
    ap.add_argument("--cpu", action="store_true", help="CPU-time profile of the bench streams")
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--spans", type=str, default="",
                    help="comma-separated package spans (us; 0 = the stream's own) for the APM "
                         "alone and dv on the 346x260 night and dynamic hover streams")
    args = ap.parse_args(argv)
    if args.spans:
        from payload import bench_pipeline as bp
        from payload.records import Lighting, MotionLevel

        spans = [int(v) for v in args.spans.split(",")]
        bp.warm_up(Sensor(346, 260))
        for li in (Lighting.NIGHT, Lighting.DYNAMIC):
            stream = bp.sim_stream(li, MotionLevel.HOVER, 346, 260, 0.6 if args.quick else 2.0)
            for row in span_profile(stream, spans, 200_000 if args.quick else 1_000_000):
                print(row, flush=True)
        return 0
    if not args.cpu:
        for w, h in ((346, 260), (1280, 720)):
            print(bench_apm(w, h))
        return 0
    from payload import bench_pipeline as bp

    warmed: set[tuple[int, int]] = set()
    for stream in cpu_streams(args.quick):
        key = (stream.sensor.width_px, stream.sensor.height_px)
        if key not in warmed:
            bp.warm_up(stream.sensor)
            warmed.add(key)
        print(cpu_profile(stream, 200_000 if args.quick else 1_000_000), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
