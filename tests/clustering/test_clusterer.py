"""EventClusterer on constructed scenes with known answers."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from payload.clustering import CornerTracks, EventClusterer
from payload.config import load_config
from payload.config.schema import ClusterConfig
from payload.detection import Detection
from payload.events import EventBatch, Sensor, empty_events, make_events

SENSOR = Sensor(346, 260)
CFG = load_config().clustering


def blob(cx: float, cy: float, n: int, t0: int, t1: int, seed: int, sigma: float = 3.0,
         vx_px_per_us: float = 0.0):
    rng = np.random.default_rng(seed)
    t = np.sort(rng.integers(t0, t1, n))
    x = cx + vx_px_per_us * (t - t0) + rng.normal(0, sigma, n)
    y = cy + rng.normal(0, sigma, n)
    return t, np.clip(np.round(x), 0, SENSOR.width_px - 1), np.clip(np.round(y), 0, 259)


def events_of(*blobs):
    t = np.concatenate([b[0] for b in blobs])
    order = np.argsort(t, kind="stable")
    x = np.concatenate([b[1] for b in blobs])[order]
    y = np.concatenate([b[2] for b in blobs])[order]
    return make_events(t[order], x, y, np.ones(len(t)))


def tracks_at(*pts, t_us: int) -> CornerTracks:
    return CornerTracks.of([p[0] for p in pts], [p[1] for p in pts], [t_us] * len(pts))


def batch(ev, t0, t1) -> EventBatch:
    return EventBatch(ev[(ev["t"] >= t0) & (ev["t"] < t1)], SENSOR, t0, t1)


def contains(d: Detection, x: float, y: float) -> bool:
    x0, y0, x1, y1 = d.box_px
    return x0 <= x < x1 and y0 <= y < y1


def test_two_separated_blobs_give_two_detections():
    ev = events_of(blob(60, 60, 300, 0, 10_000, 1), blob(250, 180, 300, 0, 10_000, 2))
    clu = EventClusterer(CFG, SENSOR)
    dets = clu.process(batch(ev, 0, 10_000), tracks_at((60, 60), (250, 180), t_us=9_000))
    assert len(dets) == 2
    a, b = sorted(dets, key=lambda d: d.centroid_px[0])
    assert contains(a, 60, 60) and contains(b, 250, 180)
    assert abs(a.centroid_px[0] - 60.5) < 1.0 and abs(b.centroid_px[1] - 180.5) < 1.0
    assert a.n_events + b.n_events == 600
    assert a.cluster_id != b.cluster_id
    assert clu.counters["merged"] == 0
    # ~10 px person-sized boxes: 3-sigma blob, not the whole frame
    assert a.width_px < 30 and b.height_px < 30


def test_touching_blobs_merge_into_one():
    ev_far = events_of(blob(40, 100, 300, 0, 20_000, 1), blob(110, 100, 300, 0, 20_000, 2))
    clu = EventClusterer(CFG, SENSOR)
    tr = tracks_at((40, 100), (110, 100), t_us=19_000)
    assert len(clu.process(batch(ev_far, 0, 20_000), tr)) == 2
    # the second blob walks up to the first and touches it (70 px in 20 ms)
    ev_near = events_of(blob(40, 100, 300, 20_000, 40_000, 3),
                        blob(110, 100, 300, 20_000, 40_000, 4, vx_px_per_us=-60 / 20_000))
    dets = clu.process(batch(ev_near, 20_000, 40_000), tracks_at((40, 100), t_us=39_000))
    assert clu.counters["merged"] >= 1
    assert len(dets) == 1
    assert contains(dets[0], 40, 100) and contains(dets[0], 52, 100)
    assert clu.stats.dropped["cluster_merged"] == clu.counters["merged"]


def test_cluster_without_corner_tracks_is_dropped():
    ev = events_of(blob(60, 60, 300, 0, 10_000, 1), blob(250, 180, 300, 0, 10_000, 2))
    clu = EventClusterer(CFG, SENSOR)
    # one live track on the first blob; one stale track (older than corner_max_age) on the second
    tracks = CornerTracks.of([61, 250], [59, 180], [9_000, 10_000 - CFG.corner_max_age_us - 1])
    dets = clu.process(batch(ev, 0, 10_000), tracks)
    assert len(dets) == 1 and contains(dets[0], 60, 60)
    assert dets[0].n_corner_tracks == 1
    assert clu.stats.dropped["cluster_few_corner_tracks"] == 1
    # no corner tracks at all: nothing is published
    clu2 = EventClusterer(CFG, SENSOR)
    assert clu2.process(batch(ev, 0, 10_000), None) == []
    assert clu2.stats.dropped["cluster_few_corner_tracks"] == 2


def test_corner_requirement_off_publishes_without_tracks():
    cfg = dataclasses.replace(CFG, min_corner_tracks=0)
    ev = events_of(blob(60, 60, 300, 0, 10_000, 1))
    dets = EventClusterer(cfg, SENSOR).process(batch(ev, 0, 10_000))
    assert len(dets) == 1 and dets[0].n_corner_tracks == 0
    assert dets[0].score == pytest.approx(min(1.0, 300 / (4 * cfg.min_events)))


def test_small_cluster_is_dropped_and_counted():
    ev = events_of(blob(60, 60, CFG.min_events - 1, 0, 10_000, 1, sigma=1.0))
    clu = EventClusterer(CFG, SENSOR)
    assert clu.process(batch(ev, 0, 10_000), tracks_at((60, 60), t_us=9_000)) == []
    assert clu.stats.dropped["cluster_too_small"] == 1


def test_stale_cluster_expires_by_time_not_count():
    ev = events_of(blob(60, 60, 200, 0, 10_000, 1))
    clu = EventClusterer(CFG, SENSOR)
    tr = tracks_at((60, 60), t_us=9_000)
    assert len(clu.process(batch(ev, 0, 10_000), tr)) == 1
    assert clu.n_active == 1
    # silence shorter than the timeout: still alive, but not re-published (no new events)
    assert clu.process(EventBatch(empty_events(), SENSOR, 10_000, 40_000), tr) == []
    assert clu.n_active == 1
    # the window (800 events) is far from full, yet the silent cluster expires by time
    assert clu.process(EventBatch(empty_events(), SENSOR, 40_000, 70_000), tr) == []
    assert clu.n_active == 0
    assert clu.stats.dropped["cluster_expired"] == 1
    assert clu.counters["expired_timeout"] == 1


def test_sparse_night_target_stays_one_cluster():
    # one event every 2 ms for 200 ms (500 ev/s, a dim walker at night): one cluster, kept
    t = np.arange(0, 200_000, 2_000)
    rng = np.random.default_rng(5)
    ev = make_events(t, 100 + rng.integers(-3, 4, len(t)), 80 + rng.integers(-3, 4, len(t)),
                     np.ones(len(t)))
    clu = EventClusterer(CFG, SENSOR)
    for a in range(0, 200_000, 10_000):
        clu.process(batch(ev, a, a + 10_000), tracks_at((100, 80), t_us=a + 9_000))
    assert clu.counters["created"] == 1 and clu.n_active == 1
    # members are limited to the 100 ms span: 50 events, not all 100
    assert next(iter(clu.clusters().values()))["n"] == CFG.window_span_us // 2_000


def test_capacity_overflow_is_counted():
    cfg = dataclasses.replace(CFG, max_clusters=4, min_corner_tracks=0)
    centres = [(30 + 60 * i, 50) for i in range(5)] + [(30, 200)]
    ev = events_of(*[blob(cx, cy, 100, 0, 10_000, i, sigma=1.0)
                     for i, (cx, cy) in enumerate(centres)])
    clu = EventClusterer(cfg, SENSOR)
    dets = clu.process(batch(ev, 0, 10_000))
    assert clu.n_active == 4 and len(dets) == 4
    assert clu.counters["capacity"] == 200
    assert clu.stats.dropped["cluster_capacity"] == 200
    assert int(np.count_nonzero(clu.last_labels == -1)) == 200


def test_count_window_limits_members():
    cfg = dataclasses.replace(CFG, window_events=100, min_corner_tracks=0)
    ev = events_of(blob(60, 60, 500, 0, 10_000, 1))
    dets = EventClusterer(cfg, SENSOR).process(batch(ev, 0, 10_000))
    assert len(dets) == 1 and dets[0].n_events == 100


def test_stats_and_labels():
    ev = events_of(blob(60, 60, 300, 0, 10_000, 1))
    clu = EventClusterer(CFG, SENSOR)
    dets = clu.process(batch(ev, 0, 10_000), tracks_at((60, 60), t_us=9_000))
    snap = clu.stats.snapshot()
    assert snap["events_in"] == 300 and snap["events_out"] == 300 and snap["batches"] == 1
    assert set(clu.last_labels.tolist()) == {dets[0].cluster_id}


def test_detection_json_round_trip():
    d = Detection(12, (1.0, 2.0, 5.0, 9.0), (3.0, 4.5), 20, 2, 0.25, 7)
    assert Detection.from_json(d.to_json()) == d
    with pytest.raises(ValueError, match="score"):
        Detection(0, (0, 0, 1, 1), (0, 0), 1, 0, 1.5)
    with pytest.raises(ValueError, match="x1 < x0"):
        Detection(0, (5, 0, 1, 1), (0, 0), 1, 0, 0.5)


def test_constructor_uses_config_capacities():
    cfg = ClusterConfig(window_events=64, max_clusters=8, sample_size=2)
    clu = EventClusterer(cfg, SENSOR)
    assert clu._ring_t.shape == (64,) and clu._samp.shape == (8, 2, 2)


def test_accepts_corner_tracker_structured_array():
    # the layout of payload.cornertracks.TRACK_DTYPE (id, x, y, t_last_us, n_updates, polarity)
    dt = np.dtype([("id", "<i8"), ("x", "<i2"), ("y", "<i2"), ("t_last_us", "<i8"),
                   ("n_updates", "<i4"), ("polarity", "u1")])
    arr = np.zeros(2, dt)
    arr["x"], arr["y"], arr["t_last_us"] = [60, 300], [60, 20], [9_000, 9_000]
    ev = events_of(blob(60, 60, 300, 0, 10_000, 1), blob(250, 180, 300, 0, 10_000, 2))
    dets = EventClusterer(CFG, SENSOR).process(batch(ev, 0, 10_000), arr)
    assert len(dets) == 1 and contains(dets[0], 60, 60)
    with pytest.raises(ValueError, match="t_last_us"):
        EventClusterer(CFG, SENSOR).process(batch(ev, 0, 10_000), np.zeros(2, [("x", "i2")]))


def test_detection_json_without_centroid_time_reads_as_unknown():
    d = Detection(12, (1.0, 2.0, 5.0, 9.0), (3.0, 4.5), 20, 2, 0.25, 7, 11)
    assert Detection.from_json(d.to_json()) == d
    old = {k: v for k, v in d.to_json().items() if k != "centroid_t_us"}  # a v1 log before it
    back = Detection.from_json(old)
    assert back.centroid_t_us == -1 and back.centroid_time_us == 12


def test_centroid_time_is_the_mean_time_of_the_members():
    # GIVEN a blob whose 300 events are spread evenly over 0-10 ms
    t = np.linspace(0, 9_999, 300).astype(np.int64)
    ev = make_events(t, np.full(300, 60), np.full(300, 60), np.ones(300))
    dets = EventClusterer(CFG, SENSOR).process(batch(ev, 0, 10_000), tracks_at((60, 60),
                                                                                t_us=9_000))
    # THEN the detection is stamped at its newest event and its centroid at their mean time
    assert len(dets) == 1
    assert dets[0].t_us == 9_999
    assert abs(dets[0].centroid_t_us - t.mean()) <= 1.0
