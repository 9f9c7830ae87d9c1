"""The detection gate's compiled box-component labelling agrees with its numpy twin."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from payload.clustering._gate_kernels import box_components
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
