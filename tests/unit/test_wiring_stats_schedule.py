"""When ``Delivery`` writes the stats/health records: once per ``stats_period_s`` of stream
time, or of wall time while the stream runs slower than real time."""

from __future__ import annotations

import types
from types import SimpleNamespace
from typing import Any

import pytest

import payload.runner as runner
from payload.runner import Delivery

PERIOD_US = 1_000_000


class _Clock:
    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


def _delivery(monkeypatch: pytest.MonkeyPatch, clock: _Clock) -> tuple[Delivery, list[int]]:
    fake_time = types.ModuleType("time")
    fake_time.__dict__.update(runner.time.__dict__)
    fake_time.monotonic = clock  # type: ignore[attr-defined]
    monkeypatch.setattr(runner, "time", fake_time)
    records: list[int] = []
    pipeline: Any = SimpleNamespace(meter=SimpleNamespace(rate_hz=0.0),
                                    control=SimpleNamespace(discard=0.0), stats=list)
    sinks: Any = SimpleNamespace(
        mavlink=None, on_package=lambda *a: None, snapshots=list,
        on_health=lambda t_us, *a, **k: records.append(t_us))
    pacer: Any = SimpleNamespace(due_wall=lambda t: None, lag_s=0.0, max_lag_s=0.0)
    summary: Any = SimpleNamespace(packages=0, events_processed=0, detections=0,
                                   confirmed_tracks=set(), geolocated_tracks=set())
    delivery = Delivery(pipeline, sinks, None, pacer, PERIOD_US / 1e6, summary)
    delivery.before_feed(SimpleNamespace(t_begin_us=0, telemetry=()))  # type: ignore[arg-type]
    return delivery, records


def _feed(delivery: Delivery, clock: _Clock, t0_us: int, t1_us: int, wall_s: float) -> None:
    """10 ms packages over [t0, t1), each taking ``wall_s`` of wall time."""
    for t in range(t0_us, t1_us, 10_000):
        clock.now += wall_s
        r: Any = SimpleNamespace(package=_Pkg(t + 10_000), busy_ns=1000, detections=[],
                                 tracks=[], messages=[])
        delivery.deliver([r])


class _Pkg:
    def __init__(self, t_end_us: int) -> None:
        self.t_end_us = t_end_us
        self.telemetry = ()

    def __len__(self) -> int:
        return 0


def test_a_gap_in_the_stream_gives_one_record_not_two(monkeypatch: pytest.MonkeyPatch) -> None:
    clock = _Clock()
    delivery, records = _delivery(monkeypatch, clock)
    # GIVEN a stream faster than real time with a 3.5 s gap after 1.5 s
    _feed(delivery, clock, 0, 1_500_000, 0.001)
    _feed(delivery, clock, 5_000_000, 5_500_000, 0.001)
    # THEN one record after the gap (before: a second one on the very next package)
    assert records == [1_000_000, 5_010_000]


def test_a_fast_stretch_after_a_slow_one_keeps_its_records_each_second(
        monkeypatch: pytest.MonkeyPatch) -> None:
    clock = _Clock()
    delivery, records = _delivery(monkeypatch, clock)
    # GIVEN 2 s of stream at 0.4x real time (records by wall time), then 4 s at 10x
    _feed(delivery, clock, 0, 2_000_000, 0.025)
    n_slow = len(records)
    assert n_slow == 5
    _feed(delivery, clock, 2_000_000, 6_000_000, 0.001)
    # THEN the fast stretch has its record every second of stream (before: none until 6 s,
    # each wall-time record had pushed the stream-time one a second further)
    fast = records[n_slow:]
    assert fast == [3_000_000, 4_000_000, 5_000_000, 6_000_000]
