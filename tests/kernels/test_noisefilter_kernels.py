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
    k = K.ba_filter(t, x, y, padded, window_us, support, keep)
    expected = ref.ba_filter(t, x, y, plain, window_us, support)
    # THEN the same events are kept, and the maps agree (the border never fires)
    np.testing.assert_array_equal(keep, expected)
    assert k == int(expected.sum())
    np.testing.assert_array_equal(padded[1:-1, 1:-1], plain)
    assert (padded[0] == _NEVER).all() and (padded[-1] == _NEVER).all()
