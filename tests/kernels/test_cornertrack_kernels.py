"""The corner-track stage's end-of-package kernel agrees with its numpy twin."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from payload.cornertracks import _kernels as K
from payload.cornertracks.tracker import TRACK_DTYPE
from tests.kernels import ref_cornertracks as ref


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), slots=st.integers(1, 2), cap=st.integers(1, 40),
       p_alive=st.floats(0.0, 1.0), split=st.booleans())
def test_expire_and_snapshot_matches_reference(seed: int, slots: int, cap: int,
                                               p_alive: float, split: bool) -> None:
    rng = np.random.default_rng(seed)
    tid = rng.permutation(10 * slots * cap)[:slots * cap].reshape(slots, cap).astype(np.int64)
    tx = rng.integers(0, 346, (slots, cap)).astype(np.int32)
    ty = rng.integers(0, 260, (slots, cap)).astype(np.int32)
    tt = rng.integers(0, 1_000_000, (slots, cap)).astype(np.int64)
    tn = rng.integers(1, 50, (slots, cap)).astype(np.int32)
    alive = rng.random((slots, cap)) < p_alive
    min_t_us = int(rng.integers(0, 1_000_000))
    alive_ref = alive.copy()
    want, want_expired = ref.expire_and_snapshot(tid, tx, ty, tt, tn, alive_ref, split, min_t_us)
    out = np.empty(slots * cap, TRACK_DTYPE)
    n, n_expired = K.expire_and_snapshot(tid, tx, ty, tt, tn, alive, split, min_t_us, out)
    assert (n, n_expired) == (len(want), want_expired)
    assert out[:n].tobytes() == want.tobytes()
    assert np.array_equal(alive, alive_ref)


def test_expire_and_snapshot_known_answer() -> None:
    tid = np.array([[7, 3, 5]], np.int64)
    txy = np.array([[10, 20, 30]], np.int32)
    tt = np.array([[100, 50, 300]], np.int64)
    tn = np.array([[1, 2, 3]], np.int32)
    alive = np.array([[True, True, True]])
    out = np.empty(3, TRACK_DTYPE)
    n, n_expired = K.expire_and_snapshot(tid, txy, txy, tt, tn, alive, False, 80, out)
    assert (n, n_expired) == (2, 1)  # id 3 (t 50 < 80) expires
    assert out[:n]["id"].tolist() == [5, 7]  # sorted by id
    assert out[:n]["x"].tolist() == [30, 10]
    assert alive.tolist() == [[True, False, True]]
