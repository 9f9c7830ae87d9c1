"""Recorder write-rate benchmark (``payload bench``; figures printed, never asserted).

End to end: ``write_batch`` calls from the caller thread, the writer thread encoding, MCAP
chunking, compression and the file write, until ``close()`` returns.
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
                "dropped": dict(rec.stats.dropped),
                "state": rec.state.value,
            }
            path.unlink()
    return results


def main() -> None:
    import json

    print(json.dumps(bench_recorder(), indent=2))


if __name__ == "__main__":
    main()
