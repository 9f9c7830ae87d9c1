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
