"""ModeSelector: detect mode / track mode with constructed tracks and packages."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from payload.config.schema import ModeConfig, PayloadConfig
from payload.detection import Detection
from payload.events import EventBatch, make_events
from payload.track import Track, TrackStatus
from payload.tracking.modes import Mode, ModeSelector
from payload.tracking.stage import TrackingStage
from tests.tracking.helpers import SENSOR, STEP_US, det

# the blobs here stand still: the tracker's motion rule is off, the modes are under test
_STATIC_CFG = dataclasses.replace(
    PayloadConfig(), tracking=dataclasses.replace(PayloadConfig().tracking,
                                                  confirm_min_displacement_px=0.0))

I4 = tuple(tuple(float(i == j) for j in range(4)) for i in range(4))


def _track(tid: int, x: float, y: float, t_us: int, vx: float = 0.0,
           status: TrackStatus = TrackStatus.CONFIRMED) -> Track:
    return Track(tid, t_us, (x, y, vx, 0.0), I4, (x - 5, y - 5, x + 5, y + 5), status, 10, 0)  # type: ignore[arg-type]


def _pkg(t0: int, xy: list[tuple[int, int]]) -> EventBatch:
    x = np.array([p[0] for p in xy], dtype=np.int64)
    y = np.array([p[1] for p in xy], dtype=np.int64)
    t = np.linspace(t0, t0 + STEP_US - 1, len(xy)).astype(np.int64)
    return EventBatch(make_events(t, x, y, np.zeros(len(xy))), SENSOR, t0, t0 + STEP_US)


def _blob(rng: np.random.Generator, x: float, y: float, n: int) -> list[tuple[int, int]]:
    return list(zip(rng.integers(int(x) - 5, int(x) + 5, n).tolist(),
                    rng.integers(int(y) - 5, int(y) + 5, n).tolist(), strict=True))


def _noise(rng: np.random.Generator, n: int) -> list[tuple[int, int]]:
    return list(zip(rng.integers(0, 346, n).tolist(), rng.integers(0, 260, n).tolist(),
                    strict=True))


def test_track_mode_keeps_only_events_in_the_swept_dilated_box() -> None:
    # GIVEN a confirmed track at (100, 100), 10x10 box, moving +1000 px/s; margin 5 px
    sel = ModeSelector(ModeConfig(enabled=True, roi_margin_px=5.0, detect_period_us=10**6,
                                  detect_span_us=0),
                       SENSOR)
    assert sel.process(_pkg(0, [(5, 5)]), [_track(1, 100, 100, 0)]).events.size == 1  # full
    # WHEN the next 10 ms package comes: region x [90, 120) (10 px of sweep), y [90, 110)
    pts = [(89, 100), (90, 100), (119, 100), (120, 100), (100, 89), (100, 90), (100, 109),
           (100, 110), (300, 200)]
    out = sel.process(_pkg(STEP_US, pts), [_track(1, 100, 100, STEP_US, vx=1000.0)])
    # THEN pixel centres inside the region pass, everything else is counted
    got = list(zip(out.events["x"].tolist(), out.events["y"].tolist(), strict=True))
    assert got == [(90, 100), (119, 100), (100, 90), (100, 109)]
    assert sel.stats.dropped["outside_roi"] == 5
    assert sel.mode is Mode.TRACK and sel.stats.gauges["mode"] == 1.0
    assert sel.stats.gauges["full_pass"] == 0.0
    assert (out.t_begin_us, out.t_end_us) == (STEP_US, 2 * STEP_US)


def test_regions_are_clipped_and_only_live_statuses_count() -> None:
    sel = ModeSelector(ModeConfig(enabled=True, roi_margin_px=10.0, include_coasting=False),
                       SENSOR)
    tracks = [_track(1, 2, 255, 0), _track(2, 50, 50, 0, status=TrackStatus.COASTING),
              _track(3, 80, 80, 0, status=TrackStatus.DELETED),
              _track(4, 200, 100, 0, status=TrackStatus.TENTATIVE)]
    assert sel.regions(tracks, 0).tolist() == [[0.0, 240.0, 17.0, 260.0],
                                               [185.0, 85.0, 215.0, 115.0]]


def test_full_sensor_pass_every_detect_period() -> None:
    # GIVEN a healthy track and 100 noise events per 10 ms package, full pass every 100 ms
    rng = np.random.default_rng(1)
    sel = ModeSelector(ModeConfig(enabled=True, detect_period_us=100_000, detect_span_us=0),
                       SENSOR)
    full = []
    for k in range(50):
        out = sel.process(_pkg(k * STEP_US, _noise(rng, 100)), [_track(1, 100, 100, k * STEP_US)])
        full.append(len(out) == 100)
        assert bool(sel.stats.gauges["full_pass"]) == full[-1]
    # THEN packages 0, 10, 20, 30, 40 see everything, the others only the region
    assert [k for k, f in enumerate(full) if f] == [0, 10, 20, 30, 40]
    assert sel.stats.gauges["full_passes"] == 5.0
    assert sel.stats.events_in - sel.stats.events_out == sel.stats.dropped["outside_roi"] > 0
    assert sel.stats.gauges["mode_switches"] == 1.0  # detect -> track once


def test_a_full_pass_spans_detect_span_us() -> None:
    sel = ModeSelector(ModeConfig(enabled=True, detect_period_us=100_000, detect_span_us=25_000),
                       SENSOR)
    full = [len(sel.process(_pkg(k * STEP_US, [(300, 200)]), [_track(1, 100, 100, k * STEP_US)]))
            for k in range(35)]
    assert [k for k, f in enumerate(full) if f] == [0, 1, 2, 10, 11, 12, 20, 21, 22, 30, 31, 32]
    assert sel.stats.gauges["full_passes"] == 4.0


def test_disabled_or_no_confirmed_track_is_detect_mode() -> None:
    rng = np.random.default_rng(2)
    pkg = _pkg(0, _noise(rng, 50))
    off = ModeSelector(ModeConfig(enabled=False), SENSOR)
    on = ModeSelector(ModeConfig(enabled=True), SENSOR)
    for _ in range(3):
        assert len(off.process(pkg, [_track(1, 100, 100, 0)])) == 50
        assert len(on.process(pkg, [_track(1, 100, 100, 0, status=TrackStatus.TENTATIVE)])) == 50
    assert off.mode is Mode.DETECT and on.mode is Mode.DETECT
    assert not off.stats.dropped and not on.stats.dropped


def _detect(roi: EventBatch, targets: list[tuple[float, float]], t_us: int) -> list[Detection]:
    """A stand-in detector: a target is detected when 20+ of the kept events lie on it."""
    x, y = roi.events["x"], roi.events["y"]
    return [det(t_us, tx, ty) for tx, ty in targets
            if np.count_nonzero((abs(x - tx) <= 5) & (abs(y - ty) <= 5)) >= 20]


def test_fallback_when_the_checker_fails_all_tracks() -> None:
    # GIVEN the real tracking stage and a target whose events stop at package 30
    rng = np.random.default_rng(3)
    stage = TrackingStage(_STATIC_CFG, SENSOR, None)
    sel = ModeSelector(ModeConfig(enabled=True, detect_period_us=10**6, detect_span_us=0),
                       SENSOR)
    tracks: list[Track] = []
    modes, full = [], []
    for k in range(60):
        t0 = k * STEP_US
        pkg = _pkg(t0, _noise(rng, 200) + (_blob(rng, 150, 100, 40) if k < 30 else []))
        roi = sel.process(pkg, tracks)
        modes.append(sel.mode)
        full.append(len(roi) == len(pkg))
        # a stale cluster keeps being reported: only the checker can see the support is gone
        tracks = stage.process(pkg, pkg, [det(t0 + STEP_US, 150, 100)])
    first = modes.index(Mode.TRACK)
    assert all(m is Mode.TRACK for m in modes[first:30])
    assert not any(full[first:30])
    # THEN the checker fails the track, it coasts, and the next package is a full detect pass
    fail = modes.index(Mode.DETECT, first)
    assert 30 < fail < 40
    assert full[fail]
    assert stage.tracker.stats.dropped["checker_coasted"] >= 1


def test_new_target_away_from_tracks_is_found_at_the_next_full_pass() -> None:
    # GIVEN target A tracked from the start; B appears far away at package 25; full pass 100 ms
    rng = np.random.default_rng(4)
    stage = TrackingStage(_STATIC_CFG, SENSOR, None)
    sel = ModeSelector(ModeConfig(enabled=True, detect_period_us=100_000, detect_span_us=0),
                       SENSOR)
    tracks: list[Track] = []
    seen_b, confirmed_b, full = [], [], []
    for k in range(60):
        t0 = k * STEP_US
        targets = [(60.0, 60.0)] + ([(280.0, 200.0)] if k >= 25 else [])
        pts = _noise(rng, 100)
        for tx, ty in targets:
            pts += _blob(rng, tx, ty, 40)
        pkg = _pkg(t0, pts)
        dets = _detect(sel.process(pkg, tracks), targets, t0 + STEP_US)
        full.append(sel.stats.gauges["full_pass"] == 1.0)
        seen_b.append(any(d.centroid_px[0] > 200 for d in dets))
        tracks = stage.process(pkg, pkg, dets)
        confirmed_b.append(any(t.status is TrackStatus.CONFIRMED and t.state[0] > 200
                               for t in tracks))
    assert sel.mode is Mode.TRACK
    # THEN B is invisible in track mode until the next full pass, then kept (its
    # tentative track has a region) until it is confirmed after its M hits
    next_full = full.index(True, 25)
    assert 25 < next_full <= 25 + 10  # B appeared between full passes
    assert seen_b.index(True) == next_full
    assert all(seen_b[next_full:])
    assert confirmed_b.index(True) == next_full + _STATIC_CFG.tracking.confirm_hits - 1
    assert not any(full[next_full + 1:next_full + 10])


def test_constructor_validation() -> None:
    with pytest.raises(TypeError, match="ModeConfig"):
        ModeSelector(PayloadConfig(), SENSOR)  # type: ignore[arg-type]
    with pytest.raises(TypeError, match="Sensor"):
        ModeSelector(ModeConfig(), (346, 260))  # type: ignore[arg-type]


def test_pipeline_on_the_simulator_enters_track_mode_and_skips_events() -> None:
    from payload.bench_pipeline import sim_stream
    from payload.records import Lighting, MotionLevel
    from payload.tracking.bench_modes import run

    stream = sim_stream(Lighting.DAY, MotionLevel.HOVER, 346, 260, 1.0, seed=1)
    off, on = run(stream, enabled=False), run(stream, enabled=True)
    assert off["track_pkg_frac"] == 0.0 and off["skipped_frac"] == 0.0
    assert on["track_pkg_frac"] > 0.3  # targets confirmed within the first ~0.1 s
    assert 0.0 < on["full_pkg_frac"] < 1.0
    assert on["skipped_frac"] > 0.0
