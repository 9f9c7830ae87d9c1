"""Smoke test of the publish benchmark's measuring path: every package's detection list is
heard by the zenoh probe, MAVLink sends are timed, and the figures are sane."""

from __future__ import annotations

from pathlib import Path

from payload.bench_pipeline import Stream
from payload.bench_publish import _config, _run
from payload.config import PayloadConfig
from payload.config.schema import Pacing
from payload.events import Sensor
from payload.warmup import synthetic_scene, warm_up


def test_probe_hears_every_package_in_real_time(tmp_path: Path) -> None:
    sensor = Sensor(346, 260, "test")
    # As the bench's main does: on a fresh machine (no numba cache yet) the first package
    # would otherwise wait 2-3 s for the kernels to compile and the p50 bound below fails.
    warm_up(PayloadConfig(), sensor)
    stream = Stream("square", sensor, synthetic_scene(sensor, duration_us=600_000))
    row = _run(stream, _config(True, True, Pacing.REALTIME), tmp_path, probe=True)
    assert row["package_n"] > 20
    # Every package's detection list is heard, replaced by a newer one within the
    # zenoh.lists_max_hz slot (counted), or counted as dropped by the publisher's bounded
    # queue (a starved machine may drop some; nothing may vanish uncounted).
    dropped = row["dropped"] if isinstance(row["dropped"], dict) else {}
    queue_drops = sum(v for k, v in dropped.items() if k.endswith("queue_full_detections"))
    assert row["zenoh_n"] + row["zenoh_coalesced"] + queue_drops == row["package_n"], row
    assert 0 < row["zenoh_p50_ms"] < 1000 and row["zenoh_p99_ms"] >= row["zenoh_p50_ms"]
    # image status every 10 ms over 0.6 s, one timed send per new package at most
    assert 10 <= row["mavlink_n"] <= row["package_n"], row
    # other drops are counted reasons of their own (a starved machine fills other queues;
    # the alert rules rate-limit bursts), never a loss of the detection lists checked above
    counted = ("queue_full_", "alerts.", "mavlink.statustext_", "frame_worker")
    assert all(any(c in k for c in counted) for k in dropped), row
