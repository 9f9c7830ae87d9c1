"""The corner-track kernel against its plain-Python reference, for the kernel tests."""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

from payload.cornertracks import _kernels as track_k
from tests.kernels import ref_detection as ref


def assert_corner_tracks_match_reference(t: np.ndarray, x: np.ndarray, y: np.ndarray,
                                         p: np.ndarray, w: int, h: int, n_buf: int,
                                         min_nb: int, radius: int, split: bool,
                                         cuts: Iterable[slice] | None = None) -> None:
    """Feed the stream to ``track_corners`` in the calls ``cuts`` (one call when None) and to
    the reference at once: the kept corners and the live tracks must be the same."""
    slots, cap = (2 if split else 1), n_buf + 1
    state = dict(
        csae=np.full((slots, h, w), -(2**62), np.int64),
        fifo=np.full((slots, n_buf), -(2**62), np.int64), fifo_pos=np.zeros((slots, 2), np.int64),
        tid=np.zeros((slots, cap), np.int64), tx=np.zeros((slots, cap), np.int32),
        ty=np.zeros((slots, cap), np.int32), tt=np.zeros((slots, cap), np.int64),
        tn=np.zeros((slots, cap), np.int32), alive=np.zeros((slots, cap), np.bool_),
        next_id=np.ones(1, np.int64))
    kept = np.zeros(t.size, np.bool_)
    for c in (slice(None),) if cuts is None else cuts:
        track_k.track_corners(t[c], x[c], y[c], p[c], split, *state.values(), min_nb, radius,
                              kept[c])
    r = ref.RefCornerTracker(w, h, n_buf, min_nb, radius, split)
    np.testing.assert_array_equal(kept, r.feed(t, x, y, p))
    s, k = np.nonzero(state["alive"])
    got = sorted(zip(state["tid"][s, k].tolist(), state["tx"][s, k].tolist(),
                     state["ty"][s, k].tolist(), state["tt"][s, k].tolist(),
                     state["tn"][s, k].tolist(), (s if split else 0 * s).tolist(), strict=True))
    assert got == r.snapshot()
