"""Compiled APM / corner / corner-track kernels agree with their plain-Python twins."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from payload.apm import _kernels as apm_k
from payload.corners import _kernels as corner_k
from payload.corners.base import CIRCLE3, CIRCLE4, SAE_EMPTY_US
from payload.events import make_events
from tests.kernels import ref_detection as ref
from tests.kernels._corner_tracks import assert_corner_tracks_match_reference


def _stream(seed: int, n: int, w: int, h: int, span_us: int, cluster: bool = False):
    """Random events; with ``cluster`` most fall in a small moving patch (so corners and
    tracks occur instead of pure noise)."""
    rng = np.random.default_rng(seed)
    t = np.sort(rng.integers(0, span_us, n)).astype(np.int64)
    x = rng.integers(0, w, n)
    y = rng.integers(0, h, n)
    if cluster:
        m = rng.random(n) < 0.7
        cx = (w // 4 + (t * (w // 2)) // span_us)
        x = np.where(m, np.clip(cx + rng.integers(-6, 7, n), 0, w - 1), x)
        y = np.where(m, np.clip(h // 2 + rng.integers(-6, 7, n), 0, h - 1), y)
    p = rng.integers(0, 2, n)
    return t, x.astype(np.int16), y.astype(np.int16), p.astype(np.uint8)


def _apm_state(w, h, radius, tau_us, horizon_us, omega, gain_per_cell, floor_count,
               stat_gain):
    """The kernel's int64 / float64 state arrays, origin and sum at zero."""
    i = np.zeros(6, np.int64)
    i[[apm_k.I_HORIZON, apm_k.I_RADIUS, apm_k.I_WIDTH, apm_k.I_HEIGHT]] = (horizon_us, radius,
                                                                          w, h)
    f = np.zeros(6)
    f[[apm_k.F_INV_TAU, apm_k.F_OMEGA, apm_k.F_GAIN, apm_k.F_FLOOR, apm_k.F_STAT_GAIN]] = (
        1.0 / tau_us, omega, gain_per_cell, floor_count, stat_gain)
    return i, f


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), cell_px=st.integers(1, 6), radius=st.integers(0, 2),
       omega=st.floats(0.0, 1.0), gain=st.floats(0.0, 5.0), stat_gain=st.floats(0.0, 3.0),
       tau_us=st.integers(500, 50_000), compact=st.booleans())
def test_apm_kernel_matches_reference(seed, cell_px, radius, omega, gain, stat_gain, tau_us,
                                      compact):
    # GIVEN a random stream long enough to cross the rescale horizon several times
    w, h = 40, 30
    t, x, y, p = _stream(seed, 600, w, h, 20 * tau_us, cluster=True)
    rows, cols = -(-h // cell_px), -(-w // cell_px)
    stationary = np.random.default_rng(seed).random((rows, cols)) * 3
    hi, lo = apm_k.decay_tables(1.0 / tau_us, 4 * tau_us)
    args = (hi, lo, cell_px, radius, 1.0 / tau_us, 4 * tau_us, omega, gain / (rows * cols), 1.7,
            stat_gain)
    lut = apm_k.window_lut(w, h, cell_px, radius)
    istate, fstate = _apm_state(w, h, radius, tau_us, *args[5:])
    # the kernel's own-cell map has a zero border of `radius` cells; its window sums are W
    padded = np.zeros((rows + 2 * radius, cols + 2 * radius))
    m2, o2, s2 = np.zeros((rows, cols)), np.zeros(1, np.int64), np.zeros(1)
    keep = np.zeros(t.size, np.bool_)
    ev = make_events(t, x, y, p)
    out = np.zeros(t.size, dtype=ev.dtype)
    # WHEN both run on it (the kernel also copying the kept events, or only writing the mask)
    n, n_off = apm_k.apm_filter(ev, out if compact else out[:0], keep, padded, stationary, lut,
                                hi, lo, istate, fstate)
    expected = ref.apm_filter(t, x, y, m2, o2, s2, stationary, *args)
    # THEN they keep the same events and end in the same state
    np.testing.assert_array_equal(keep, expected)
    assert n == expected.sum() and n_off == 0
    if compact:
        for f in ("t", "x", "y", "p"):
            np.testing.assert_array_equal(out[f][:n], ev[f][expected])
    m1 = np.zeros((rows, cols))
    apm_k.window_sums(padded, radius, np.zeros((rows + 2 * radius, cols)), m1)
    np.testing.assert_allclose(m1, m2, rtol=1e-12)
    np.testing.assert_allclose(fstate[apm_k.F_SUM], s2[0], rtol=1e-12)
    assert istate[apm_k.I_ORIGIN] == o2[0]
    assert istate[apm_k.I_LAST_T] == t[-1]
    # the border is never written: it reads as zero in every window
    border = padded.copy()
    border[radius:radius + rows, radius:radius + cols] = 0.0
    assert not border.any()


def test_apm_kernel_compaction_without_mask_matches_mask():
    # GIVEN a clustered stream; WHEN run once writing only the mask and once only compacting
    t, x, y, p = _stream(7, 3000, 40, 30, 200_000, cluster=True)
    ev = make_events(t, x, y, p)
    hi, lo = apm_k.decay_tables(1 / 30_000, 480_000)
    lut = apm_k.window_lut(40, 30, 4, 1)
    runs = []
    for compact in (False, True):
        istate, fstate = _apm_state(40, 30, 1, 30_000, 480_000, 0.5, 1.5 / 80, 1.7, 2.0)
        keep = np.zeros(t.size if not compact else 0, np.bool_)
        out = np.zeros(t.size, dtype=ev.dtype)
        n, _ = apm_k.apm_filter(ev, out if compact else out[:0], keep, np.zeros((10, 12)),
                                np.zeros((8, 10)), lut, hi, lo, istate, fstate)
        runs.append((n, keep, out[:n]))
    # THEN the compacted rows are exactly the masked events, every field
    (n0, keep, _), (n1, _, out) = runs
    assert 0 < n0 == n1 < t.size
    for f in ("t", "x", "y", "p"):
        np.testing.assert_array_equal(out[f], ev[f][keep])


def test_apm_kernel_skips_events_off_the_sensor():
    # GIVEN a 16x12 sensor and events at x = 16, y = 12 and negative coordinates
    lut = apm_k.window_lut(16, 12, 4, 1)
    padded = np.zeros((3 + 2, 4 + 2))
    hi, lo = apm_k.decay_tables(1e-4, 40_000)
    t = np.arange(5, dtype=np.int64)
    x = np.array([1, 16, -1, 2, 3], np.int16)
    y = np.array([1, 2, 3, 12, -5], np.int16)
    keep = np.ones(5, np.bool_)
    # WHEN filtered with a bar of zero (everything on the sensor passes)
    istate, fstate = _apm_state(16, 12, 1, 10_000, 40_000, 0.0, 0.0, 0.0, 0.0)
    ev = make_events(t, x, y, np.ones(5))
    n, n_off = apm_k.apm_filter(ev, ev[:0], keep, padded, np.zeros((3, 4)), lut, hi, lo, istate,
                                fstate)
    # THEN the four off-sensor events are counted, not kept, and raise nothing
    assert (n, n_off) == (1, 4)
    assert keep.tolist() == [True, False, False, False, False]
    assert padded.sum() == 1.0 and padded[1, 1] == 1.0  # the kept event's own cell


def test_window_lut_matches_division():
    w, h, stride = 23, 9, 6 + 2
    lut = apm_k.window_lut(w, h, 4, 1)
    assert lut.dtype == np.uint64 and lut.shape == (w + h, 3)
    # map offsets: padded (cell + 1) per column, (cell + 1) * stride per row; plain ones too
    assert lut[:w, 0].tolist() == [v // 4 + 1 for v in range(w)]
    assert lut[w:, 0].tolist() == [(v // 4 + 1) * stride for v in range(h)]
    assert lut[:w, 1].tolist() == [v // 4 for v in range(w)]
    assert lut[w:, 1].tolist() == [(v // 4) * 6 for v in range(h)]
    # 6 columns: a window covers 2 real columns at either edge, 3 inside
    assert lut[[0, 3, 4, 20, 22], 2].tolist() == [2, 2, 3, 2, 2]
    assert lut[w:, 2].tolist() == [2] * 4 + [3] * 4 + [2]  # 3 rows: the middle one sees 3


@pytest.mark.parametrize("radius", [0, 1, 2])
def test_apm_stationary_update_matches_formula(radius):
    # GIVEN own-cell counts (zero border) and a slow average
    rng = np.random.default_rng(3)
    rows, cols = 5, 7
    padded = np.zeros((rows + 2 * radius, cols + 2 * radius))
    padded[radius:radius + rows, radius:radius + cols] = rng.random((rows, cols)) * 10
    stationary = rng.random((rows, cols))
    windowed = np.zeros((rows, cols))
    apm_k.window_sums(padded, radius, np.zeros((rows + 2 * radius, cols)), windowed)
    origin = np.array([1000], np.int64)
    # WHEN one sample is taken at 5000 us with alpha 0.25
    expected = stationary + 0.25 * (windowed * np.exp(-(5000 - 1000) / 2000.0) - stationary)
    bar = stationary.copy()
    apm_k.update_stationary(windowed, origin, stationary, 5000, 1 / 2000.0, 0.25, bar, 0.0,
                            2.0, 1.0, 1.0)
    # THEN it moved a quarter of the way to the decayed window sums
    np.testing.assert_allclose(stationary, expected, rtol=1e-12)


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), fraction=st.sampled_from([0.0, 0.2, 1.0]),
       alpha=st.sampled_from([0.1, 0.5, 1.0]), omega=st.sampled_from([0.3, 0.5, 0.8]))
def test_apm_selective_update_matches_reference(seed, fraction, alpha, omega):
    # GIVEN window counts, a slow average, the bar the filter read and a scene count
    rng = np.random.default_rng(seed)
    rows, cols = 6, 5
    windowed = rng.random((rows, cols)) * 20
    stationary = rng.random((rows, cols)) * 8
    bar = stationary * rng.uniform(0.5, 1.5, (rows, cols))
    scene = float(rng.random() * 6)
    ratio = omega / (1 - omega)
    origin = np.array([0], np.int64)
    ref = stationary.copy()
    # WHEN sampled by the kernel and by the plain-Python rule
    n = apm_k.update_stationary(windowed, origin, stationary, 0, 1 / 2000.0, alpha, bar,
                                scene, 2.0, ratio, fraction)
    n_ref = 0
    for r in range(rows):
        for c in range(cols):
            a = alpha
            if fraction < 1 and alpha < 1 and windowed[r, c] > ratio * max(scene,
                                                                            2.0 * bar[r, c]):
                a, n_ref = alpha * fraction, n_ref + 1
            ref[r, c] += a * (windowed[r, c] - ref[r, c])
    # THEN both agree, and cells above the bar moved by the slow rate only
    np.testing.assert_allclose(stationary, ref, rtol=1e-12)
    assert n == n_ref


@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), rows=st.integers(1, 9), cols=st.integers(1, 9),
       radius=st.integers(0, 3))
def test_window_sums_match_a_plain_box_sum(seed, rows, cols, radius):
    # GIVEN own-cell counts with a zero border of `radius` cells
    padded = np.zeros((rows + 2 * radius, cols + 2 * radius))
    padded[radius:radius + rows, radius:radius + cols] = \
        np.random.default_rng(seed).random((rows, cols)) * 5
    # WHEN the kernel sums every real cell's window
    out = np.zeros((rows, cols))
    apm_k.window_sums(padded, radius, np.zeros((rows + 2 * radius, cols)), out)
    # THEN each value is the plain sum of the (2R+1)^2 cells around it
    side = 2 * radius + 1
    expected = [[padded[r:r + side, c:c + side].sum() for c in range(cols)] for r in range(rows)]
    np.testing.assert_allclose(out, expected, rtol=1e-12)


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 2**31 - 1))
def test_efast_matches_definition(seed):
    w, h = 24, 20
    t, x, y, p = _stream(seed, 1500, w, h, 50_000, cluster=True)
    sae1 = np.full((2, h, w), SAE_EMPTY_US, np.int64)
    sae2 = sae1.copy()
    out = np.zeros(t.size, np.bool_)
    corner_k.efast(t, x, y, p, sae1, CIRCLE3, CIRCLE4, out)
    np.testing.assert_array_equal(out, ref.efast(t, x, y, p, sae2, CIRCLE3, CIRCLE4))
    np.testing.assert_array_equal(sae1, sae2)


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), refractory_us=st.sampled_from([0, 1000, 50_000]),
       majority=st.booleans())
def test_arc_star_matches_reference(seed, refractory_us, majority):
    w, h = 24, 20
    t, x, y, p = _stream(seed, 1500, w, h, 100_000, cluster=True)
    sae1 = np.full((2, h, w), SAE_EMPTY_US, np.int64)
    lat1 = sae1.copy()
    sae2, lat2 = sae1.copy(), sae1.copy()
    out = np.zeros(t.size, np.bool_)
    corner_k.arc_star(t, x, y, p, sae1, lat1, CIRCLE3, CIRCLE4, refractory_us, majority, out)
    expected = ref.arc_star(t, x, y, p, sae2, lat2, CIRCLE3, CIRCLE4, refractory_us, majority)
    np.testing.assert_array_equal(out, expected)
    assert out.any() or not expected.any()


@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), n_buf=st.integers(2, 60), min_nb=st.integers(0, 3),
       radius=st.integers(1, 6), split=st.booleans())
def test_corner_tracks_match_reference(seed, n_buf, min_nb, radius, split):
    w, h = 40, 30
    t, x, y, p = _stream(seed, 800, w, h, 200_000, cluster=True)
    assert_corner_tracks_match_reference(t, x, y, p, w, h, n_buf, min_nb, radius, split)


@settings(max_examples=300, deadline=None)
@given(vals=st.lists(st.integers(0, 5), min_size=20, max_size=20), r4=st.booleans())
def test_efast_greedy_arc_matches_definition_with_ties(vals, r4):
    # GIVEN circle values with many ties (coarse times; the reference breaks ties as <, >=)
    circle, lo, hi = (CIRCLE4, 4, 8) if r4 else (CIRCLE3, 3, 6)
    v = np.array(vals[: circle.shape[0]], np.int64)
    sae = np.full((1, 9, 9), SAE_EMPTY_US, np.int64)
    sae[0, 4 + circle[:, 1], 4 + circle[:, 0]] = v
    # THEN the one greedy growth decides like the search over every start and size
    assert corner_k._fast_arc(v, lo, hi) == ref.fast_arc(sae, 0, 4, 4, circle, lo, hi)


def test_apm_decay_tables_are_exp():
    hi, lo = apm_k.decay_tables(1 / 30_000, 480_000)
    d = np.arange(0, 480_001, 7)
    w = hi[d >> apm_k.DECAY_LO_BITS] * lo[d & ((1 << apm_k.DECAY_LO_BITS) - 1)]
    np.testing.assert_allclose(w, np.exp(d / 30_000), rtol=1e-14)
