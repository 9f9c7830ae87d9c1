"""The detection gate's compiled helpers (box components, polarity counts, gyro integration)
agree with their numpy twins."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from payload._imu_kernels import integrate_gyro
from payload.clustering._gate_kernels import box_components, box_polarity_counts
from payload.clustering._gate_merge import rows16 as _rows16
from payload.events import make_events
from tests.kernels import ref_gate as ref


@settings(max_examples=100, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), n=st.integers(0, 25), gap=st.sampled_from([0.0, 2.0, 6.5]),
       degenerate=st.booleans())
def test_box_components_match_reference(seed: int, n: int, gap: float, degenerate: bool) -> None:
    rng = np.random.default_rng(seed)
    lo = rng.uniform(0, 100, (n, 2))
    size = rng.uniform(0, 15, (n, 2))
    if degenerate:  # zero-width boxes that touch nothing, not even themselves, at gap 0
        size[rng.random(n) < 0.3, 0] = 0.0
    boxes = np.ascontiguousarray(np.hstack([lo, lo + size]))
    np.testing.assert_array_equal(box_components(boxes, gap), ref.box_components(boxes, gap))


def test_box_components_known_answer() -> None:
    boxes = np.array([[0.0, 0.0, 5.0, 5.0], [20.0, 0.0, 25.0, 5.0], [6.0, 0.0, 19.0, 5.0],
                      [50.0, 50.0, 55.0, 55.0]])
    # 0 and 1 are joined through 2 only when the 1 px gaps count
    assert box_components(boxes, 0.0).tolist() == [0, 1, 2, 3]
    assert box_components(boxes, 1.5).tolist() == [0, 0, 0, 3]


@settings(max_examples=100, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), n=st.integers(0, 400), m=st.integers(0, 8))
def test_box_polarity_counts_match_reference(seed: int, n: int, m: int) -> None:
    rng = np.random.default_rng(seed)
    x = rng.integers(0, 60, n).astype(np.int16)
    y = rng.integers(0, 40, n).astype(np.int16)
    p = rng.integers(0, 2, n).astype(np.uint8)
    lo = rng.uniform(-5, 55, (m, 2)).round(1)
    boxes = np.ascontiguousarray(np.hstack([lo, lo + rng.uniform(0, 20, (m, 2)).round(1)]))
    out = np.full((m, 2), -7, np.int64)
    box_polarity_counts(_rows16(make_events(np.zeros(n), x, y, p)), boxes, out)
    np.testing.assert_array_equal(out, ref.box_polarity_counts(x, y, p, boxes))


def test_box_polarity_counts_known_answer() -> None:
    x = np.array([1, 2, 3, 10, 10], np.int16)
    y = np.array([1, 1, 1, 5, 6], np.int16)
    p = np.array([1, 0, 1, 1, 1], np.uint8)
    boxes = np.array([[0.0, 0.0, 3.0, 3.0], [0.0, 0.0, 11.0, 6.0]])
    out = np.zeros((2, 2), np.int64)
    box_polarity_counts(_rows16(make_events(np.zeros(5), x, y, p)), boxes, out)
    # x = 3 is outside the first box (exclusive edge), y = 6 outside the second
    assert out.tolist() == [[1, 1], [3, 1]]


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), n=st.integers(0, 60),
       rate=st.sampled_from([0.01, 1.0, 20.0]))
def test_integrate_gyro_matches_reference(seed: int, n: int, rate: float) -> None:
    rng = np.random.default_rng(seed)
    t = np.cumsum(rng.integers(100, 3000, n)).astype(np.int64) + 1000
    w = rng.normal(0, rate, (n, 3))
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    r0 = q * np.sign(np.linalg.det(q))  # a proper rotation
    out = np.empty((n, 3, 3))
    integrate_gyro(t, w, r0, 500, out)
    np.testing.assert_allclose(out, ref.integrate_gyro(t, w, r0, 500), atol=1e-9)
    for r in out:
        np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-12)


def test_integrate_gyro_known_answer_a_constant_pan() -> None:
    # 1 kHz at 0.5 rad/s about the camera's y axis for 1 s: a 0.5 rad turn about y
    t = np.arange(1, 1001, dtype=np.int64) * 1000
    w = np.tile([0.0, 0.5, 0.0], (1000, 1))
    out = np.empty((1000, 3, 3))
    integrate_gyro(t, w, np.eye(3), 0, out)
    c, s = np.cos(0.5), np.sin(0.5)
    np.testing.assert_allclose(out[-1], [[c, 0, s], [0, 1, 0], [-s, 0, c]], atol=1e-12)
