"""MultiTargetTracker on constructed detections with known answers."""

from __future__ import annotations

import numpy as np
import pytest

from payload.config.schema import TrackingConfig
from payload.detection import Detection
from payload.track import Track, TrackStatus
from payload.tracking import MultiTargetTracker
from tests.tracking.helpers import SENSOR, STEP_US, det


def _by_id(tracks: list[Track]) -> dict[int, Track]:
    return {t.track_id: t for t in tracks}


def _confirmed(tracks: list[Track]) -> list[Track]:
    return [t for t in tracks if t.status is TrackStatus.CONFIRMED]


def test_single_target_confirms_after_m_hits_and_estimates_velocity() -> None:
    # GIVEN a target moving at (+100, -50) px/s detected every 10 ms
    cfg = TrackingConfig()
    tr = MultiTargetTracker(cfg, SENSOR)
    statuses = []
    for k in range(60):
        t = k * STEP_US
        out = tr.process([det(t, 50 + 100 * t * 1e-6, 200 - 50 * t * 1e-6)], t)
        statuses.append(out[0].status)
    # THEN it is tentative for the first M-1 updates, confirmed from the M-th on, with id 1
    m = cfg.confirm_hits
    assert statuses[: m - 1] == [TrackStatus.TENTATIVE] * (m - 1)
    assert set(statuses[m - 1:]) == {TrackStatus.CONFIRMED}
    last = out[0]
    assert last.track_id == 1
    assert last.state[2] == pytest.approx(100.0, abs=2.0)
    assert last.state[3] == pytest.approx(-50.0, abs=2.0)
    assert last.box_px[2] - last.box_px[0] == pytest.approx(10.0)


def test_crossing_targets_keep_their_ids() -> None:
    # GIVEN two targets whose paths cross in the middle of the image, with centroid noise
    rng = np.random.default_rng(3)
    tr = MultiTargetTracker(TrackingConfig(), SENSOR)
    ids_a: set[int] = set()
    ids_b: set[int] = set()
    for k in range(100):
        t = k * STEP_US
        s = k / 99
        a = (40 + 260 * s, 80 + 100 * s)
        b = (40 + 260 * s, 180 - 100 * s)
        dets = [det(t, a[0] + rng.normal(0, 0.7), a[1] + rng.normal(0, 0.7)),
                det(t, b[0] + rng.normal(0, 0.7), b[1] + rng.normal(0, 0.7))]
        out = _confirmed(tr.process(dets, t))
        # WHEN both are confirmed, away from the crossing itself (boxes overlap there)
        if len(out) == 2 and abs(a[1] - b[1]) > 12:
            for truth, ids in ((a, ids_a), (b, ids_b)):
                near = min(out, key=lambda tk: np.hypot(tk.state[0] - truth[0],
                                                        tk.state[1] - truth[1]))
                ids.add(near.track_id)
    # THEN each target was followed by one id only, and the ids differ
    assert len(ids_a) == 1 and len(ids_b) == 1
    assert ids_a != ids_b


def test_vanishing_target_coasts_and_recovers_with_same_id() -> None:
    # GIVEN a target at 80 px/s that is not detected for 250 ms (occluded; the coast timeout
    # is 300 ms), then reappears
    cfg = TrackingConfig()
    assert cfg.coast_timeout_us > 250_000
    tr = MultiTargetTracker(cfg, SENSOR)
    seen: dict[int, set[TrackStatus]] = {}
    for k in range(120):
        t = k * STEP_US
        x = 40 + 80 * t * 1e-6
        dets = [] if 40 <= k < 65 else [det(t, x, 130)]
        for tk in tr.process(dets, t):
            seen.setdefault(k, set()).add(tk.status)
            last = tk
    # THEN it coasts during the gap (after coast_after_us), is back confirmed after it,
    # and there was only ever one track, id 1
    assert TrackStatus.COASTING in seen[60]
    assert seen[119] == {TrackStatus.CONFIRMED}
    assert last.track_id == 1
    assert tr.stats.dropped.get("coast_timeout", 0) == 0


def test_target_leaving_the_image_is_deleted() -> None:
    # GIVEN a target moving right at 200 px/s that goes past the right edge (346 px)
    tr = MultiTargetTracker(TrackingConfig(), SENSOR)
    deleted = []
    for k in range(120):
        t = k * STEP_US
        x = 250 + 200 * t * 1e-6
        dets = [det(t, x, 100)] if x < 346 else []
        out = tr.process(dets, t)
        deleted += [tk for tk in out if tk.status is TrackStatus.DELETED]
    # THEN it is reported deleted once, for leaving the image, and nothing is left
    assert [d.track_id for d in deleted] == [1]
    assert tr.stats.dropped["left_image"] == 1
    assert tr.tracks() == []


def test_target_gone_longer_than_coast_timeout_is_deleted() -> None:
    cfg = TrackingConfig(coast_timeout_us=500_000, confirm_min_displacement_px=0.0)
    tr = MultiTargetTracker(cfg, SENSOR)
    for k in range(20):
        tr.process([det(k * STEP_US, 170, 130)], k * STEP_US)
    t_last = 19 * STEP_US
    statuses = {}
    for k in range(20, 80):
        t = k * STEP_US
        statuses[t - t_last] = {tk.status for tk in tr.process([], t)}
    assert statuses[400_000] == {TrackStatus.COASTING}
    assert statuses[500_000] == {TrackStatus.DELETED}
    assert tr.stats.dropped["coast_timeout"] == 1
    assert tr.tracks() == []


def test_clutter_never_makes_confirmed_tracks() -> None:
    # GIVEN 5 uniformly random detections per update for 10 s (1000 updates)
    rng = np.random.default_rng(11)
    tr = MultiTargetTracker(TrackingConfig(), SENSOR)
    n_confirmed = 0
    for k in range(1000):
        t = k * STEP_US
        xy = rng.uniform((5, 5), (341, 255), (5, 2))
        out = tr.process([det(t, x, y) for x, y in xy], t)
        n_confirmed += len(_confirmed(out))
    # THEN no track was ever confirmed, every tentative track expired and was counted
    assert n_confirmed == 0
    assert tr.stats.dropped["tentative_expired"] > 1000


def test_duplicate_detection_of_a_tracked_target_does_not_start_a_track() -> None:
    tr = MultiTargetTracker(TrackingConfig(), SENSOR)
    for k in range(10):
        t = k * STEP_US
        out = tr.process([det(t, 100, 100), det(t, 101.5, 100.5)], t)
    assert len(out) == 1
    assert tr.stats.dropped["duplicate_detections"] == 10


def test_checker_verdict_sends_confirmed_track_to_coasting_and_hit_recovers_it() -> None:
    tr = MultiTargetTracker(TrackingConfig(confirm_min_displacement_px=0.0), SENSOR)
    for k in range(20):
        out = tr.process([det(k * STEP_US, 100, 100)], k * STEP_US)
    assert out[0].status is TrackStatus.CONFIRMED
    assert tr.coast(out[0].track_id)
    assert tr.tracks()[0].status is TrackStatus.COASTING
    out = tr.process([det(20 * STEP_US, 100, 100)], 20 * STEP_US)
    assert out[0].status is TrackStatus.CONFIRMED and out[0].track_id == 1


def test_ids_are_per_instance() -> None:
    a = MultiTargetTracker(TrackingConfig(), SENSOR)
    b = MultiTargetTracker(TrackingConfig(), SENSOR)
    for tr in (a, b):
        out = tr.process([det(0, 50, 50), det(0, 200, 200)], 0)
        assert sorted(t.track_id for t in out) == [1, 2]


def test_time_going_backwards_is_an_error() -> None:
    tr = MultiTargetTracker(TrackingConfig(), SENSOR)
    tr.process([], 1000)
    with pytest.raises(ValueError, match="backwards"):
        tr.process([], 999)


def _walker(tr: MultiTargetTracker, n: int) -> int:
    """A walker at 20 px/s along y = 100, detected for ``n`` 10 ms packages; its last time."""
    for k in range(n):
        t = k * STEP_US
        tr.process([det(t, 60 + 20 * t * 1e-6, 100)], t)
    return (n - 1) * STEP_US


def test_track_does_not_take_a_far_detection_after_a_gap_in_the_stream() -> None:
    # GIVEN a confirmed walker, then no package for 2 s (a stalled source), then a detection
    # 130 px from its prediction: inside the gate of a covariance grown over 2 s
    cfg = TrackingConfig()
    tr = MultiTargetTracker(cfg, SENSOR)
    t_last = _walker(tr, 100)
    assert [t.status for t in tr.tracks()] == [TrackStatus.CONFIRMED]
    t = t_last + 2_000_000
    out = _by_id(tr.process([det(t, 250, 200)], t))
    # THEN the walker's track ended at its coast timeout (it is not moved onto the newcomer,
    # which starts a tentative track of its own)
    assert out[1].status is TrackStatus.DELETED
    assert tr.stats.dropped["coast_timeout"] == 1
    assert out[2].status is TrackStatus.TENTATIVE
    assert out[2].position_px == (250.0, 200.0)


def test_tentative_track_does_not_take_a_far_detection_after_a_gap_in_the_stream() -> None:
    # GIVEN a tentative track with 5 hits (of the 15 it needs), then no package for 1 s
    tr = MultiTargetTracker(TrackingConfig(), SENSOR)
    t_last = _walker(tr, 5)
    t = t_last + 1_000_000
    out = _by_id(tr.process([det(t, 200, 180)], t))
    # THEN it expired: the detection 140 px away starts a track, it adds no sixth hit
    assert out[1].status is TrackStatus.DELETED
    assert tr.stats.dropped["tentative_expired"] == 1
    assert out[2].status is TrackStatus.TENTATIVE and out[2].hits == 1


def test_lost_id_is_not_handed_on_after_a_gap_longer_than_the_reid_window() -> None:
    # GIVEN a confirmed walker, then no package for 2 s: its coast timeout (0.3 s) and the
    # re-identification window after it (1.5 s) both passed inside the gap
    cfg = TrackingConfig()
    assert cfg.coast_timeout_us + cfg.reid_window_us < 2_000_000
    tr = MultiTargetTracker(cfg, SENSOR)
    t0 = _walker(tr, 100) + 2_000_000
    ids = set()
    for k in range(60):
        # WHEN a new target appears 80 px from the lost walker's prediction and confirms
        t = t0 + k * STEP_US
        dets = [det(t, 150 + 40 * k * STEP_US * 1e-6, 180)] if k else []
        ids |= {tk.track_id for tk in _confirmed(tr.process(dets, t))}
    # THEN it gets a fresh id, not the walker's
    assert ids == {2}
    assert "reidentified" not in tr.stats.gauges


def _shadowed(t_us: int, x: float) -> Detection:
    """A walker's detection: member bounds 10 x 30 px (its body at the top, a sparse sun
    shadow below), the members' spread that of the 10 x 10 px body."""
    return Detection(t_us=t_us, box_px=(x - 5, 100.0, x + 5, 130.0), centroid_px=(x, 105.0),
                     n_events=200, n_corner_tracks=3, score=1.0, spread_px=(2.9, 2.9))


def test_reported_box_is_compact_and_the_region_keeps_the_bounds() -> None:
    # GIVEN a walker whose clusters hold its shadow (bounds 10 x 30 px, spread of 10 x 10)
    tr = MultiTargetTracker(TrackingConfig(box_sigma=1.5), SENSOR)
    for k in range(40):
        t = k * STEP_US
        out = tr.process([_shadowed(t, 50 + 0.3 * k)], t)
    (track,) = _confirmed(out)
    # THEN the reported box is centroid +- (1.5 sigma + half a pixel) within the bounds:
    # 9.7 x 9.7 px around the body, not 10 x 30
    w, h = track.box_px[2] - track.box_px[0], track.box_px[3] - track.box_px[1]
    assert (w, h) == pytest.approx((9.7, 9.7))
    # AND its region (track-mode ROI, checker) keeps the bounds' size, centred alike
    assert track.extent_px is not None and track.region_px == track.extent_px
    ew, eh = track.extent_px[2] - track.extent_px[0], track.extent_px[3] - track.extent_px[1]
    assert (ew, eh) == pytest.approx((10.0, 30.0))
    cx, cy = (track.box_px[0] + track.box_px[2]) / 2, (track.box_px[1] + track.box_px[3]) / 2
    assert cx == pytest.approx((track.extent_px[0] + track.extent_px[2]) / 2)
    assert cy == pytest.approx((track.extent_px[1] + track.extent_px[3]) / 2)
    # AND box_sigma 0 reports the bounds
    tr0 = MultiTargetTracker(TrackingConfig(box_sigma=0.0), SENSOR)
    for k in range(40):
        out0 = tr0.process([_shadowed(k * STEP_US, 50 + 0.3 * k)], k * STEP_US)
    (t0,) = _confirmed(out0)
    assert (t0.box_px[2] - t0.box_px[0], t0.box_px[3] - t0.box_px[1]) == pytest.approx((10, 30))


def test_a_track_read_back_without_extent_uses_its_box_as_region() -> None:
    tr = MultiTargetTracker(TrackingConfig(), SENSOR)
    for k in range(30):
        out = tr.process([det(k * STEP_US, 100.0, 100.0 + 0.5 * k)], k * STEP_US)
    back = Track.from_json(out[0].to_json())
    assert back.extent_px is None and back.region_px == back.box_px
