"""The /events codec: lossless on any batch, and a clear error on a damaged message."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from payload.events import EventBatch, Sensor, make_events
from payload.recording._event_codec import (
    MAX_SPAN_US,
    EventCodecError,
    decode_batch,
    encode_batch,
    encoded_size,
    split_for_codec,
)


@st.composite
def batches(draw: st.DrawFn) -> EventBatch:
    w = draw(st.integers(1, 4096))
    h = draw(st.integers(1, 4096))
    n = draw(st.integers(0, 300))
    t0 = draw(st.integers(-(2**62), 2**62))
    span = draw(st.integers(1, MAX_SPAN_US))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    t = np.sort(rng.integers(0, span, n)) + t0
    ev = make_events(t, rng.integers(0, w, n), rng.integers(0, h, n), rng.integers(0, 2, n))
    return EventBatch(ev, Sensor(w, h), t0, t0 + span)


@settings(max_examples=200, deadline=None)
@given(batches())
def test_round_trip_is_identical(b: EventBatch) -> None:
    data = encode_batch(b)
    assert len(data) == encoded_size(len(b))
    out = decode_batch(data)
    assert np.array_equal(out.events, b.events)
    assert (out.t_begin_us, out.t_end_us) == (b.t_begin_us, b.t_end_us)
    assert (out.sensor.width_px, out.sensor.height_px) == (b.sensor.width_px, b.sensor.height_px)


def test_size_is_8_125_bytes_per_event_plus_header() -> None:
    ev = make_events(np.arange(800), np.zeros(800), np.zeros(800), np.ones(800))
    assert len(encode_batch(EventBatch(ev, Sensor(10, 10), 0, 800))) == 40 + 8 * 800 + 100


def test_damaged_message_names_what_is_wrong() -> None:
    ev = make_events([1, 2, 3], [0, 1, 2], [0, 0, 0], [1, 0, 1])
    data = encode_batch(EventBatch(ev, Sensor(4, 4), 0, 4))
    with pytest.raises(EventCodecError, match="bad magic"):
        decode_batch(b"XXXX" + data[4:])
    with pytest.raises(EventCodecError, match="header says 3 events"):
        decode_batch(data[:-1])
    with pytest.raises(EventCodecError, match="shorter than"):
        decode_batch(data[:10])


def test_long_batches_are_split_into_contiguous_parts() -> None:
    t = np.array([0, 5, MAX_SPAN_US + 10, 2 * MAX_SPAN_US + 50], dtype=np.int64)
    ev = make_events(t, [0, 1, 2, 3], [0, 0, 0, 0], [1, 1, 0, 0])
    b = EventBatch(ev, Sensor(4, 4), 0, int(t[-1]) + 1)
    with pytest.raises(ValueError, match="split it first"):
        encode_batch(b)
    parts = split_for_codec(b)
    assert [len(p) for p in parts] == [2, 1, 1]
    assert parts[0].t_begin_us == 0 and parts[-1].t_end_us == b.t_end_us
    assert all(p.t_end_us == q.t_begin_us for p, q in itertools.pairwise(parts))
    back = [decode_batch(encode_batch(p)).events for p in parts]
    assert np.array_equal(np.concatenate([x["t"] for x in back]), t)
