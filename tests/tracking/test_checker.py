"""TrackingChecker: event support of confirmed tracks, with constructed packages."""

from __future__ import annotations

import numpy as np
import pytest

from payload.config.schema import TrackCheckConfig, TrackingConfig
from payload.events import EventBatch, make_events
from payload.track import Track, TrackStatus
from payload.tracking import MultiTargetTracker
from payload.tracking.checker import TrackingChecker
from tests.tracking.helpers import SENSOR, STEP_US, det

I4 = tuple(tuple(float(i == j) for j in range(4)) for i in range(4))


def _track(tid: int, x: float, y: float, t_us: int,
           status: TrackStatus = TrackStatus.CONFIRMED) -> Track:
    return Track(tid, t_us, (x, y, 0.0, 0.0), I4, (x - 5, y - 5, x + 5, y + 5), status, 10, 0)  # type: ignore[arg-type]


def _batch(rng, t0: int, targets: list[tuple[float, float, int]], noise: int = 200) -> EventBatch:
    """One package: ``n`` events in a 10x10 box around each target + uniform noise."""
    xs, ys = [rng.integers(0, 346, noise)], [rng.integers(0, 260, noise)]
    for x, y, n in targets:
        xs.append(np.clip(rng.integers(int(x) - 5, int(x) + 5, n), 0, 345))
        ys.append(np.clip(rng.integers(int(y) - 5, int(y) + 5, n), 0, 259))
    order = rng.permutation(sum(len(v) for v in xs))  # target events spread over the package
    x, y = np.concatenate(xs)[order], np.concatenate(ys)[order]
    t = np.sort(rng.integers(t0, t0 + STEP_US, len(x)))
    ev = make_events(t, x, y, np.zeros(len(x)))
    return EventBatch(ev, SENSOR, t0, t0 + STEP_US)


def test_supported_track_stays_healthy_and_lost_support_fails_at_once() -> None:
    # GIVEN a confirmed track whose box fires 30 events per 10 ms package, then nothing
    rng = np.random.default_rng(0)
    chk = TrackingChecker(TrackCheckConfig(), SENSOR)
    verdicts = []
    for k in range(80):
        t0 = k * STEP_US
        n = 30 if k < 50 else 0
        rep = chk.process(_batch(rng, t0, [(100, 100, n)]), [_track(1, 100, 100, t0)])
        verdicts.append(1 in rep.healthy)
        if rep.failed:
            break
    # THEN it is healthy for the 50 supported packages and fails in the first empty one
    assert verdicts[:50] == [True] * 50
    assert verdicts[50:] == [False] and k == 50
    assert chk.healthy_tracks() == ()
    assert chk.stats.dropped["failed_checks"] == 1


def test_halved_rate_and_short_packages_do_not_fail() -> None:
    # 30 events per package for 0.5 s, then 15, then 2 ms packages (6 events each)
    rng = np.random.default_rng(1)
    chk = TrackingChecker(TrackCheckConfig(), SENSOR)
    for k in range(100):
        n = 30 if k < 50 else 15
        rep = chk.process(_batch(rng, k * STEP_US, [(200, 120, n)]), [_track(3, 200, 120, k * STEP_US)])
        assert rep.healthy == (3,)
    t = 100 * STEP_US
    for _ in range(100):
        ev = _batch(rng, t, [(200, 120, 15)], noise=40).events  # 15 per 10 ms, cut to 2 ms
        short = EventBatch(ev[ev["t"] < t + 2_000], SENSOR, t, t + 2_000)
        assert chk.process(short, [_track(3, 200, 120, t)]).healthy == (3,)
        t += 2_000


def test_track_without_any_events_fails_after_warmup_and_others_are_unaffected() -> None:
    rng = np.random.default_rng(2)
    cfg = TrackCheckConfig(warmup_us=50_000)
    chk = TrackingChecker(cfg, SENSOR)
    failed_at = None
    for k in range(10):
        tracks = [_track(1, 100, 100, k * STEP_US), _track(2, 250, 200, k * STEP_US),
                  _track(9, 50, 50, k * STEP_US, TrackStatus.COASTING)]
        rep = chk.process(_batch(rng, k * STEP_US, [(100, 100, 30)], noise=0), tracks)
        assert 9 not in rep.healthy and 9 not in rep.failed  # coasting: not checked
        if 2 in rep.failed and failed_at is None:
            failed_at = (k + 1) * STEP_US
        assert 1 in rep.healthy
    assert failed_at == cfg.warmup_us


def test_checker_drives_tracker_to_coasting_and_detect_mode_fallback() -> None:
    # GIVEN a tracker fed by a detection that persists (a stale cluster) while the events stop
    # (a static one: the tracker's motion rule is off, the checker is under test)
    rng = np.random.default_rng(3)
    tracker = MultiTargetTracker(TrackingConfig(confirm_min_displacement_px=0.0), SENSOR)
    chk = TrackingChecker(TrackCheckConfig(), SENSOR)
    detect_mode = []
    for k in range(60):
        t0 = k * STEP_US
        tracks = tracker.process([det(t0 + STEP_US, 150, 100)], t0 + STEP_US)
        rep = chk.process(_batch(rng, t0, [(150, 100, 40 if k < 30 else 0)]), tracks)
        for tid in rep.failed:
            assert tracker.coast(tid)
        detect_mode.append(not chk.healthy_tracks())
    # THEN: detect mode until confirmation, track mode while supported, detect mode after
    first_track = detect_mode.index(False)
    assert first_track == TrackingConfig().confirm_hits - 1
    assert not any(detect_mode[first_track:30])
    assert detect_mode[30]
    assert tracker.stats.dropped["checker_coasted"] >= 1


def test_constructor_validation() -> None:
    with pytest.raises(TypeError, match="TrackCheckConfig"):
        TrackingChecker(TrackingConfig(), SENSOR)  # type: ignore[arg-type]
    with pytest.raises(TypeError, match="Sensor"):
        TrackingChecker(TrackCheckConfig(), (346, 260))  # type: ignore[arg-type]
