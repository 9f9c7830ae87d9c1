"""Corner and corner-track kernels against their plain-Python twins on edge inputs.

Sensors from 1x1 to 1280x720 (square and not), events crowded on rows/columns 0, 3-4 and
width-5..width-1 where the 7x7 / 9x9 circles leave the sensor, events off the sensor, both
polarities, many equal timestamps, stream times near 2^31 and 2^40 µs, and the stream cut
into several calls (state carried between packages).
"""

from __future__ import annotations

from itertools import pairwise

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from payload.config.schema import CornerTrackConfig
from payload.corners import ArcStarDetector, EFastDetector
from payload.corners import _kernels as corner_k
from payload.corners.base import CIRCLE3, CIRCLE4, SAE_EMPTY_US
from payload.cornertracks import CornerTracker
from payload.events import EventBatch, Sensor, make_events
from tests.kernels import ref_detection as ref
from tests.kernels._corner_tracks import assert_corner_tracks_match_reference

SIZES = [(1280, 720), (640, 480), (346, 260), (9, 9), (10, 9), (8, 17), (1, 1), (2, 300)]
T0_US = [0, 2**31 - 3_000, 2**40, 2**40 + 2**31]


def _edge_stream(seed: int, w: int, h: int, t0_us: int, n: int, off_sensor: bool):
    """Events on the borders, in a blob (so that corners and tracks occur), and uniform;
    coarse time steps (many equal timestamps); some off the sensor when asked."""
    rng = np.random.default_rng(seed)
    t = t0_us + np.sort(rng.integers(0, 3_000, n) // 5 * 5).astype(np.int64)
    xs = np.clip([0, 1, 3, 4, 5, w - 6, w - 5, w - 4, w - 2, w - 1], 0, w - 1)
    ys = np.clip([0, 1, 3, 4, 5, h - 6, h - 5, h - 4, h - 2, h - 1], 0, h - 1)
    kind = rng.integers(0, 3, n)
    x = np.where(kind == 0, rng.choice(xs, n),
                 np.where(kind == 1, np.clip(w // 2 + rng.integers(-5, 6, n), 0, w - 1),
                          rng.integers(0, w, n)))
    y = np.where(kind == 0, rng.choice(ys, n),
                 np.where(kind == 1, np.clip(h // 2 + rng.integers(-5, 6, n), 0, h - 1),
                          rng.integers(0, h, n)))
    if off_sensor:
        m = rng.random(n) < 0.05
        x = np.where(m, rng.choice([-9, -1, w, w + 4], n), x)
        m = rng.random(n) < 0.05
        y = np.where(m, rng.choice([-5, -1, h, h + 7], n), y)
    p = rng.integers(0, 2, n)
    return t, x.astype(np.int16), y.astype(np.int16), p.astype(np.uint8)


def _cuts(seed: int, n: int, k: int) -> list[slice]:
    edges = np.sort(np.random.default_rng(seed + 1).integers(0, n + 1, k - 1))
    bounds = [0, *edges.tolist(), n]
    return [slice(a, b) for a, b in pairwise(bounds)]


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), size=st.sampled_from(SIZES), t0=st.sampled_from(T0_US),
       off_sensor=st.booleans(), n_calls=st.integers(1, 4))
def test_efast_matches_reference_on_edges(seed, size, t0, off_sensor, n_calls):
    # GIVEN an edge-heavy stream on a sensor of any shape
    w, h = size
    t, x, y, p = _edge_stream(seed, w, h, t0, 1200, off_sensor)
    sae, sae_ref = (np.full((2, h, w), SAE_EMPTY_US, np.int64) for _ in range(2))
    got = np.zeros(t.size, np.bool_)
    # WHEN the kernel runs package by package on one SAE, the reference in one go
    for c in _cuts(seed, t.size, n_calls):
        corner_k.efast(t[c], x[c], y[c], p[c], sae, CIRCLE3, CIRCLE4, got[c])
    want = ref.efast(t, x, y, p, sae_ref, CIRCLE3, CIRCLE4)
    # THEN they find the same corners, none within 4 px of the border, and end equal
    np.testing.assert_array_equal(got, want)
    border = (x < 4) | (x >= w - 4) | (y < 4) | (y >= h - 4)
    assert not got[border].any()
    np.testing.assert_array_equal(sae, sae_ref)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), size=st.sampled_from(SIZES), t0=st.sampled_from(T0_US),
       off_sensor=st.booleans(), n_calls=st.integers(1, 4),
       refractory_us=st.sampled_from([0, 5, 1_000, 50_000]), majority=st.booleans())
def test_arc_star_matches_reference_on_edges(seed, size, t0, off_sensor, n_calls,
                                             refractory_us, majority):
    w, h = size
    t, x, y, p = _edge_stream(seed, w, h, t0, 1200, off_sensor)
    sae, lat, sae_ref, lat_ref = (np.full((2, h, w), SAE_EMPTY_US, np.int64) for _ in range(4))
    got = np.zeros(t.size, np.bool_)
    for c in _cuts(seed, t.size, n_calls):
        corner_k.arc_star(t[c], x[c], y[c], p[c], sae, lat, CIRCLE3, CIRCLE4, refractory_us,
                          majority, got[c])
    want = ref.arc_star(t, x, y, p, sae_ref, lat_ref, CIRCLE3, CIRCLE4, refractory_us,
                        majority)
    np.testing.assert_array_equal(got, want)
    np.testing.assert_array_equal(sae, sae_ref)
    np.testing.assert_array_equal(lat, lat_ref)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), size=st.sampled_from(SIZES), t0=st.sampled_from(T0_US),
       off_sensor=st.booleans(), n_calls=st.integers(1, 4), n_buf=st.integers(2, 40),
       min_nb=st.integers(0, 2), radius=st.integers(1, 6), split=st.booleans())
def test_corner_tracks_match_reference_on_edges(seed, size, t0, off_sensor, n_calls, n_buf,
                                                min_nb, radius, split):
    w, h = size
    t, x, y, p = _edge_stream(seed, w, h, t0, 600, off_sensor)
    assert_corner_tracks_match_reference(t, x, y, p, w, h, n_buf, min_nb, radius, split,
                                         _cuts(seed, t.size, n_calls))


def test_off_sensor_events_leave_the_surfaces_alone() -> None:
    # GIVEN a 20x12 sensor (an ablation run with noise filter and APM off passes events off
    # the sensor on to the corner stages) and events just past its left and right edges
    sensor = Sensor(20, 12)
    ev = make_events([10, 11, 12, 13], [-1, 20, -1, 20], [5, 4, 0, 11], [1, 0, 0, 1])
    batch = EventBatch(ev, sensor, 0, 100)
    for det in (EFastDetector(sensor), ArcStarDetector(sensor)):
        # WHEN a detector takes them
        mask = det.mask(batch)
        # THEN none is a corner and no pixel of the SAE was stamped (flat offsets of
        # (-1, 5) and (20, 4) are the pixels (19, 4) and (0, 5) of the same plane)
        assert not mask.any()
        assert (det._sae == SAE_EMPTY_US).all()
    tracker = CornerTracker(CornerTrackConfig(), sensor)
    assert len(tracker.process(batch)) == 0
    assert not tracker.kept_mask(4).any()
    assert (tracker._csae == -(2**62)).all() and tracker._fifo_pos.sum() == 0
