"""Ground-truth sidecar records given to the batches of a stream (``attach_side_records``)."""

from __future__ import annotations

import itertools
import math
from collections.abc import Iterator

import pytest

from payload.errors import CorruptFileError
from payload.events import EventBatch, Sensor, make_events
from payload.records import TelemetrySample, TruthSample
from payload.sources.sidecar import attach_side_records

SENSOR = Sensor(346, 260)


def _batches(*edges_us: int) -> list[EventBatch]:
    """Batches tiling ``[edges[0], edges[-1])``, one event at each batch's start."""
    return [EventBatch(make_events([a], [0], [0], [0]), SENSOR, a, b)
            for a, b in itertools.pairwise(edges_us)]


def _truth(*t_us: int) -> list[TruthSample]:
    return [TruthSample(t, ()) for t in t_us]


def _telemetry(*t_us: int) -> list[TelemetrySample]:
    nan = math.nan
    return [TelemetrySample(t, nan, nan, nan, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0, 0.0, 0.0)
            for t in t_us]


def test_samples_past_the_stream_are_dropped_and_counted() -> None:
    # GIVEN a stream of [10, 30) and samples before, inside and after it
    dropped: dict[str, int] = {}
    out = list(attach_side_records(_batches(10, 20, 30), _truth(0, 15, 29, 30, 31, 90),
                                   _telemetry(5, 25, 40), dropped))
    # THEN the first batch takes those before it, each batch those of its interval
    assert [[s.t_us for s in b.truth] for b in out] == [[0, 15], [29]]
    assert [[s.t_us for s in b.telemetry] for b in out] == [[5], [25]]
    # AND those at or after the stream's end are counted as dropped, as the IMU's are
    # (before, the truth ones vanished without a count)
    assert dropped == {"truth_after_last_event": 3, "telemetry_after_last_event": 1}


def test_nothing_past_the_stream_counts_nothing() -> None:
    dropped = {"truth_after_last_event": 7}  # a previous read's count
    out = list(attach_side_records(_batches(10, 20), _truth(10, 19), [], dropped))
    assert sum(len(b.truth) for b in out) == 2
    assert dropped == {}


def test_an_empty_stream_drops_every_sample_counted() -> None:
    dropped: dict[str, int] = {}
    assert list(attach_side_records([], _truth(1, 2), _telemetry(3), dropped)) == []
    assert dropped == {"truth_after_last_event": 2, "telemetry_after_last_event": 1}


def test_a_stream_ended_by_damage_counts_the_samples_it_never_reached() -> None:
    # GIVEN a file source that delivers [10, 20) and then reports damage
    def damaged() -> Iterator[EventBatch]:
        yield from _batches(10, 20)
        raise CorruptFileError("f.aedat4", 1234, "cut")

    dropped: dict[str, int] = {}
    got: list[EventBatch] = []
    with pytest.raises(CorruptFileError):
        got.extend(attach_side_records(damaged(), _truth(12, 20, 25), [], dropped))
    # THEN the batch before the damage has its sample, the two past it are counted
    assert [[s.t_us for s in b.truth] for b in got] == [[12]]
    assert dropped == {"truth_after_last_event": 2}


def test_a_consumer_that_stops_early_counts_nothing() -> None:
    # a window (run.duration_s, source.max_events) or a stop signal ends the read: the
    # samples past it lie outside the window, not past the stream
    dropped: dict[str, int] = {}
    it = attach_side_records(_batches(10, 20, 30), _truth(15, 25), [], dropped)
    assert [s.t_us for s in next(it).truth] == [15]
    it.close()
    assert dropped == {}
