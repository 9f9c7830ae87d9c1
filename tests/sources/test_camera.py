"""Live camera source: no camera -> clear error; disconnect -> counted, re-opened, run goes on.

No camera is attached to the test machines, so the disconnect path uses an injected fake
device (the only fake here); the no-camera error runs the real dv-processing discovery.
"""

from __future__ import annotations

import itertools
import logging

import numpy as np
import pytest

from payload.config import load_config
from payload.config.schema import CameraConfig
from payload.errors import CameraError
from payload.events import make_events
from payload.sources.camera import CameraSource
from tests.conftest import REPO_ROOT
from tests.sources._helpers import run_camera


def test_no_camera_gives_camera_error() -> None:
    pytest.importorskip("dv_processing")
    import dv_processing as dv

    if dv.io.camera.discover():
        pytest.skip("a camera is attached")
    with pytest.raises(CameraError, match="no event camera found"):
        CameraSource(CameraConfig())


def test_drone_config_loads() -> None:
    cfg = load_config(REPO_ROOT / "configs" / "davis346_drone.toml")
    assert cfg.source.kind.value == "camera"
    assert (cfg.camera.bias_on_coarse, cfg.camera.hw_background_activity_us) == (6, 2000)


class FakeDevice:
    """Plays a list of packets; an Exception instance in the list is raised on read."""

    def __init__(self, packets: list, name: str = "FAKE346", size: tuple[int, int] = (346, 260)):
        self.packets = list(packets)
        self.name = name
        self.width_px, self.height_px = size
        self.closed = False

    def read(self):
        if not self.packets:
            return None
        item = self.packets.pop(0)
        if isinstance(item, Exception):
            raise item
        return item

    def is_running(self) -> bool:
        return True

    def close(self) -> None:
        self.closed = True


def packet(t0: int, n: int = 5):
    t = t0 + np.arange(n) * 10
    return make_events(t, np.arange(n), np.arange(n), np.arange(n) % 2)


def test_disconnect_is_counted_and_reopened(caplog: pytest.LogCaptureFixture) -> None:
    first = FakeDevice([packet(1000), packet(2000), RuntimeError("USB transfer failed")])
    second = FakeDevice([packet(2500), packet(9000)])  # 2500.. partly before the outage end
    opens = [first, CameraError("not yet"), second]

    def factory(cfg: CameraConfig):
        item = opens.pop(0)
        if isinstance(item, Exception):
            raise item
        return item

    clock = iter([5000, 8000, 10**9])
    sleeps: list[float] = []
    cfg = CameraConfig(reconnect_initial_s=0.5, reconnect_max_s=0.8)
    src = CameraSource(cfg, device_factory=factory, clock_us=lambda: next(clock),
                       sleep=sleeps.append)
    assert (src.sensor.width_px, src.sensor.height_px) == (346, 260)
    batches = []
    with caplog.at_level(logging.WARNING, logger="payload.sources.camera"):
        for b in src:
            b.validate()
            batches.append(b)
            if len(b) and int(b.events["t"][-1]) >= 9000:
                src.close()
    # gap-free stream time across the outage
    for a, b in itertools.pairwise(batches):
        assert b.t_begin_us == a.t_end_us
    assert [len(b) for b in batches] == [5, 5, 0, 0, 5]
    assert (batches[2].t_begin_us, batches[2].t_end_us) == (2041, 5000)
    assert src.counters == {"disconnects": 1, "reopen_attempts": 2, "reopens": 1,
                            "stale_after_reopen": 5, "clock_steps": 0, "tied_events_moved": 0,
                            "idle_batches": 0, "stale_after_idle": 0}
    assert sleeps[:2] == [0.5, 0.8]  # doubled, capped at reconnect_max_s
    assert first.closed
    assert any("disconnected" in r.message for r in caplog.records)
    assert any("re-opened" in r.message for r in caplog.records)


def test_a_packet_starting_at_the_previous_packets_last_timestamp_loses_nothing() -> None:
    # GIVEN two packets cut inside a run of events sharing t = 1040 (12 Mev/s is 12 events a
    # µs: the driver's packet size cuts such runs)
    first = make_events([1000, 1020, 1040, 1040], [1, 2, 3, 4], [1, 1, 1, 1], [1, 0, 1, 0])
    second = make_events([1040, 1040, 1060], [5, 6, 7], [1, 1, 1], [1, 1, 0])
    src = CameraSource(CameraConfig(), device_factory=lambda cfg: FakeDevice([first, second]),
                       sleep=lambda s: None)
    # WHEN both are read
    out = run_camera(src, 2)
    # THEN the two tied events of the second packet are delivered (1 µs on, in its batch),
    # not dropped as stale, and the move is counted
    assert [len(b) for b in out if len(b)] == [4, 3]
    assert out[1].events["t"].tolist() == [1041, 1041, 1060]
    assert src.counters["stale_after_reopen"] == 0
    assert src.counters["tied_events_moved"] == 2


def test_gives_up_after_max_attempts() -> None:
    devices: list = [FakeDevice([RuntimeError("gone")])]

    def factory(cfg: CameraConfig):
        if devices:
            return devices.pop(0)
        raise CameraError("no event camera found")

    src = CameraSource(CameraConfig(reconnect_max_attempts=3), device_factory=factory,
                       clock_us=lambda: 0, sleep=lambda s: None)
    with pytest.raises(CameraError, match="after 3 attempts"):
        list(src)
    assert src.counters["disconnects"] == 1 and src.counters["reopen_attempts"] == 3


class FakeClock:
    """Wall and monotonic µs that tests move by hand."""

    def __init__(self, wall_us: int) -> None:
        self.wall = wall_us
        self.mono = 0

    def advance(self, us: int) -> None:
        self.wall += us
        self.mono += us


def _clocked_source(packets: list, clock: FakeClock, then: list | None = None,
                    wall_step_on_sleep_us: int = 0) -> CameraSource:
    """A camera whose device plays ``packets`` while ``clock`` advances 1 ms per read; a
    RuntimeError in the list disconnects it and ``then`` is the re-opened device. Each
    back-off sleep advances both clocks, and the wall clock by ``wall_step_on_sleep_us``
    more (a host clock step during the outage)."""
    devices = [_TickingDevice(packets, clock)]
    if then is not None:
        devices.append(_TickingDevice(then, clock))

    def sleep(s: float) -> None:
        clock.advance(int(s * 1e6))
        clock.wall += wall_step_on_sleep_us

    return CameraSource(CameraConfig(reconnect_initial_s=0.5), device_factory=lambda c:
                        devices.pop(0), clock_us=lambda: clock.wall,
                        monotonic_us=lambda: clock.mono, sleep=sleep)


class _TickingDevice(FakeDevice):
    def __init__(self, packets: list, clock: FakeClock) -> None:
        super().__init__(packets)
        self.clock = clock

    def read(self):
        self.clock.advance(1000)
        return super().read()


def test_a_device_clock_reset_continues_the_stream_instead_of_dropping_everything() -> None:
    # GIVEN a camera whose timestamps jump back by an hour (a timestamp reset, or a re-open
    # after the host clock was stepped back)
    t0 = 1_700_000_000_000_000
    clock = FakeClock(t0)
    hour = 3_600_000_000
    packets = [packet(t0 + 1000), packet(t0 + 2000), packet(t0 + 3000 - hour),
               packet(t0 + 4000 - hour)]
    src = _clocked_source(packets, clock)
    out = run_camera(src, 4)
    # THEN no event is dropped as stale and time stays within a second of the monotonic clock
    assert sum(len(b) for b in out) == 20
    assert src.counters["stale_after_reopen"] == 0 and src.counters["clock_steps"] == 1
    assert out[-1].t_end_us - out[0].t_begin_us < 10_000


def test_a_clock_jump_ahead_does_not_make_an_hour_long_batch() -> None:
    t0 = 1_700_000_000_000_000
    clock = FakeClock(t0)
    hour = 3_600_000_000
    src = _clocked_source([packet(t0 + 1000), packet(t0 + 2000 + hour),
                           packet(t0 + 3000 + hour)], clock)
    out = run_camera(src, 3)
    assert src.counters["clock_steps"] == 1
    assert max(b.span_us for b in out) < 10_000 and sum(len(b) for b in out) == 15


@pytest.mark.parametrize("step_days", [1, -1])
def test_an_outage_while_the_wall_clock_steps_follows_the_monotonic_clock(
        step_days: int) -> None:
    # GIVEN a camera lost for ~0.5 s while NTP steps the host clock a day ahead (or back);
    # the re-opened camera is aligned to the new wall clock
    t0 = 1_700_000_000_000_000
    day = 86_400_000_000 * step_days
    clock = FakeClock(t0)
    first = [packet(t0 + 1000), RuntimeError("USB transfer failed")]
    src = _clocked_source(first, clock, then=[packet(t0 + day + 600_000)],
                          wall_step_on_sleep_us=day)
    out = run_camera(src, 2)
    # THEN the outage's empty batches span the ~0.5 s that passed, not a day (nor stop),
    # and the re-opened camera's events continue the stream
    assert out[-1].t_end_us - out[0].t_begin_us < 2_000_000
    assert any(len(b) == 0 and b.span_us > 0 for b in out)  # the outage kept ticking
    assert sum(len(b) for b in out) == 10 and src.counters["clock_steps"] == 1


def test_a_lost_camera_is_reported_degraded_and_recovered_by_the_run(tmp_path) -> None:
    from payload.config import load_config
    from payload.runner import run

    # GIVEN a camera that streams for 2 s, is lost for ~5 s (re-opens failing), then comes
    # back for 10 s (a recovery is announced at most 10 s after the degradation: the
    # alerts' min_repeat_us); 20 ms of device time per read, the clocks moved by the reads
    # and the back-off
    t0 = 1_700_000_000_000_000
    clock = FakeClock(t0)

    class _Device(FakeDevice):
        def read(self):
            clock.advance(20_000)
            return super().read()

    def packets(start_us: int, n: int) -> list:
        return [packet(start_us + i * 20_000, 50) for i in range(n)]

    first = _Device([*packets(t0 + 20_000, 100), RuntimeError("USB transfer failed")])
    opens: list = [first, *[CameraError("not yet")] * 6]

    def factory(cfg: CameraConfig):
        if opens:
            item = opens.pop(0)
            if isinstance(item, Exception):
                raise item
            return item
        return _Device(packets(clock.wall + 20_000, 500))

    def sleep(s: float) -> None:
        clock.advance(int(s * 1e6))

    src = CameraSource(CameraConfig(reconnect_initial_s=0.5, reconnect_max_s=1.0),
                       device_factory=factory, clock_us=lambda: clock.wall,
                       monotonic_us=lambda: clock.mono, sleep=sleep)
    cfg = load_config(None, ["zenoh.enabled=false", "mavlink.enabled=false",
                             "run.duration_s=17", "frames.enabled=false"])
    # WHEN the payload runs on it
    summary = run(cfg, tmp_path / "cam.mcap", source=src)
    # THEN the operator is told the camera was lost, and that it came back (before: the
    # health reports said camera "none" throughout and no alert was raised)
    degraded = [a for a in summary.alerts if "degraded" in a.lower() and "camera" in a.lower()]
    recovered = [a for a in summary.alerts if "recovered: camera" in a.lower()]
    assert degraded and recovered, (summary.alerts, summary.stream_s, summary.events, src.counters)
    assert src.counters["disconnects"] == 1 and src.counters["reopens"] == 1
    # and the summary on screen says what the camera went through
    assert "disconnects 1, reopen_attempts 7, reopens 1" in summary.to_text()
    # and the outage took the ~5.5 s of the back-off, not more: the re-opened camera's
    # events came within the 17 s (before this test: outage time ran away, quadratically)
    assert summary.events > 5000


def test_events_the_device_filter_removed_are_counted_across_reopens() -> None:
    first = FakeDevice([packet(1000), RuntimeError("gone")])
    first.filtered_events = 7  # as DvCamera counts what dv's noise filter removed
    second = FakeDevice([packet(2_000_000)])
    second.filtered_events = 5
    devices = [first, second]
    src = CameraSource(CameraConfig(reconnect_initial_s=0.5), device_factory=lambda c:
                       devices.pop(0), clock_us=lambda: 1_000_000, sleep=lambda s: None)
    for b in src:
        if len(b) and int(b.events["t"][0]) >= 2_000_000:
            break
    snap = src.snapshot()
    assert snap is not None and snap["dropped"]["noise_filter"] == 12
    assert snap["gauges"]["disconnects"] == 1
