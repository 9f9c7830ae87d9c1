"""The run's time / count window over a source (``payload.sources.factory.window``)."""

from __future__ import annotations

import numpy as np
import pytest

from payload.events import EVENT_DTYPE, EventArray, EventBatch, Sensor, concat_events, make_events
from payload.imu import IMU_DTYPE
from payload.records import TruthSample
from payload.sources.factory import window
from tests.conftest import batches_of

SENSOR = Sensor(346, 260)


def _events(t_us: list[int]) -> EventArray:
    n = len(t_us)
    return make_events(np.asarray(t_us), np.arange(n) % 346, np.zeros(n), np.zeros(n))


def _covered(out: list[EventBatch], ev: EventArray) -> EventArray:
    """The events of ``ev`` inside the intervals ``out`` says it covers."""
    t = ev["t"]
    keep = np.zeros(len(ev), bool)
    for b in out:
        keep |= (t >= b.t_begin_us) & (t < b.t_end_us)
    return ev[keep]


def _all(out: list[EventBatch]) -> EventArray:
    return concat_events([b.events for b in out]) if out else np.empty(0, EVENT_DTYPE)


def test_a_count_cut_inside_a_tie_keeps_every_event_of_that_timestamp() -> None:
    # GIVEN three events at t = 12 us, and a count that falls on the second of them
    ev = _events([10, 11, 12, 12, 12, 13, 14])
    # WHEN the window cuts at 4 events
    out = list(window([EventBatch(ev, SENSOR, 10, 15)], max_events=4))
    # THEN the stream ends after t = 12 (exclusive end 13) with all three events of t = 12:
    # the batch says it covers [10, 13), so it holds every event of it (the count exceeded by
    # the tie; before, one event of t = 12 was dropped, uncounted, inside the interval)
    assert [(b.t_begin_us, b.t_end_us) for b in out] == [(10, 13)]
    np.testing.assert_array_equal(out[0].events["t"], [10, 11, 12, 12, 12])


def test_a_count_that_ends_a_tie_exactly_is_met_exactly() -> None:
    ev = _events([10, 11, 12, 12, 12, 13, 14])
    out = list(window([EventBatch(ev, SENSOR, 10, 15)], max_events=5))
    assert (out[-1].t_end_us, len(_all(out))) == (13, 5)


@pytest.mark.parametrize("max_events", [1, 2, 7, 8, 9, 33, 64, 299, 300, 301, 10_000])
def test_count_windows_over_batches_with_ties_cover_their_intervals_whole(max_events: int) -> None:
    # GIVEN 300 events in 40 us (about 7 per microsecond) cut into 4 us batches
    rng = np.random.default_rng(3)
    ev = _events(sorted(rng.integers(1_000, 1_040, 300).tolist()))
    out = list(window(batches_of(ev, SENSOR, 4), max_events=max_events))
    got = _all(out)
    for b in out:
        b.validate()
    # THEN every event of each batch's interval is in it, and no other
    np.testing.assert_array_equal(got, _covered(out, ev))
    # AND the window holds max_events events, plus the rest of the last one's tie
    n = min(max_events, len(ev))
    assert len(got) >= n
    t_last = int(ev["t"][n - 1])
    assert len(got) == int((ev["t"] <= t_last).sum())
    assert out[-1].t_end_us == (t_last + 1 if max_events <= len(ev) else 1_040)


def test_a_count_cut_after_a_start_and_with_a_duration() -> None:
    ev = _events(list(range(100, 200)) * 2)  # two events every microsecond
    ev = ev[np.argsort(ev["t"], kind="stable")]
    batches = batches_of(ev, SENSOR, 10)
    # the 5th event after t0 + 20 is the first of t = 122: its twin stays
    out = list(window(batches, start_us=20, max_events=5))
    assert (out[0].t_begin_us, out[-1].t_end_us, len(_all(out))) == (120, 123, 6)
    # a duration that ends before the count reaches it
    out = list(window(batches, start_us=20, duration_us=2, max_events=5))
    assert (out[0].t_begin_us, out[-1].t_end_us, len(_all(out))) == (120, 122, 4)


def test_a_count_cut_in_the_first_batch_keeps_its_records_from_before_the_stream() -> None:
    # GIVEN a first batch holding truth and IMU from before its first event (a sidecar's and
    # a reader's first batch do), and some inside it
    ev = _events([10, 11, 12, 13, 14])
    imu = np.zeros(3, IMU_DTYPE)
    imu["t"] = [2, 11, 14]
    first = EventBatch(ev, SENSOR, 10, 15, (TruthSample(0, ()), TruthSample(12, ()),
                                            TruthSample(13, ())), (), imu)
    # WHEN the count cuts it after t = 12
    (b,) = window([first], max_events=3)
    # THEN the records up to the cut stay, those before the stream included
    assert [s.t_us for s in b.truth] == [0, 12]
    np.testing.assert_array_equal(b.imu["t"], [2, 11])
    # AND a start offset cuts them away as before: they lie before the window
    (b,) = window([first], start_us=2, max_events=2)
    assert (b.t_begin_us, b.t_end_us, [s.t_us for s in b.truth]) == (12, 14, [12, 13])
    assert len(b.imu) == 0
