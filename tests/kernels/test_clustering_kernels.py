"""The compiled clustering kernels agree with the plain-Python reference on random streams."""

from __future__ import annotations

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from payload.clustering import EventClusterer
from payload.clustering import _kernels as K
from payload.config.schema import ClusterConfig
from payload.events import EventBatch, Sensor, make_events
from tests.kernels.ref_clustering import RefClusterer
from tests.kernels.ref_clustering import draw_index as ref_draw

SENSOR = Sensor(120, 90)


def _stream(seed: int, n: int) -> np.ndarray:
    """Blobs that drift, touch and stop, over uniform noise: every code path gets used."""
    rng = np.random.default_rng(seed)
    n_blob = rng.integers(0, 5)
    parts_t, parts_x, parts_y = [], [], []
    n_noise = n // 4
    parts_t.append(rng.integers(0, 200_000, n_noise))
    parts_x.append(rng.integers(0, SENSOR.width_px, n_noise))
    parts_y.append(rng.integers(0, SENSOR.height_px, n_noise))
    for _ in range(n_blob):
        k = (n - n_noise) // max(1, n_blob)
        t0, t1 = sorted(rng.integers(0, 200_000, 2))
        t = rng.integers(t0, t1 + 1, k)
        x0, y0 = rng.uniform(0, SENSOR.width_px), rng.uniform(0, SENSOR.height_px)
        vx, vy = rng.normal(0, 2e-4, 2)
        parts_t.append(t)
        parts_x.append(np.clip(x0 + vx * t + rng.normal(0, 3, k), 0, SENSOR.width_px - 1))
        parts_y.append(np.clip(y0 + vy * t + rng.normal(0, 3, k), 0, SENSOR.height_px - 1))
    t = np.concatenate(parts_t)
    order = np.argsort(t, kind="stable")
    x = np.concatenate(parts_x).astype(np.int64)[order]
    y = np.concatenate(parts_y).astype(np.int64)[order]
    return make_events(t[order], x, y, np.ones(len(t)))


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    seed=st.integers(0, 10_000),
    window=st.integers(16, 300),
    capacity=st.integers(4, 24),
    sample_size=st.integers(1, 8),
    radius=st.floats(1.0, 25.0),
    kappa=st.integers(0, 3),
    alpha=st.floats(0.0, 1.0),
    span_us=st.integers(1_000, 80_000),
    timeout_us=st.integers(1_000, 80_000),
    batch_us=st.sampled_from([1_000, 7_000, 50_000]),
)
def test_clusterer_matches_reference(seed, window, capacity, sample_size, radius, kappa, alpha,
                                     span_us, timeout_us, batch_us):
    cfg = ClusterConfig(window_events=window, max_clusters=capacity, sample_size=sample_size,
                        radius_px=radius, kappa=kappa, centre_alpha=alpha,
                        window_span_us=span_us, cluster_timeout_us=timeout_us,
                        min_events=1, min_corner_tracks=0)
    ev = _stream(seed, 1200)
    clu = EventClusterer(cfg, SENSOR)
    ref = RefClusterer(window, capacity, sample_size, radius, kappa, alpha, span_us, timeout_us)
    for a in range(0, 200_000, batch_us):
        part = ev[(ev["t"] >= a) & (ev["t"] < a + batch_us)]
        dets = clu.process(EventBatch(part, SENSOR, a, a + batch_us))
        want = [ref.add(int(e["t"]), int(e["x"]), int(e["y"])) for e in part]
        ref.advance(a + batch_us)
        assert clu.last_labels.tolist() == want
        got = clu.clusters()
        assert sorted(got) == sorted(ref.clusters)
        for uid, c in ref.clusters.items():
            g = got[uid]
            assert (g["n"], g["total"], g["t_first_us"], g["t_last_us"]) == (
                c.n, c.total, c.t_first, c.t_last)
            assert g["cx"] == c.cx and g["cy"] == c.cy
        boxes = ref.boxes()
        fresh = {u for u, c in ref.clusters.items() if c.t_last >= a}
        assert sorted(d.cluster_id for d in dets) == sorted(fresh)
        for d in dets:
            x0, y0, x1, y1, mx, my, sx, sy = boxes[d.cluster_id]
            assert d.box_px == (x0, y0, x1 + 1, y1 + 1)
            assert np.allclose(d.centroid_px, (mx + 0.5, my + 0.5))
            assert d.spread_px is not None
            assert np.allclose(d.spread_px, (sx, sy), rtol=1e-9, atol=1e-6)
            assert d.n_events == ref.clusters[d.cluster_id].n
    assert clu.counters == ref.counts


@given(seq=st.integers(0, 2**40), uid=st.integers(0, 2**40), k=st.integers(0, 64),
       n=st.integers(1, 1024))
@settings(max_examples=200, deadline=None)
def test_draw_index_matches_reference(seq, uid, k, n):
    assert K.draw_index(seq, uid, k, n) == ref_draw(seq, uid, k, n)


def test_draw_index_is_roughly_uniform():
    draws = np.array([K.draw_index(s, 7, 0, 8) for s in range(8000)])
    counts = np.bincount(draws, minlength=8)
    assert counts.min() > 850 and counts.max() < 1150


@settings(max_examples=20, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 10_000),
       size=st.sampled_from([(1280, 720), (640, 480), (1, 1), (2, 300), (346, 260)]),
       t0=st.sampled_from([0, 2**31 - 50_000, 2**40, 2**40 + 2**31]),
       batch_us=st.sampled_from([1_000, 7_000]))
def test_clusterer_matches_reference_on_edges(seed, size, t0, batch_us):
    # GIVEN a blob with events on rows/columns 0 and width-1/height-1, runs of equal
    # timestamps and stream times near 2^31 and 2^40 us, on sensors of any shape
    w, h = size
    sensor = Sensor(w, h)
    rng = np.random.default_rng(seed)
    n = 1500
    t = t0 + np.sort(rng.integers(0, 60_000, n) // 50 * 50)
    x = np.clip(rng.normal(w / 2, 8, n), 0, w - 1).astype(np.int64)
    y = np.clip(rng.normal(h / 2, 8, n), 0, h - 1).astype(np.int64)
    x[::7] = rng.choice([0, w - 1], x[::7].size)
    y[::5] = rng.choice([0, h - 1], y[::5].size)
    ev = make_events(t, x, y, rng.integers(0, 2, n))
    cfg = ClusterConfig(window_events=200, max_clusters=12, min_events=1, min_corner_tracks=0)
    clu = EventClusterer(cfg, sensor)
    ref = RefClusterer(200, 12, cfg.sample_size, cfg.radius_px, cfg.kappa, cfg.centre_alpha,
                       cfg.window_span_us, cfg.cluster_timeout_us)
    for a in range(t0, t0 + 60_000, batch_us):
        part = ev[(ev["t"] >= a) & (ev["t"] < a + batch_us)]
        # WHEN both cluster it package by package
        dets = clu.process(EventBatch(part, sensor, a, a + batch_us))
        want = [ref.add(int(e["t"]), int(e["x"]), int(e["y"])) for e in part]
        ref.advance(a + batch_us)
        # THEN they agree, and every detection keeps the Detection contract on this sensor
        assert clu.last_labels.tolist() == want
        for d in dets:
            x0, y0, x1, y1 = d.box_px
            assert 0 <= x0 < x1 <= w and 0 <= y0 < y1 <= h
            assert x0 <= d.centroid_px[0] <= x1 and y0 <= d.centroid_px[1] <= y1
            assert 0.0 <= d.score <= 1.0
            assert a - cfg.window_span_us <= d.centroid_t_us <= d.t_us < a + batch_us
    assert clu.counters == ref.counts
