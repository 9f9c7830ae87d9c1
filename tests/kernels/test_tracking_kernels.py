"""The tracking checker's compiled box counter agrees with its plain-Python twin."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from payload.tracking import _kernels as K
from tests.kernels import ref_tracking as ref


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), n=st.integers(0, 400), k=st.integers(0, 6))
def test_count_in_boxes_matches_reference(seed: int, n: int, k: int) -> None:
    rng = np.random.default_rng(seed)
    x = rng.integers(0, 40, n).astype(np.int16)
    y = rng.integers(0, 30, n).astype(np.int16)
    lo = rng.uniform(-5, 35, (k, 2))
    boxes = np.ascontiguousarray(np.hstack([lo, lo + rng.uniform(0, 15, (k, 2))]))
    got = np.zeros(k, dtype=np.int64)
    want = np.zeros(k, dtype=np.int64)
    assert K.count_in_boxes(x, y, boxes, got) == ref.count_in_boxes(x, y, boxes, want)
    assert np.array_equal(got, want)


def test_count_in_boxes_known_answer() -> None:
    x = np.array([5, 6, 9, 10, 3], dtype=np.int16)
    y = np.array([7, 7, 7, 7, 3], dtype=np.int16)
    boxes = np.array([[5.0, 7.0, 10.0, 8.0], [9.5, 0.0, 11.0, 10.0]])  # centres 5.5..9.5 / 9.5..10.5
    counts = np.zeros(2, dtype=np.int64)
    assert K.count_in_boxes(x, y, boxes, counts) == 4
    assert counts.tolist() == [3, 2]


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), n=st.integers(0, 400), k=st.integers(0, 6))
def test_mask_in_boxes_matches_reference(seed: int, n: int, k: int) -> None:
    rng = np.random.default_rng(seed)
    x = rng.integers(0, 40, n).astype(np.int16)
    y = rng.integers(0, 30, n).astype(np.int16)
    lo = rng.uniform(-5, 35, (k, 2))
    boxes = np.ascontiguousarray(np.hstack([lo, lo + rng.uniform(0, 15, (k, 2))]))
    got = np.ones(n, dtype=np.bool_)
    want = np.ones(n, dtype=np.bool_)
    assert K.mask_in_boxes(x, y, boxes, got) == ref.mask_in_boxes(x, y, boxes, want)
    assert np.array_equal(got, want)


def test_mask_in_boxes_known_answer() -> None:
    x = np.array([5, 6, 9, 10, 3], dtype=np.int16)
    y = np.array([7, 7, 7, 7, 3], dtype=np.int16)
    boxes = np.array([[5.0, 7.0, 10.0, 8.0], [9.5, 0.0, 11.0, 10.0]])  # overlapping at x=9
    keep = np.zeros(5, dtype=np.bool_)
    assert K.mask_in_boxes(x, y, boxes, keep) == 4
    assert keep.tolist() == [True, True, True, True, False]
