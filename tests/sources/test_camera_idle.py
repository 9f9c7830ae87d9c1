"""Live camera, quiet scene: a connected camera giving no events still moves stream time on.

The device is a fake on a fake clock (no camera is attached to the test machines): its
packets become readable at given monotonic times, its clock is the host's wall clock (as
dv-processing sets it on opening) unless a test makes it drift, and the source's polling
sleep moves both clocks. The source is closed from that sleep once the test's time is up,
so that a source that never yields (the code before quiet batches) ends the test instead of
hanging it.
"""

from __future__ import annotations

import itertools
import logging
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from payload.config import load_config
from payload.config.schema import CameraConfig
from payload.events import EventArray, EventBatch, make_events
from payload.pipeline import build_pipeline
from payload.sources.camera import IDLE_DRIFT_PPM, CameraSource
from payload.sources.slicing import slice_batches
from tests.sources.test_camera import FakeClock, FakeDevice, packet

T0 = 1_700_000_000_000_000  # µs: dv-processing's Unix-epoch device time
TICK_US = round(CameraConfig().idle_tick_s * 1e6)
MARGIN_US = round(CameraConfig().idle_margin_s * 1e6)
POLL_US = round(CameraConfig().poll_sleep_s * 1e6)


class _ScheduledDevice(FakeDevice):
    """Packets readable from given monotonic times on; None before (a quiet scene)."""

    def __init__(self, schedule: list[tuple[int, EventArray]], clock: FakeClock) -> None:
        super().__init__([])
        self.schedule = list(schedule)
        self.clock = clock

    def read(self):
        if self.schedule and self.schedule[0][0] <= self.clock.mono:
            return self.schedule.pop(0)[1]
        return None


@dataclass
class _Run:
    """What a source yielded, with the device's clock and the monotonic time at each batch."""

    batches: list[EventBatch] = field(default_factory=list)
    device_us: list[int] = field(default_factory=list)
    mono_us: list[int] = field(default_factory=list)

    @property
    def idle(self) -> list[int]:
        """Indices of the empty batches."""
        return [i for i, b in enumerate(self.batches) if not len(b)]


def _quiet_source(schedule: list[tuple[int, EventArray]], clock: FakeClock, stop_mono_us: int,
                  cfg: CameraConfig | None = None,
                  sleep_us: Callable[[int], int] | None = None,
                  ) -> tuple[CameraSource, _ScheduledDevice]:
    """A camera source on ``_ScheduledDevice``; closed once the monotonic clock passes
    ``stop_mono_us``. ``sleep_us(mono)``: how far a polling sleep moves the clocks (default:
    the time asked for)."""
    dev = _ScheduledDevice(schedule, clock)
    holder: list[CameraSource] = []

    def sleep(s: float) -> None:
        clock.advance(sleep_us(clock.mono) if sleep_us else int(s * 1e6))
        if clock.mono >= stop_mono_us:
            holder[0].close()

    src = CameraSource(cfg or CameraConfig(), device_factory=lambda c: dev,
                       clock_us=lambda: clock.wall, monotonic_us=lambda: clock.mono,
                       sleep=sleep)
    holder.append(src)
    return src, dev


def _drain(src: CameraSource, clock: FakeClock, device_us=None) -> _Run:
    run = _Run()
    for b in src:
        b.validate()
        run.batches.append(b)
        run.device_us.append(device_us(clock) if device_us else clock.wall)
        run.mono_us.append(clock.mono)
    for a, b in itertools.pairwise(run.batches):
        assert b.t_begin_us == a.t_end_us  # gap-free, in order
    return run


def test_a_quiet_camera_keeps_stream_time_moving_behind_the_device_clock() -> None:
    # GIVEN a camera that gives one packet (read 1 ms after its last event), then nothing
    # for a second
    clock = FakeClock(T0)
    src, _ = _quiet_source([(2000, packet(T0 + 1000))], clock, stop_mono_us=1_000_000)
    # WHEN it is read
    run = _drain(src, clock)
    # THEN the packet comes, then empty batches once a tick, each from the end of the one
    # before, never past the device's clock less the margin, and keeping up with it
    assert len(run.batches[0]) == 5 and run.idle == list(range(1, len(run.batches)))
    assert len(run.idle) >= (1_000_000 - 2000 - MARGIN_US) // TICK_US
    for i in run.idle:
        b = run.batches[i]
        assert b.t_end_us > b.t_begin_us
        assert b.t_end_us <= run.device_us[i] - MARGIN_US
    assert all(b - a >= TICK_US for a, b in itertools.pairwise(run.mono_us))
    drift_us = 1_000_000 * IDLE_DRIFT_PPM // 1_000_000
    assert run.batches[-1].t_end_us >= clock.wall - MARGIN_US - TICK_US - POLL_US - drift_us
    # and the source says how many it gave
    assert src.counters["idle_batches"] == len(run.idle)
    snap = src.snapshot()
    assert snap is not None and snap["gauges"]["idle_batches"] == len(run.idle)
    assert snap["dropped"] == {"stale_after_reopen": 0, "stale_after_idle": 0}


def test_a_packet_read_late_within_the_margin_after_quiet_ticks_is_delivered() -> None:
    # GIVEN a camera quiet for 300 ms after its first packet, then a lone intruder's events
    # read 45 ms after they happened (libcaer's commit interval and a quiet sensor's
    # timestamp wraps: within the 50 ms margin)
    clock = FakeClock(T0)
    late = packet(T0 + 300_000 - 45_000)
    src, _ = _quiet_source([(2000, packet(T0 + 1000)), (300_000, late)], clock,
                           stop_mono_us=400_000)
    run = _drain(src, clock)
    # THEN stream time moved on during the quiet spell, and the late events are all
    # delivered, in the batch that follows the last quiet one, none dropped
    with_events = [i for i, b in enumerate(run.batches) if len(b)]
    assert len(with_events) == 2
    k = with_events[1]
    assert len([i for i in run.idle if i < k]) >= 10
    assert run.batches[k].events["t"].tolist() == late["t"].tolist()
    assert run.batches[k].t_begin_us == run.batches[k - 1].t_end_us
    assert src.counters["stale_after_idle"] == 0 and src.counters["stale_after_reopen"] == 0


def test_events_older_than_a_quiet_batch_are_counted_and_warned_of(
        caplog) -> None:
    # GIVEN events read 80 ms after they happened: later than the 50 ms margin allows
    clock = FakeClock(T0)
    src, _ = _quiet_source([(2000, packet(T0 + 1000)), (300_000, packet(T0 + 220_000)),
                            (320_000, packet(T0 + 319_000))], clock, stop_mono_us=400_000)
    with caplog.at_level(logging.WARNING, logger="payload.sources.camera"):
        run = _drain(src, clock)
    # THEN they are dropped (they are older than the stream's end) but counted, in the
    # snapshot's drops, and the operator is told which key to raise; the stream goes on
    assert src.counters["stale_after_idle"] == 5
    snap = src.snapshot()
    assert snap is not None and snap["dropped"]["stale_after_idle"] == 5
    assert any("camera.idle_margin_s" in r.message for r in caplog.records)
    assert sum(len(b) for b in run.batches) == 10


def test_a_camera_quiet_from_the_start_still_ticks() -> None:
    # GIVEN a camera that gives nothing for 400 ms (a lens cap), then a packet read 1 ms
    # after it happened
    clock = FakeClock(T0)
    src, _ = _quiet_source([(400_000, packet(T0 + 399_000))], clock, stop_mono_us=500_000)
    run = _drain(src, clock)
    # THEN stream time ran from the start (on the wall clock, to which the device's is set)
    # behind the device clock, and the packet's events continue it: no clock step, no drop
    first = run.batches[0]
    assert not len(first) and run.device_us[0] - MARGIN_US - TICK_US <= first.t_begin_us
    assert first.t_end_us <= run.device_us[0] - MARGIN_US
    assert len([b for b in run.batches if not len(b)]) >= (400_000 - MARGIN_US) // TICK_US - 2
    assert sum(len(b) for b in run.batches) == 5
    assert src.counters["clock_steps"] == 0 and src.counters["stale_after_idle"] == 0


def test_a_long_quiet_spell_allows_for_a_device_clock_running_slow() -> None:
    # GIVEN a device whose clock runs 100 ppm slower than the host's, quiet for 20 minutes
    # after its first packet (the drift is then 120 ms, more than the margin), then events
    # read 40 ms after they happened on its clock
    def device_us(c: FakeClock) -> int:
        return T0 + c.mono - c.mono // 10_000

    clock = FakeClock(T0)
    late_mono = 1_200_000_000
    late = packet(T0 + late_mono - late_mono // 10_000 - 40_000)

    def sleep_us(mono: int) -> int:  # polls 1 s apart in the middle of the quiet spell
        return 1_000_000 if 10_000 < mono < late_mono - 2_000_000 else POLL_US

    src, _ = _quiet_source([(2000, packet(T0 + 1000)), (late_mono, late)], clock,
                           stop_mono_us=late_mono + 200_000, sleep_us=sleep_us)
    run = _drain(src, clock, device_us)
    # THEN the quiet batches stayed behind the slow device clock, and the events are all
    # delivered (before the drift allowance: dropped as stale)
    assert len(run.idle) > 1000
    for i in run.idle:
        assert run.batches[i].t_end_us <= run.device_us[i] - MARGIN_US
    assert sum(len(b) for b in run.batches) == 10 and src.counters["stale_after_idle"] == 0


def test_quiet_batches_that_ran_ahead_of_the_device_follow_it_after_the_first_drop() -> None:
    # GIVEN a camera quiet from the start whose clock is 200 ms behind the host's wall clock
    # (the host clock stepped ahead after the camera was opened: less than a clock step),
    # then a packet read 1 ms after its events, 300 ms of quiet, and another such packet
    behind_us = 200_000

    def device_us(c: FakeClock) -> int:
        return c.wall - behind_us

    clock = FakeClock(T0)
    schedule = [(300_000, packet(T0 - behind_us + 299_000)),
                (600_000, packet(T0 - behind_us + 599_000))]
    src, _ = _quiet_source(schedule, clock, stop_mono_us=700_000)
    run = _drain(src, clock, device_us)
    # THEN the first packet, older than the quiet batches before it, is dropped and counted;
    # it shows where the device's clock is, so the next quiet spell stays behind it and the
    # second packet is delivered
    assert src.counters["stale_after_idle"] == 5
    assert sum(len(b) for b in run.batches) == 5
    later = [i for i in run.idle if run.mono_us[i] > 300_000]
    assert later and all(run.batches[i].t_end_us <= run.device_us[i] - MARGIN_US
                         for i in later)


@settings(max_examples=40, deadline=None)
@given(packets=st.lists(st.tuples(st.integers(0, 150_000),  # quiet before it (µs)
                                  st.integers(20, MARGIN_US - 1),  # first event read this late
                                  st.integers(1, 20)),  # events, 1 µs apart
                        min_size=1, max_size=8),
       start_quiet_us=st.integers(0, 200_000))
def test_batches_stay_contiguous_ordered_and_behind_the_device_clock(
        packets: list[tuple[int, int, int]], start_quiet_us: int) -> None:
    # GIVEN packets of events with quiet spells before them, each readable less than the
    # margin after its first event
    schedule = []
    mono = start_quiet_us
    last_t = T0
    best_lag_us = 0 if start_quiet_us > TICK_US + POLL_US else MARGIN_US
    for quiet_us, late_us, n in packets:
        mono = max(mono + quiet_us + 1000, last_t - T0 + late_us + 1)  # readable then
        t_first = T0 + mono - late_us  # after the previous packet's last event
        t = t_first + np.arange(n)
        schedule.append((mono, make_events(t, np.arange(n), np.arange(n), np.arange(n) % 2)))
        last_t = int(t[-1])
        best_lag_us = min(best_lag_us, late_us - (n - 1) + POLL_US)
    stop = mono + 300_000
    clock = FakeClock(T0)
    src, _ = _quiet_source(schedule, clock, stop_mono_us=stop)
    # WHEN it is read
    run = _drain(src, clock)
    # THEN the batches tile stream time in order (checked by _drain), every event is
    # delivered, no quiet batch passes the device's clock less the margin, and stream time
    # keeps up with the device's clock (less the margin, a tick, and the delay of the
    # promptest read)
    assert sum(len(b) for b in run.batches) == sum(n for _, _, n in packets)
    assert src.counters["stale_after_idle"] == 0
    for i in run.idle:
        assert run.batches[i].t_end_us <= run.device_us[i] - MARGIN_US
    drift_us = stop * IDLE_DRIFT_PPM // 1_000_000
    assert run.batches[-1].t_end_us >= (clock.wall - MARGIN_US - TICK_US - POLL_US - drift_us
                                        - best_lag_us)


def test_the_last_events_before_a_quiet_spell_are_packaged_within_about_a_tick() -> None:
    # GIVEN 100 ms of events (a packet a millisecond), then a quiet scene
    clock = FakeClock(T0)
    schedule = [(1000 * (k + 2), packet(T0 + 1000 * k + 500, 20)) for k in range(1, 101)]
    last_read_mono, last_t = schedule[-1][0], int(schedule[-1][1]["t"][-1])
    src, _ = _quiet_source(schedule, clock, stop_mono_us=500_000)
    cfg = load_config(None, [])
    pipeline = build_pipeline(cfg, src.sensor, src.info)
    # WHEN the pipeline runs on it as the run loop feeds it (slices of the source's batches)
    done: list[tuple[EventBatch, int]] = []
    for s in slice_batches(src, cfg.source.slice_mode, cfg.source.slice_span_us,
                           cfg.source.slice_count):
        done += [(r.package, clock.mono) for r in pipeline.feed(s)]
    # THEN the package with the last events was processed during the quiet spell, about a
    # margin and a tick after they were read (before: only by the flush at the end of the
    # stream), and packages kept coming to the end
    with_last = [(p, m) for p, m in done if p.t_begin_us <= last_t < p.t_end_us]
    assert with_last, "the last events' package was never closed during the quiet spell"
    pkg, mono = with_last[0]
    assert last_t in pkg.events["t"].tolist()
    assert mono - last_read_mono <= MARGIN_US + 2 * TICK_US
    assert done[-1][0].t_end_us >= clock.wall - MARGIN_US - 2 * TICK_US - 33_000


def test_a_run_on_a_camera_quiet_from_the_start_arms_and_flies_its_duration(tmp_path) -> None:
    from payload.runner import run

    # GIVEN a camera that gives no event at all (a lens cap), and a 1 s run
    clock = FakeClock(T0)
    src, _ = _quiet_source([], clock, stop_mono_us=5_000_000)
    cfg = load_config(None, ["zenoh.enabled=false", "mavlink.enabled=false",
                             "run.duration_s=1", "frames.enabled=false"])
    # WHEN the payload runs on it
    summary = run(cfg, tmp_path / "quiet.mcap", source=src)
    # THEN it armed and flew the second of stream time, in packages, and says how many
    # quiet batches the camera gave (before: the first slice never came; the run waited
    # for it, unarmed, for as long as the scene stayed quiet)
    assert summary.stream_s >= 0.9 and summary.packages > 0 and summary.events == 0
    assert f"idle_batches {src.counters['idle_batches']}" in summary.to_text()
    assert src.counters["idle_batches"] >= (1_000_000 - MARGIN_US) // TICK_US
