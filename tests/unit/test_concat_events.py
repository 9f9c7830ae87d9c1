"""``concat_events`` against ``np.concatenate`` of each field: contiguous parts go as whole
records (bytes), strided views and other layouts field by field; the result is always
``EVENT_DTYPE``."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from payload.events import EVENT_DTYPE, concat_events, make_events


def _part(rng: np.random.Generator, n: int) -> np.ndarray:
    return make_events(np.sort(rng.integers(0, 10**9, n)), rng.integers(0, 1280, n),
                       rng.integers(0, 720, n), rng.integers(0, 2, n))


@settings(max_examples=50, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 300), st.sampled_from(["plain", "strided", "packed"])),
                max_size=6), st.integers(0, 2**32 - 1))
def test_concat_matches_fieldwise_concatenate(parts_spec: list, seed: int) -> None:
    rng = np.random.default_rng(seed)
    parts = []
    for n, kind in parts_spec:
        p = _part(rng, 2 * n)
        if kind == "strided":
            p = p[::2]
        elif kind == "packed":  # the same fields without the padding
            p = p[["t", "x", "y", "p"]].astype(np.dtype([("t", "<i8"), ("x", "<i2"),
                                                         ("y", "<i2"), ("p", "u1")]))
        else:
            p = p[:n]
        parts.append(p)
    out = concat_events(parts)
    assert out.dtype == EVENT_DTYPE
    for f in ("t", "x", "y", "p"):
        want = (np.concatenate([p[f] for p in parts]) if parts
                else np.empty(0, EVENT_DTYPE[f]))
        np.testing.assert_array_equal(out[f], want)
