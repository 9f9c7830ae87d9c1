"""The frame thread renders exactly what the loop would, never blocks, counts what it drops."""

from __future__ import annotations

import dataclasses
import os
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from payload.config import PayloadConfig
from payload.config.schema import FrameConfig
from payload.events import EventBatch, Sensor, make_events
from payload.frames import EventFrameRenderer
from payload.frames.worker import FrameWorker
from payload.recording.writer import McapRecorder
from payload.records import Lighting, MotionLevel, RecordingInfo
from payload.sinks import Sinks, renice_thread
from payload.stage import StageStats

SENSOR = Sensor(64, 48, "test")


def _batches(n_batches: int, seed: int = 0) -> list[EventBatch]:
    rng = np.random.default_rng(seed)
    out = []
    for k in range(n_batches):
        t0 = k * 10_000
        n = int(rng.integers(0, 200))
        ev = make_events(np.sort(rng.integers(t0, t0 + 10_000, n)), rng.integers(0, 64, n),
                         rng.integers(0, 48, n), rng.integers(0, 2, n))
        out.append(EventBatch(ev, SENSOR, t0, t0 + 10_000))
    return out


def test_worker_frames_equal_the_direct_renderer() -> None:
    # GIVEN 30 batches rendered directly and through the worker
    batches = _batches(30)
    direct = EventFrameRenderer(FrameConfig(), SENSOR)
    want = [f for b in batches for f in direct.process(b)] + direct.flush()
    got = []
    w = FrameWorker(EventFrameRenderer(FrameConfig(), SENSOR),
                    lambda f, d, t, tr: got.append((f, d, t, tr)), queue_packages=100)
    for b in batches:
        assert w.put(b, [], [], ("truth",))
    w.close()
    # THEN the same frames arrive, in order, with the package's side data
    assert [(f.t_begin_us, f.n_on, f.n_off) for f, *_ in got] == [
        (f.t_begin_us, f.n_on, f.n_off) for f in want]
    assert all(np.array_equal(a[0].rgb, b.rgb) for a, b in zip(got, want, strict=True))
    assert all(tr == ("truth",) for *_, tr in got)
    st = w.stats
    assert st.events_in == st.events_out == sum(len(b) for b in batches)
    assert st.batches == 30 and not st.dropped
    assert w.renderer_snapshot()["stage"] == "frames"


def _stalled_worker(stall_s: float) -> tuple[FrameWorker, threading.Event, threading.Event]:
    """A worker with a one-package queue whose ``on_frame`` hangs (up to ``stall_s``) until
    ``release`` is set; ``entered`` is set when it starts hanging."""
    release = threading.Event()
    entered = threading.Event()

    def stall(*_: object) -> None:
        entered.set()
        release.wait(stall_s)

    w = FrameWorker(EventFrameRenderer(FrameConfig(period_us=10_000), SENSOR), stall,
                    queue_packages=1)
    return w, entered, release


def test_full_queue_drops_packages_and_counts_their_events() -> None:
    # GIVEN a worker whose output is stalled and a queue of one package
    w, entered, release = _stalled_worker(10.0)
    batches = _batches(6, seed=1)
    assert w.put(batches[0], [], [], ())  # taken by the thread, which stalls in on_frame
    assert entered.wait(10)
    # WHEN the loop keeps handing packages over
    results = [w.put(b, [], [], ()) for b in batches[1:]]
    release.set()
    w.close()
    # THEN one more is queued, the rest dropped at once and counted (events and packages)
    assert results == [True, False, False, False, False]
    lost = sum(len(b) for b in batches[2:])
    assert w.stats.dropped == {"queue_full_events": lost, "queue_full_packages": 4}
    assert w.stats.events_out == len(batches[0]) + len(batches[1])
    # and after close nothing is taken, but it is counted
    assert not w.put(batches[0], [], [], ())
    assert w.stats.dropped["closed_packages"] == 1


def test_renderer_error_disables_the_worker_and_is_counted() -> None:
    def boom(*_: object) -> None:
        raise RuntimeError("drawing bug")

    w = FrameWorker(EventFrameRenderer(FrameConfig(period_us=10_000), SENSOR), boom,
                    queue_packages=10)
    batches = _batches(4, seed=2)
    for b in batches:
        w.put(b, [], [], ())
    w.close()
    assert w.failed == "RuntimeError: drawing bug"
    dropped = w.stats.dropped
    assert dropped.get("frames_failed_events", 0) == sum(len(b) for b in batches)
    # every package left out is counted as a package too, however the thread was timed
    assert dropped.get("frames_failed_packages", 0) == len(batches)


def test_close_renders_the_last_partial_frame() -> None:
    # GIVEN 25 ms of stream in 5 ms packages and 10 ms frames: the last 5 ms make no full frame
    got = []
    w = FrameWorker(EventFrameRenderer(FrameConfig(period_us=10_000), SENSOR),
                    lambda f, d, t, tr: got.append((f, tr)), queue_packages=100)
    batches = [EventBatch(make_events([k * 5_000 + 100, k * 5_000 + 4_000], [k, k], [1, 2],
                                      [1, 0]), SENSOR, k * 5_000, (k + 1) * 5_000)
               for k in range(5)]
    for k, b in enumerate(batches):
        assert w.put(b, [], [], (f"truth {k}",))
    # WHEN the run ends
    w.close()
    # THEN the tail is a frame too, with the last package's side data: no event is lost
    assert [(f.t_begin_us, f.t_end_us) for f, _ in got] == [
        (0, 10_000), (10_000, 20_000), (20_000, 25_000)]
    assert sum(f.n_on + f.n_off for f, _ in got) == 10
    assert got[-1][1] == ("truth 4",)
    assert w.renderer_snapshot()["gauges"]["frames"] == 3


def test_close_returns_within_its_timeout_when_the_thread_is_stalled() -> None:
    # GIVEN a worker stalled in on_frame (a sink that hangs) with its queue full
    w, entered, release = _stalled_worker(5.0)
    batches = _batches(2, seed=4)
    assert w.put(batches[0], [], [], ())
    assert entered.wait(10)
    assert w.put(batches[1], [], [], ())  # the queue is full now
    # WHEN the run closes it with a 0.2 s bound
    t0 = time.monotonic()
    w.close(timeout_s=0.2)
    elapsed = time.monotonic() - t0
    release.set()
    # THEN close keeps to it instead of waiting for the stalled sink
    assert elapsed < 2.0


def test_stats_are_read_whole_while_the_thread_updates_them() -> None:
    # GIVEN a worker whose counter update is slow (the thread is descheduled inside it)
    in_add = threading.Event()

    class SlowStats(StageStats):
        def add(self, events_in: int, events_out: int, busy_ns: int) -> None:
            self.batches += 1
            in_add.set()
            time.sleep(1.0)
            self.events_in += events_in
            self.events_out += events_out
            self.busy_ns += busy_ns

    w = FrameWorker(EventFrameRenderer(FrameConfig(period_us=10_000), SENSOR),
                    lambda *_: None, queue_packages=10)
    w._stats = SlowStats(w.name)
    (b,) = _batches(1, seed=5)
    assert len(b) > 0
    # WHEN the loop takes the stats (as the sinks do: ``worker.stats.snapshot()``) and the
    # thread updates them before the snapshot is read
    stats = w.stats
    assert w.put(b, [], [], ())
    assert in_add.wait(10)
    snap = stats.snapshot()
    w.close()
    # THEN the package is seen rendered whole or not at all, never half counted
    assert (snap["batches"], snap["events_out"]) in ((0, 0), (1, len(b)))
    assert w.stats.events_out == len(b)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="per-thread nice is Linux's")
def test_sinks_run_the_frame_and_log_threads_nicer_than_the_loop(tmp_path: Path) -> None:
    # GIVEN the sinks of a run with frames and a log niced by 7 and 10, zenoh and MAVLink off
    cfg = PayloadConfig()
    assert cfg.frames.thread_nice == 0 and cfg.recorder.thread_nice == 0  # off by default
    cfg = dataclasses.replace(cfg, zenoh=dataclasses.replace(cfg.zenoh, enabled=False),
                              mavlink=dataclasses.replace(cfg.mavlink, enabled=False),
                              frames=dataclasses.replace(cfg.frames, thread_nice=7),
                              recorder=dataclasses.replace(cfg.recorder, thread_nice=10))
    info = RecordingInfo("sim", SENSOR.name, SENSOR.width_px, SENSOR.height_px,
                         Lighting.DAY, MotionLevel.HOVER)
    rec = McapRecorder(tmp_path / "run.mcap", cfg.recorder, SENSOR, info)
    sinks = Sinks(cfg, SENSOR, info, rec, "{}")
    base = os.getpriority(os.PRIO_PROCESS, threading.get_native_id())
    try:
        sinks.start()
        # THEN both background threads are niced by their config, the loop is untouched
        assert sinks.frame_worker is not None
        want = {"frames": min(19, base + 7), "recorder": min(19, base + 10)}
        assert sinks.thread_nice == want
        assert os.getpriority(os.PRIO_PROCESS, sinks.frame_worker.thread_id) == want["frames"]
        assert os.getpriority(os.PRIO_PROCESS, rec.thread_id) == want["recorder"]
        assert os.getpriority(os.PRIO_PROCESS, threading.get_native_id()) == base
        # AND a zero increment, or no thread id, leaves a thread as it was
        assert renice_thread(threading.get_native_id(), 0) is None
        assert renice_thread(None, 5) is None
        assert os.getpriority(os.PRIO_PROCESS, threading.get_native_id()) == base
    finally:
        sinks.close()
        rec.close()
