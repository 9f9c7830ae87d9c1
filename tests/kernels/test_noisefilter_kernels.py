"""The compiled background-activity filter agrees with its plain-Python twin."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from payload.noisefilter import _kernels as K
from tests.kernels import ref_noisefilter as ref

_NEVER = -(2**62)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), n=st.integers(0, 800), window_us=st.integers(100, 20_000),
       support=st.integers(1, 8), w=st.integers(1, 12), h=st.integers(1, 9))
def test_ba_kernel_matches_reference(seed, n, window_us, support, w, h):
    # GIVEN random events on a small sensor (borders and corners are hit often)
    rng = np.random.default_rng(seed)
    t = np.sort(rng.integers(0, 50_000, n)).astype(np.int64)
    x = rng.integers(0, w, n).astype(np.int16)
    y = rng.integers(0, h, n).astype(np.int16)
    padded = np.full((h + 2, w + 2), _NEVER, np.int64)
    plain = np.full((h, w), _NEVER, np.int64)
    keep = np.zeros(n, np.bool_)
    # WHEN both filter them
    k, n_off = K.ba_filter(t, x, y, padded, window_us, support, keep)
    expected = ref.ba_filter(t, x, y, plain, window_us, support)
    # THEN the same events are kept, and the maps agree (the border never fires)
    np.testing.assert_array_equal(keep, expected)
    assert k == int(expected.sum()) and n_off == 0
    np.testing.assert_array_equal(padded[1:-1, 1:-1], plain)
    assert (padded[0] == _NEVER).all() and (padded[-1] == _NEVER).all()


def test_ba_kernel_matches_reference_near_the_int64_limit():
    # GIVEN timestamps just past 2^62 (an epoch-based or offset clock): "never fired" is
    # -2^62, so t - last no longer fits in int64
    t = np.array([2**62 + 5, 2**62 + 100, 2**62 + 30_000], np.int64)
    x = np.array([2, 3, 6], np.int16)
    y = np.array([2, 2, 2], np.int16)
    padded = np.full((7, 10), _NEVER, np.int64)
    plain = np.full((5, 8), _NEVER, np.int64)
    keep = np.zeros(3, np.bool_)
    # WHEN both filter them with a 10 ms window
    K.ba_filter(t, x, y, padded, 10_000, 1, keep)
    expected = ref.ba_filter(t, x, y, plain, 10_000, 1)
    # THEN the first (nothing fired) and the last (no neighbour) are dropped, the second
    # has the first as its neighbour, in both
    assert keep.tolist() == [False, True, False]
    np.testing.assert_array_equal(keep, expected)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), n=st.integers(0, 400), w=st.integers(1, 10),
       h=st.integers(1, 8))
def test_ba_kernel_skips_events_off_the_sensor(seed, n, w, h):
    # GIVEN a stream with events on the sensor and off it, up to 3 px past every edge
    # (x = -1, x = width, y = height + 1, ...)
    rng = np.random.default_rng(seed)
    t = np.sort(rng.integers(0, 30_000, n)).astype(np.int64)
    x = rng.integers(-3, w + 3, n)
    y = rng.integers(-3, h + 3, n)
    off = (x < 0) | (x >= w) | (y < 0) | (y >= h)
    # the map is the middle of a larger buffer: rows above and below it are not the
    # kernel's to write
    buf = np.full((h + 2 + 8, w + 2), _NEVER, np.int64)
    padded = buf[4:4 + h + 2]
    keep = np.ones(n, np.bool_)
    # WHEN filtered
    k, n_off = K.ba_filter(t, x.astype(np.int16), y.astype(np.int16), padded, 5_000, 1, keep)
    # THEN the off-sensor events are counted, not kept, and stamp nothing: the on-sensor
    # events are filtered exactly as if they were alone (the reference on them only)
    plain = np.full((h, w), _NEVER, np.int64)
    on = ~off
    expected = ref.ba_filter(t[on], x[on].astype(np.int16), y[on].astype(np.int16), plain,
                             5_000, 1)
    assert n_off == int(off.sum())
    assert not keep[off].any()
    np.testing.assert_array_equal(keep[on], expected)
    assert k == int(expected.sum())
    np.testing.assert_array_equal(padded[1:-1, 1:-1], plain)
    rest = buf.copy()
    rest[5:5 + h, 1:-1] = _NEVER
    assert (rest == _NEVER).all()  # neither the border nor the memory around the map fired


def test_ba_kernel_skips_events_at_the_int16_extremes():
    # GIVEN events at x, y = -32768 and 32767 (a corrupt packet) among two neighbours
    t = np.array([0, 1, 2, 3, 4], np.int64)
    x = np.array([2, 32767, -32768, 3, 2], np.int16)
    y = np.array([2, 2, 2, -32768, 3], np.int16)
    padded = np.full((7, 10), _NEVER, np.int64)
    keep = np.ones(5, np.bool_)
    # WHEN filtered, THEN the three off the sensor are skipped and the neighbours see only
    # each other
    assert K.ba_filter(t, x, y, padded, 10_000, 1, keep) == (1, 3)
    assert keep.tolist() == [False, False, False, False, True]
    assert (padded != _NEVER).sum() == 2
