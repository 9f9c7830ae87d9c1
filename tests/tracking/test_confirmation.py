"""Confirmation needs motion, and the box size is a robust median (constructed detections)."""

from __future__ import annotations

import math

import numpy as np

from payload.config.schema import TrackingConfig
from payload.detection import Detection
from payload.track import Track, TrackStatus
from payload.tracking import MultiTargetTracker
from tests.tracking.helpers import SENSOR, STEP_US, det


def _confirmed(tracks: list[Track]) -> list[Track]:
    return [t for t in tracks if t.status is TrackStatus.CONFIRMED]


def _sway(cfg: TrackingConfig, amplitude_px: float, seconds: float = 5.0) -> tuple[int, int]:
    """A clutter source swaying in place at 0.5 Hz (plus 0.5 px centroid noise), detected
    every 10 ms package. Returns (confirmed snapshots, tracks started)."""
    rng = np.random.default_rng(5)
    tr = MultiTargetTracker(cfg, SENSOR)
    n_conf = 0
    for k in range(int(seconds * 1e6 / STEP_US)):
        t = k * STEP_US
        x = 120 + amplitude_px * math.sin(2 * math.pi * 0.5 * t * 1e-6) + rng.normal(0, 0.5)
        n_conf += len(_confirmed(tr.process([det(t, x, 90 + rng.normal(0, 0.5))], t)))
    return n_conf, tr.stats.dropped["no_motion"]


def test_clutter_swaying_in_place_never_confirms() -> None:
    # GIVEN texture swaying +-1.5 px in place (vibration, a bush), seen in every package
    cfg = TrackingConfig()
    assert cfg.confirm_min_displacement_px > 2 * 1.5
    n_conf, no_motion = _sway(cfg, 1.5)
    # THEN it never makes a confirmed track: each tentative track waits for the motion and
    # is deleted at confirm_max_age_us, the next one is born a package later (5 s / 0.51 s:
    # 9 tracks, counted as no_motion)
    assert n_conf == 0
    assert no_motion == int(5.0 * 1e6 // (cfg.confirm_max_age_us + STEP_US)) == 9


def test_the_motion_rule_is_what_rejects_the_swaying_clutter() -> None:
    # GIVEN the same source with the displacement rule off: it confirms (M of N alone)
    n_conf, no_motion = _sway(TrackingConfig(confirm_min_displacement_px=0.0), 1.5)
    assert n_conf > 400 and no_motion == 0


def test_walker_at_one_metre_per_second_confirms_within_40_packages() -> None:
    # GIVEN a walker at 1 m/s (15 px/s at 6.5 cm/px), centroid noise 1 px, one detection
    # per 10 ms package
    rng = np.random.default_rng(7)
    cfg = TrackingConfig()
    tr = MultiTargetTracker(cfg, SENSOR)
    first = None
    for k in range(100):
        t = k * STEP_US
        x = 60 + 15.0 * t * 1e-6 + rng.normal(0, 1.0)
        out = _confirmed(tr.process([det(t, x, 150 + rng.normal(0, 1.0))], t))
        if out and first is None:
            first = k
        if first is not None:
            # THEN once confirmed it stays confirmed, with one id
            assert [t.track_id for t in out] == [1]
    # THEN it confirms after its M hits, once it has moved the displacement (~0.27 s + lag)
    assert first is not None
    assert cfg.confirm_hits - 1 <= first <= 40


def test_fast_target_confirms_at_its_mth_hit() -> None:
    # GIVEN a car at 100 px/s: the displacement is there before the hits
    cfg = TrackingConfig()
    tr = MultiTargetTracker(cfg, SENSOR)
    statuses = [tr.process([det(k * STEP_US, 40 + k * 1.0, 120)], k * STEP_US)[0].status
                for k in range(30)]
    assert statuses.index(TrackStatus.CONFIRMED) == cfg.confirm_hits - 1


def test_pending_track_without_support_is_deleted() -> None:
    # GIVEN a static source with its M hits, waiting for motion, that then stops being detected
    cfg = TrackingConfig()
    tr = MultiTargetTracker(cfg, SENSOR)
    for k in range(cfg.confirm_hits + 2):
        tr.process([det(k * STEP_US, 200, 100)], k * STEP_US)
    assert [t.status for t in tr.tracks()] == [TrackStatus.TENTATIVE]
    k0 = cfg.confirm_hits + 2
    for k in range(k0, k0 + cfg.coast_after_us // STEP_US + 1):
        tr.process([], k * STEP_US)
    # THEN it is gone after coast_after_us unsupported, counted as tentative_unsupported
    assert tr.tracks() == []
    assert tr.stats.dropped["tentative_unsupported"] == 1


def _box_det(t_us: int, x: float, y: float, w: float, h: float) -> Detection:
    return Detection(t_us=t_us, box_px=(x - w / 2, y - h / 2, x + w / 2, y + h / 2),
                     centroid_px=(x, y), n_events=50, n_corner_tracks=3, score=1.0)


def test_box_size_ignores_a_merged_cluster_and_follows_a_lasting_change() -> None:
    # GIVEN a walker box 12 x 16 px moving at 50 px/s; at package 30 the cluster merges with a
    # crown for one package (90 x 80 px box); from package 60 on its box is 20 x 20 px
    cfg = TrackingConfig()
    tr = MultiTargetTracker(cfg, SENSOR)
    sizes = []
    for k in range(140):
        t = k * STEP_US
        w, h = (90.0, 80.0) if k == 30 else ((20.0, 20.0) if k >= 60 else (12.0, 16.0))
        out = tr.process([_box_det(t, 40 + 0.5 * k, 120, w, h)], t)
        b = out[0].box_px
        sizes.append((b[2] - b[0], b[3] - b[1]))
    # THEN the one huge box does not change the track's box
    assert sizes[30] == (12.0, 16.0)
    # THEN a lasting change is followed once it is the majority of the window
    half = cfg.size_window_hits // 2
    assert sizes[60 + half - 2] == (12.0, 16.0)
    assert sizes[60 + half + 1] == (20.0, 20.0)
    # THEN size_window_hits=1 is the last detection's size (the old behaviour)
    tr1 = MultiTargetTracker(TrackingConfig(size_window_hits=1), SENSOR)
    for k in range(31):
        w, h = (90.0, 80.0) if k == 30 else (12.0, 16.0)
        out = tr1.process([_box_det(k * STEP_US, 40 + 0.5 * k, 120, w, h)], k * STEP_US)
    assert out[0].box_px[2] - out[0].box_px[0] == 90.0


def _walker_with_gap(cfg: TrackingConfig, gap: range) -> list[tuple[int, int]]:
    """A walker at 40 px/s, lost during ``gap`` (package indices); (package, id) of every
    confirmed snapshot."""
    tr = MultiTargetTracker(cfg, SENSOR)
    seen = []
    for k in range(200):
        t = k * STEP_US
        dets = [] if k in gap else [det(t, 40 + 40.0 * t * 1e-6, 130 + 10.0 * t * 1e-6)]
        seen += [(k, tk.track_id) for tk in _confirmed(tr.process(dets, t))]
    return seen


def test_target_lost_beyond_the_coast_timeout_is_reidentified_with_its_id() -> None:
    # GIVEN a walker not detected for 0.5 s (longer than the 0.3 s coast timeout: its track
    # is deleted), then seen again on its course
    cfg = TrackingConfig()
    assert cfg.coast_timeout_us < 500_000 <= cfg.reid_window_us
    seen = _walker_with_gap(cfg, range(60, 110))
    # THEN after the gap it is confirmed again with its first id: no id switch
    assert {i for k, i in seen if k < 60} == {1}
    after = {i for k, i in seen if k >= 110}
    assert after == {1}
    # THEN with re-identification off, the same walker comes back under a new id
    seen_off = _walker_with_gap(TrackingConfig(reid_window_us=0), range(60, 110))
    assert {i for k, i in seen_off if k >= 110} == {2}


def test_track_confirmed_at_birth_is_reidentified_too() -> None:
    # GIVEN 1-hit confirmation without the motion rule: a track is confirmed at its birth
    cfg = TrackingConfig(confirm_hits=1, confirm_window=1, confirm_min_displacement_px=0.0)
    seen = _walker_with_gap(cfg, range(60, 110))
    # THEN the walker lost beyond the coast timeout still comes back with its id
    assert {i for k, i in seen if k < 60} == {1}
    assert {i for k, i in seen if k >= 110} == {1}


def test_new_target_elsewhere_does_not_take_a_lost_id() -> None:
    # GIVEN a walker whose track timed out, and a new target 150 px away from its prediction
    cfg = TrackingConfig()
    tr = MultiTargetTracker(cfg, SENSOR)
    for k in range(60):
        t = k * STEP_US
        tr.process([det(t, 40 + 40.0 * t * 1e-6, 130)], t)
    ids = set()
    for k in range(60, 160):
        t = k * STEP_US
        dets = [det(t, 200 + 40.0 * t * 1e-6, 40)] if k >= 100 else []
        out = _confirmed(tr.process(dets, t))
        if k >= 100:
            ids |= {tk.track_id for tk in out}
    # THEN the new target gets a fresh id
    assert ids == {2}
    assert "reidentified" not in tr.stats.gauges
