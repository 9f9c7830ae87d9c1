"""Event-frame kernels agree with their plain-Python twins."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from payload.frames import _kernels as k
from tests.kernels import ref_frames as ref


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), n=st.integers(0, 400), w=st.integers(1, 20),
       h=st.integers(1, 15), sat=st.integers(1, 300), preload=st.booleans())
def test_accumulate_and_colorize_match_reference(seed, n, w, h, sat, preload):
    # GIVEN random events on a small sensor (counters optionally near saturation)
    rng = np.random.default_rng(seed)
    x = rng.integers(0, w, n).astype(np.int16)
    y = rng.integers(0, h, n).astype(np.int16)
    p = rng.integers(0, 2, n).astype(np.uint8)
    start = rng.integers(65530, 65536, (h, w)) if preload else np.zeros((h, w))
    on1, off1 = start.astype(np.uint16), start.astype(np.uint16)
    on2, off2 = on1.copy(), off1.copy()
    # WHEN both versions accumulate and colour them
    k.accumulate(x, y, p, on1, off1)
    ref.accumulate(x, y, p, on2, off2)
    rgb = np.empty((h, w, 3), np.uint8)
    k.colorize(on1, off1, sat, rgb)
    # THEN the counters and the pictures are identical
    np.testing.assert_array_equal(on1, on2)
    np.testing.assert_array_equal(off1, off2)
    np.testing.assert_array_equal(rgb, ref.colorize(on2, off2, sat))


def test_accumulate_reads_strided_event_fields():
    # GIVEN the fields of a structured event array (16-byte stride views)
    from payload.events import make_events
    ev = make_events([0, 1, 2], [1, 1, 2], [0, 0, 1], [1, 1, 0])
    on, off = np.zeros((2, 3), np.uint16), np.zeros((2, 3), np.uint16)
    # WHEN accumulated
    k.accumulate(ev["x"], ev["y"], ev["p"], on, off)
    # THEN counts land at (row y, col x)
    assert on[0, 1] == 2 and off[1, 2] == 1 and on.sum() == 2 and off.sum() == 1


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), n=st.integers(0, 300), i0_frac=st.floats(0, 1),
       t_end=st.integers(-5, 1_100), preload=st.booleans())
def test_accumulate_until_matches_reference(seed, n, i0_frac, t_end, preload):
    # GIVEN sorted random events (as strided fields of a structured array), a start index
    # and a frame end anywhere (before, inside or after the events)
    from payload.events import make_events
    rng = np.random.default_rng(seed)
    w, h = 9, 7
    ev = make_events(np.sort(rng.integers(0, 1_000, n)), rng.integers(0, w, n),
                     rng.integers(0, h, n), rng.integers(0, 2, n))
    i0 = int(i0_frac * n)
    start = rng.integers(65530, 65536, (h, w, 2)) if preload else np.zeros((h, w, 2))
    h1 = start.astype(np.uint16)
    h2 = h1.copy()
    c1, c2 = np.array([3, 4], np.int64), np.array([3, 4], np.int64)
    # WHEN both versions accumulate up to t_end
    j1 = k.accumulate_until(ev["t"], ev["x"], ev["y"], ev["p"], i0, t_end, h1, c1)
    j2 = ref.accumulate_until(ev["t"], ev["x"], ev["y"], ev["p"], i0, t_end, h2, c2)
    # THEN they stop at the same event (the first at or after t_end) with the same counts
    assert j1 == j2 == max(i0, int(np.searchsorted(ev["t"], t_end, side="left")))
    np.testing.assert_array_equal(c1, c2)
    assert c1.sum() - 7 == j1 - i0
    np.testing.assert_array_equal(h1, h2)
    # and the ON plane matches the older two-array kernel on the same events
    on, off = start[:, :, 0].astype(np.uint16), start[:, :, 1].astype(np.uint16)
    k.accumulate(ev["x"][i0:j1], ev["y"][i0:j1], ev["p"][i0:j1], on, off)
    np.testing.assert_array_equal(h1[:, :, 0], on)
    np.testing.assert_array_equal(h1[:, :, 1], off)
