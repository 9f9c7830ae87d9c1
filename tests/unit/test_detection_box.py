"""A detection's spread and the object's box made from it (``payload.detection``)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from payload.detection import Detection, compact_box, pooled_spread


def of_pixels(xs: list[int], ys: list[int], cid: int = 1) -> Detection:
    """A detection of events at pixels (xs[i], ys[i]), as the clusterer makes it."""
    x, y = np.asarray(xs, float), np.asarray(ys, float)
    return Detection(1_000, (x.min(), y.min(), x.max() + 1, y.max() + 1),
                     (x.mean() + 0.5, y.mean() + 0.5), len(xs), 1, 0.5, cid,
                     spread_px=(float(x.std()), float(y.std())))


def test_evenly_spread_events_keep_their_bounds() -> None:
    # GIVEN one event on every pixel of a 20 x 10 px block at (100, 50)
    xs, ys = np.meshgrid(np.arange(100, 120), np.arange(50, 60))
    d = of_pixels(xs.ravel().tolist(), ys.ravel().tolist())
    # WHEN its box is made at sqrt(3) spreads THEN it is the block, within a pixel
    box = compact_box(d, math.sqrt(3))
    assert box == pytest.approx(d.box_px, abs=1.0)
    assert all(a >= b - 1e-9 for a, b in zip(box[:2], d.box_px[:2], strict=True))
    assert all(a <= b + 1e-9 for a, b in zip(box[2:], d.box_px[2:], strict=True))


def test_a_sparse_tail_is_left_out_of_the_box() -> None:
    # GIVEN a walker's body (10 x 10 px, 20 events per pixel) and its shadow: a 30 px sparse
    # streak below it (one event per pixel), both in one cluster
    bx, by = np.meshgrid(np.arange(50, 60), np.arange(40, 50))
    xs = np.repeat(bx.ravel(), 20).tolist() + [55] * 30
    ys = np.repeat(by.ravel(), 20).tolist() + list(range(50, 80))
    d = of_pixels(xs, ys)
    assert d.box_px == (50.0, 40.0, 60.0, 80.0)  # the members' bounds hold the shadow
    # WHEN the object's box is made THEN it covers the body and not the streak's far end
    x0, y0, x1, y1 = compact_box(d, math.sqrt(3))
    assert x0 <= 50.5 and x1 >= 59.5 and y0 <= 40.5 and y1 >= 49.5
    assert y1 < 56.0
    # AND 0 spreads means the bounds
    assert compact_box(d, 0.0) == d.box_px


def test_without_a_spread_the_box_is_the_bounds() -> None:
    d = Detection(1, (5.0, 5.0, 25.0, 9.0), (15.0, 7.0), 10, 1, 0.5)
    assert d.spread_px is None and compact_box(d, 1.7) == d.box_px


@given(xs=st.lists(st.integers(0, 345), min_size=1, max_size=60),
       ys=st.lists(st.integers(0, 259), min_size=60, max_size=60),
       k=st.floats(0.0, 5.0))
@settings(max_examples=200, deadline=None)
def test_the_box_lies_within_the_bounds_and_holds_the_centroid(xs: list[int], ys: list[int],
                                                               k: float) -> None:
    d = of_pixels(xs, ys[:len(xs)])
    x0, y0, x1, y1 = compact_box(d, k)
    bx0, by0, bx1, by1 = d.box_px
    assert bx0 <= x0 < x1 <= bx1 and by0 <= y0 < y1 <= by1
    assert x1 - x0 >= 1.0 - 1e-9 and y1 - y0 >= 1.0 - 1e-9
    assert x0 <= d.centroid_px[0] <= x1 and y0 <= d.centroid_px[1] <= y1


@given(parts=st.lists(st.tuples(st.lists(st.integers(0, 345), min_size=1, max_size=20),
                                st.integers(0, 259)), min_size=1, max_size=4))
@settings(max_examples=150, deadline=None)
def test_pooled_spread_is_the_spread_of_all_members(parts: list[tuple[list[int], int]]
                                                    ) -> None:
    # GIVEN clusters (each a row of events at y0 + i % 3), pooled as the gate merges them
    dets, all_x, all_y = [], [], []
    for i, (xs, y0) in enumerate(parts):
        ys = [min(259, y0 + j % 3) for j in range(len(xs))]
        dets.append(of_pixels(xs, ys, cid=i))
        all_x += xs
        all_y += ys
    got = pooled_spread(dets)
    assert got is not None
    assert got == pytest.approx((np.std(all_x), np.std(all_y)), abs=1e-6)


def test_pooled_spread_is_unknown_when_a_part_has_none() -> None:
    a = of_pixels([1, 2, 3], [1, 1, 1])
    b = Detection(1, (5.0, 5.0, 6.0, 6.0), (5.5, 5.5), 1, 1, 0.5)
    assert pooled_spread([a, b]) is None


def test_spread_survives_json_and_older_logs_read_without_it() -> None:
    d = of_pixels([1, 2, 3, 7], [4, 4, 5, 9])
    back = Detection.from_json(d.to_json())
    assert back == d and back.spread_px == d.spread_px
    old = d.to_json()
    del old["spread_px"]  # a log written before the field
    assert Detection.from_json(old).spread_px is None


@pytest.mark.parametrize("bad", [(-1.0, 2.0), (math.nan, 1.0), (1.0, math.inf)])
def test_a_spread_must_be_finite_and_not_negative(bad: tuple[float, float]) -> None:
    with pytest.raises(ValueError, match="spread_px"):
        Detection(1, (5.0, 5.0, 6.0, 6.0), (5.5, 5.5), 1, 1, 0.5, spread_px=bad)
