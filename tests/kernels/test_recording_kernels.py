"""The /events column packing kernel agrees with its plain-Python twin and with numpy."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from payload.events import make_events
from payload.recording import _kernels as k
from tests.kernels import ref_recording as ref


def _outs(n: int) -> tuple[np.ndarray, ...]:
    # garbage-filled, so a byte the kernel forgets to write shows
    return (np.full(n, 0xDEAD, np.uint32), np.full(n, 77, np.int16), np.full(n, 77, np.int16),
            np.full((n + 7) // 8, 0xA5, np.uint8))


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), n=st.integers(0, 200),
       t_base=st.integers(-(2**40), 2**40), neg=st.booleans())
def test_pack_columns_matches_reference_and_numpy(seed, n, t_base, neg):
    # GIVEN sorted events (strided fields of the structured array), negative coordinates too
    rng = np.random.default_rng(seed)
    lo = -300 if neg else 0
    ev = make_events(t_base + np.sort(rng.integers(0, 2**32 - 1, n)),
                     rng.integers(lo, 4096, n), rng.integers(lo, 4096, n), rng.integers(0, 2, n))
    a, b = _outs(n), _outs(n)
    # WHEN both versions pack the columns
    k.pack_columns(ev["t"], ev["x"], ev["y"], ev["p"], t_base, *a)
    ref.pack_columns(ev["t"], ev["x"], ev["y"], ev["p"], t_base, *b)
    # THEN they agree with each other and with the numpy formulation of the format
    for got, want in zip(a, b, strict=True):
        np.testing.assert_array_equal(got, want)
    np.testing.assert_array_equal(a[0], (ev["t"] - t_base).astype(np.uint32))
    np.testing.assert_array_equal(a[1].view(np.uint16), ev["x"].astype("<u2"))
    np.testing.assert_array_equal(a[3], np.packbits(ev["p"] != 0, bitorder="little"))
