"""Recorder write-rate benchmark (``payload bench``; figures printed, never asserted).

End to end: ``write_batch`` calls from the caller thread, the writer thread encoding, MCAP
chunking, compression and the file write, until ``close()`` returns. First use (the numba
packing kernel compiled or loaded from its cache, OpenCV imported for the JPEG frames) is
done on a throwaway file before any clock starts. Each row also gives the recorder's sync
gauges (``fsyncs``, ``fsync_ms_max``, ``fsync_ms_total``): the cost of
``recorder.fsync_period_s`` (the default config's, 1 s) inside the figures; a run shorter
than that syncs once, as the file is finished at close.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from payload.config.schema import Compression, RecorderConfig
from payload.events import EventBatch, Sensor, make_events
from payload.records import RecordingInfo


def synthetic_batches(n_events: int, batch_events: int = 50_000, rate_hz: float = 5e6,
                      seed: int = 0) -> list[EventBatch]:
    """Uniform random events at ``rate_hz`` on a DAVIS346 (the worst case for compression:
    real scenes are far more repetitive)."""
    rng = np.random.default_rng(seed)
    sensor = Sensor(346, 260, "bench")
    span_us = max(1, int(batch_events / rate_hz * 1e6))
    out: list[EventBatch] = []
    t0 = 0
    left = n_events
    while left > 0:
        n = min(batch_events, left)
        t = np.sort(rng.integers(t0, t0 + span_us, n))
        ev = make_events(t, rng.integers(0, 346, n), rng.integers(0, 260, n),
                         rng.integers(0, 2, n))
        out.append(EventBatch(ev, sensor, t0, t0 + span_us))
        t0 += span_us
        left -= n
    return out


def bench_recorder(n_events: int = 5_000_000, out_dir: str | None = None) -> dict[str, Any]:
    """Write ``n_events`` with each compression; return Mev/s and bytes/event per mode."""
    from payload.recording.writer import McapRecorder

    batches = synthetic_batches(n_events)
    info = RecordingInfo("bench", "bench", 346, 260)
    results: dict[str, Any] = {"n_events": n_events}
    with tempfile.TemporaryDirectory(dir=out_dir) as tmp:
        _warm_up(batches[0], Path(tmp), info)
        for comp in (Compression.LZ4, Compression.ZSTD, Compression.NONE):
            path = Path(tmp) / f"bench_{comp.value}.mcap"
            cfg = RecorderConfig(compression=comp, queue_max_items=100_000)
            t0 = time.perf_counter()
            rec = McapRecorder(path, cfg, batches[0].sensor, info)
            for b in batches:
                rec.write_batch(b)
            t_submit = time.perf_counter() - t0
            rec.close()
            dt = time.perf_counter() - t0
            size = path.stat().st_size
            results[comp.value] = {
                "mev_per_s": round(n_events / dt / 1e6, 2),
                "caller_mev_per_s": round(n_events / t_submit / 1e6, 2),
                "bytes_per_event": round(size / n_events, 3),
                **_sync_gauges(rec),
                "dropped": dict(rec.stats.dropped),
                "state": rec.state.value,
            }
            path.unlink()
        results["lz4+views"] = _bench_views(batches, Path(tmp), info)
    return results


def _sync_gauges(rec: Any) -> dict[str, float]:
    """What syncing the file cost the writer thread (count, slowest, total ms)."""
    g = rec.stats.gauges
    return {k: g.get(k, 0.0) for k in ("fsyncs", "fsync_ms_max", "fsync_ms_total")}


def _warm_up(batch: EventBatch, tmp: Path, info: RecordingInfo) -> None:
    """Every first-use cost outside the timing: the packing kernel (numba: compiled, or
    loaded from its cache, at the first ``write_batch``; it fell in the first, lz4, figure),
    each compressor's first call and OpenCV's import for the first JPEG frame (in the
    ``lz4+views`` figure)."""
    from payload.recording.writer import McapRecorder

    small = EventBatch(batch.events[:1000], batch.sensor, batch.t_begin_us, batch.t_end_us)
    for comp in (Compression.LZ4, Compression.ZSTD, Compression.NONE):
        path = tmp / f"warm_{comp.value}.mcap"
        rec = McapRecorder(path, RecorderConfig(compression=comp), batch.sensor, info)
        rec.write_batch(small)
        rec.write_frame(small.t_end_us, _frame_of(small))
        rec.close()
        path.unlink()


def _frame_of(batch: EventBatch) -> np.ndarray:
    """An ON/OFF event frame (the operator view): ON red, OFF blue, on black."""
    img = np.zeros((batch.sensor.height_px, batch.sensor.width_px, 3), np.uint8)
    ev = batch.events
    img[ev["y"], ev["x"], np.where(ev["p"] > 0, 0, 2)] = 255
    return img


def _bench_views(batches: list[EventBatch], tmp: Path, info: RecordingInfo) -> dict[str, Any]:
    """lz4 events plus the Foxglove views at flight rates: a JPEG event frame and image
    annotations (5 tracks) every 33 ms of stream time, 5 target fixes and a MAVLink record
    every 100 ms (frames are rendered before the clock starts: the renderer is not timed)."""
    from payload.recording import channels as ch
    from payload.recording.writer import McapRecorder

    n_events = sum(len(b) for b in batches)
    frame_us, slow_us = 33_333, 100_000
    frames = {i: _frame_of(b) for i, b in enumerate(batches)}
    tracks = [{"track_id": k, "status": "confirmed", "box_px": [10.0 * k, 20.0, 10.0 * k + 8,
              40.0], "geo": {"lat_deg": 37.41, "lon_deg": -6.0, "alt_m": 0.0,
                             "horizontal_accuracy_m": 3.0}} for k in range(1, 6)]
    path = tmp / "bench_views.mcap"
    cfg = RecorderConfig(queue_max_items=100_000)
    n_frames = 0
    next_frame = next_slow = batches[0].t_begin_us
    t0 = time.perf_counter()
    rec = McapRecorder(path, cfg, batches[0].sensor, info)
    for i, b in enumerate(batches):
        rec.write_batch(b)
        while b.t_end_us >= next_frame:
            rec.write_frame(next_frame, frames[i])
            rec.write_annotations(next_frame, [], tracks)
            next_frame += frame_us
            n_frames += 1
        while b.t_end_us >= next_slow:
            rec.write_track_locations(next_slow, tracks)
            rec.write_json(ch.MAVLINK_OUT_TOPIC, "uas_payload.MavlinkMessage", next_slow,
                           {"name": "CAMERA_TRACKING_IMAGE_STATUS"})
            next_slow += slow_us
    t_submit = time.perf_counter() - t0
    rec.close()
    dt = time.perf_counter() - t0
    size = path.stat().st_size
    path.unlink()
    stream_s = (batches[-1].t_end_us - batches[0].t_begin_us) / 1e6
    return {"mev_per_s": round(n_events / dt / 1e6, 2),
            "caller_mev_per_s": round(n_events / t_submit / 1e6, 2),
            "bytes_per_event": round(size / n_events, 3), "frames": n_frames,
            "realtime_x": round(stream_s / dt, 1), **_sync_gauges(rec),
            "dropped": dict(rec.stats.dropped), "state": rec.state.value}


def main(argv: list[str] | None = None) -> int:
    import argparse
    import json

    ap = argparse.ArgumentParser(prog="python -m payload.recording.bench",
                                 description="MCAP recorder write rate per compression")
    ap.add_argument("--events", type=int, default=5_000_000, help="events written per mode")
    args = ap.parse_args(argv)
    print(json.dumps(bench_recorder(args.events), indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
