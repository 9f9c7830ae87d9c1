"""The simulator against its own ground truth, and the stream contract it must keep."""

from __future__ import annotations

import dataclasses
import itertools
import math

import numpy as np
import pytest

from payload.config.schema import SimConfig
from payload.errors import ConfigError
from payload.events import EVENT_DTYPE
from payload.geodesy import enu_to_latlon, latlon_to_enu
from payload.records import Lighting, MotionLevel, TargetKind
from payload.sources.base import Source
from payload.sources.sim import SimSource

# Small and short where the behaviour allows it: the whole file stays well under a minute.
SMALL = dict(width_px=128, height_px=96, focal_px=120.0, ground_tile_px=1024)
NO_TARGETS = dict(n_people=0, n_vehicles=0, n_distractors=0)
STILL = dict(vibration_amp_deg=0.01, hover_drift_m=0.05)


def run(cfg: SimConfig) -> tuple[list, np.ndarray, np.ndarray]:
    src = SimSource(cfg)
    batches, labels = [], []
    for b, lab in src.iter_labelled():
        batches.append(b)
        labels.append(lab)
    ev = np.concatenate([b.events for b in batches]) if batches else np.zeros(0, EVENT_DTYPE)
    return batches, ev, np.concatenate(labels)


def test_protocol_and_info() -> None:
    src = SimSource(SimConfig(duration_s=0.01, **SMALL))
    assert isinstance(src, Source)
    assert src.sensor.width_px == 128 and src.sensor.height_px == 96
    assert src.sensor.name == "sim-davis346"
    info = src.info
    assert info.source_kind == "sim" and info.has_truth
    assert info.lighting is Lighting.DAY and info.motion is MotionLevel.HOVER
    assert info.camera is not None and info.camera.fx_px == 120.0
    assert (info.camera.cx_px, info.camera.cy_px) == (64.0, 48.0)
    assert info.origin_lat_deg == SimConfig().origin_lat_deg


def test_same_seed_same_stream_other_seed_other_stream() -> None:
    cfg = SimConfig(duration_s=0.15, motion=MotionLevel.PATROL, **SMALL)
    b1, e1, l1 = run(cfg)
    b2, e2, l2 = run(cfg)
    assert len(e1) > 1000
    assert e1.tobytes() == e2.tobytes()
    np.testing.assert_array_equal(l1, l2)
    assert [b.truth for b in b1] == [b.truth for b in b2]
    assert [(b.t_begin_us, b.t_end_us) for b in b1] == [(b.t_begin_us, b.t_end_us) for b in b2]
    _, e3, _ = run(SimConfig(duration_s=0.15, motion=MotionLevel.PATROL, seed=2, **SMALL))
    assert len(e3) != len(e1) or e3.tobytes() != e1.tobytes()


def test_iter_and_iter_labelled_are_the_same_stream() -> None:
    cfg = SimConfig(duration_s=0.05, **SMALL)
    plain = np.concatenate([b.events for b in SimSource(cfg)])
    _, labelled, labels = run(cfg)
    assert plain.tobytes() == labelled.tobytes()
    assert labels.dtype == np.int32 and len(labels) == len(labelled)


def test_batches_valid_gap_free_and_side_records_on_period() -> None:
    cfg = SimConfig(duration_s=0.3, truth_period_us=10_000, telemetry_period_us=20_000,
                    lighting=Lighting.DYNAMIC, **SMALL)
    batches, _, _ = run(cfg)
    assert batches[0].t_begin_us == 0
    assert batches[-1].t_end_us == 300_000
    for prev, b in itertools.pairwise(batches):
        assert b.t_begin_us == prev.t_end_us
    for b in batches:
        b.validate()
        assert cfg.min_step_us <= b.span_us <= cfg.max_step_us or b is batches[-1]
        assert all(b.t_begin_us <= s.t_us < b.t_end_us for s in b.truth)
        assert all(b.t_begin_us <= s.t_us < b.t_end_us for s in b.telemetry)
    truth_t = [s.t_us for b in batches for s in b.truth]
    tel_t = [s.t_us for b in batches for s in b.telemetry]
    assert truth_t == list(range(0, 300_000, 10_000))
    assert tel_t == list(range(0, 300_000, 20_000))
    # dynamic lighting resolves 100 Hz flicker: at least 8 renders per period
    assert max(b.span_us for b in batches) <= 1250


def test_truth_records_match_the_scene() -> None:
    cfg = SimConfig(duration_s=0.02, n_people=3, n_vehicles=2, n_distractors=4, **SMALL)
    batches, _, _ = run(cfg)
    sample = batches[0].truth[0]
    kinds = [t.kind for t in sample.targets]
    assert kinds.count(TargetKind.PERSON) == 3 and kinds.count(TargetKind.VEHICLE) == 2
    assert kinds.count(TargetKind.DISTRACTOR) == 4
    ids = [t.target_id for t in sample.targets]
    assert ids[:5] == [1, 2, 3, 4, 5] and ids[5:] == [-1000, -1001, -1002, -1003]
    for t in sample.targets:
        x0, y0, x1, y1 = t.box_px
        assert 0 <= x0 <= x1 <= 128 and 0 <= y0 <= y1 <= 96
        speed = math.hypot(*t.velocity_mps)
        if t.kind is TargetKind.PERSON:
            assert 0.7 <= speed <= 4.5
        elif t.kind is TargetKind.VEHICLE:
            assert 2.9 <= speed <= 12.1


def test_telemetry_is_the_pose_that_rendered() -> None:
    cfg = SimConfig(duration_s=0.1, motion=MotionLevel.PATROL, **SMALL)
    src = SimSource(cfg)
    tel = [s for b in src for s in b.telemetry]
    assert len(tel) == 5
    for s in tel:
        e, n = latlon_to_enu(s.lat_deg, s.lon_deg, cfg.origin_lat_deg, cfg.origin_lon_deg)
        assert abs(e - s.enu_m[0]) < 1e-3 and abs(n - s.enu_m[1]) < 1e-3
        assert abs(s.alt_m - cfg.altitude_m) < 1.0
        assert math.hypot(*s.velocity_enu_mps[:2]) == pytest.approx(cfg.patrol_speed_mps, rel=0.1)
        # a multirotor holding 3 m/s against drag flies nose-down
        assert s.pitch_rad < -math.radians(2)
    lat, lon = enu_to_latlon(1000.0, 0.0, 0.0, 0.0)
    assert lat == 0.0 and lon == pytest.approx(1000.0 / 6_378_137.0 * 180 / math.pi)


def test_day_hover_signal_is_on_targets_and_distractors() -> None:
    """With a still hover, signal events are where the truth says things move."""
    cfg = SimConfig(duration_s=0.4, **STILL)
    batches, ev, lab = run(cfg)
    signal = lab != -1
    assert signal.sum() > 20_000
    # by the labels
    on_objects = (lab != 0) & signal
    assert on_objects.sum() / signal.sum() > 0.6
    # and independently by the truth boxes (events next to a box: its shadow, antialiasing)
    margin = 25
    inside = np.zeros(len(ev), bool)
    own_near = own_total = 0
    pos = 0
    truth = batches[0].truth[0]
    for b in batches:
        n = len(b)
        truth = b.truth[-1] if b.truth else truth
        e, lb = b.events, lab[pos:pos + n]
        for t in truth.targets:
            x0, y0, x1, y1 = t.box_px
            near = ((e["x"] >= x0 - margin) & (e["x"] < x1 + margin)
                    & (e["y"] >= y0 - margin) & (e["y"] < y1 + margin))
            inside[pos:pos + n] |= near
            own = lb == t.target_id
            own_near += int((own & near).sum())
            own_total += int(own.sum())
        pos += n
    assert (inside & signal).sum() / signal.sum() > 0.75
    # each object's labelled events lie next to that object's own box
    assert own_total > 10_000 and own_near / own_total > 0.95


def noise_to_signal(lighting: Lighting) -> float:
    _, _, lab = run(SimConfig(duration_s=0.3, lighting=lighting, **STILL, **SMALL))
    return float((lab == -1).sum() / max((lab != -1).sum(), 1))


def test_night_is_noisier_than_day() -> None:
    day, night = noise_to_signal(Lighting.DAY), noise_to_signal(Lighting.NIGHT)
    assert night > 3 * day


def test_night_shot_noise_at_least_3hz_per_pixel() -> None:
    cfg = SimConfig(duration_s=0.5, lighting=Lighting.NIGHT, **NO_TARGETS, **STILL, **SMALL)
    _, ev, lab = run(cfg)
    rate_hz = (lab == -1).sum() / (128 * 96 * cfg.duration_s)
    assert rate_hz >= 3.0
    # and both polarities (shot noise is symmetric; leak adds ON)
    p = ev["p"][lab == -1]
    assert 0.35 < p.mean() < 0.65
    day = SimConfig(duration_s=0.5, lighting=Lighting.DAY, **NO_TARGETS, **STILL, **SMALL)
    _, _, lab_d = run(day)
    assert (lab_d == -1).sum() / (128 * 96 * 0.5) < 1.0


def background_rate_1ms(lighting: Lighting) -> np.ndarray:
    """Background-labelled events per 1 ms bin of a target-free hover."""
    cfg = SimConfig(duration_s=0.4, lighting=lighting, **NO_TARGETS, **STILL, **SMALL)
    _, ev, lab = run(cfg)
    return np.bincount(ev["t"][lab == 0] // 1000, minlength=400)


def test_dynamic_lighting_fires_bursts_on_static_background() -> None:
    night = background_rate_1ms(Lighting.NIGHT)
    dyn = background_rate_1ms(Lighting.DYNAMIC)
    assert dyn.max() > 5 * max(night.max(), 5)
    assert dyn.sum() > 5 * night.sum()
    # bursts: flicker fires in packets with quiet gaps between them, not a steady rate
    assert (dyn < 0.1 * dyn.max()).mean() > 0.2
    # ON and OFF packets of 100 Hz flicker: strong 200 Hz line in the rate spectrum
    spec = np.abs(np.fft.rfft(dyn - dyn.mean()))
    freqs = np.fft.rfftfreq(len(dyn), 1e-3)
    k = int(np.argmin(np.abs(freqs - 200.0)))
    assert spec[k - 1:k + 2].max() > 5 * np.median(spec[1:])


def test_more_vibration_more_events() -> None:
    counts = []
    for amp in (0.0, 0.1, 0.3):
        cfg = SimConfig(duration_s=0.2, vibration_amp_deg=amp, hover_drift_m=0.05,
                        **NO_TARGETS, **SMALL)
        counts.append(len(run(cfg)[1]))
    assert counts[0] < counts[1] < counts[2]
    assert counts[2] > 2 * counts[0]


def test_hd_resolution_works() -> None:
    cfg = SimConfig(duration_s=0.01, width_px=1280, height_px=720, focal_px=1200.0,
                    ground_tile_px=1024)
    batches, ev, _ = run(cfg)
    for b in batches:
        b.validate()
        assert (b.sensor.width_px, b.sensor.height_px) == (1280, 720)
    assert len(ev) > 1000 and ev["x"].max() > 640 and ev["y"].max() > 360


def test_targets_enter_and_leave_the_view() -> None:
    src = SimSource(SimConfig(duration_s=30.0, n_people=3, n_vehicles=2))
    vis = np.array([[t.visible for t in src.truth_at(t_us).targets if t.target_id > 0]
                    for t_us in range(0, 30_000_000, 250_000)])
    assert vis[0].any()  # someone is in view at the start
    changes = np.abs(np.diff(vis.astype(int), axis=0)).sum(axis=0)
    assert (changes > 0).sum() >= 3  # most targets enter or leave during the flight
    entered = (np.diff(vis.astype(int), axis=0) == 1).any(axis=0)
    left = (np.diff(vis.astype(int), axis=0) == -1).any(axis=0)
    assert entered.any() and left.any()


def test_config_rejects_bad_values() -> None:
    with pytest.raises(ConfigError, match="sim.ground_tile_px"):
        SimConfig(ground_tile_px=1000)
    with pytest.raises(ConfigError, match="sim.min_step_us"):
        SimConfig(min_step_us=5000, max_step_us=1000)


def test_camera_geometry_known_answers() -> None:
    from payload.sources.sim.camera import PinholeCamera

    cam = PinholeCamera(346, 260, 324.0, 0.0)
    C = np.array([5.0, -3.0, 20.0])
    R = cam.rot_world_cam(0.0, 0.0, 0.0)  # level, facing North
    centre = cam.ground_point(R, C, 173.0, 130.0)
    np.testing.assert_allclose(centre, [5.0, -3.0, 0.0], atol=1e-9)  # nadir
    # image x runs East, image y runs South; 6.17 cm per pixel at 20 m
    right = cam.ground_point(R, C, 173.0 + 100, 130.0)
    down = cam.ground_point(R, C, 173.0, 130.0 + 100)
    np.testing.assert_allclose(right - centre, [100 * 20 / 324, 0, 0], atol=1e-9)
    np.testing.assert_allclose(down - centre, [0, -100 * 20 / 324, 0], atol=1e-9)
    # tilted 30 deg forward: the centre looks 20 m * tan(30) ahead (North)
    tilted = PinholeCamera(346, 260, 324.0, 30.0)
    ahead = tilted.ground_point(tilted.rot_world_cam(0.0, 0.0, 0.0), C, 173.0, 130.0)
    np.testing.assert_allclose(ahead, [5.0, -3.0 + 20 * math.tan(math.radians(30)), 0], atol=1e-9)
    # yaw 90 deg (facing East): image up is East; projection inverts ground_point
    Ry = cam.rot_world_cam(0.05, -0.1, math.pi / 2)
    g = cam.ground_point(Ry, C, 40.0, 200.0)
    uv, depth = cam.project(Ry, C, g)
    np.testing.assert_allclose(uv, [40.0, 200.0], atol=1e-6)
    assert depth > 0
    up = cam.ground_point(cam.rot_world_cam(0.0, 0.0, math.pi / 2), C, 173.0, 0.0)
    assert up[0] > C[0] + 7 and abs(up[1] - C[1]) < 1e-6


def test_fine_substeps_in_the_region_of_interest_keep_the_stream_statistics() -> None:
    """Sub-stepping only where things move gives the same rates as fine steps everywhere."""
    cfg = SimConfig(duration_s=0.2, ground_tile_px=1024)  # default scene: a car in view
    src = SimSource(cfg)
    _, ev, lab = _run_source(src)
    assert src.steps > src.frames  # the car / legs / crowns did ask for sub-steps

    uniform = SimSource(cfg)
    plan = uniform.planner.plan

    def fine_everywhere(t_us: int, guess_us: int) -> tuple[int, int]:
        dt, n_sub = plan(t_us, guess_us)
        return max(dt // n_sub, cfg.min_step_us), 1

    uniform.planner.plan = fine_everywhere  # type: ignore[method-assign]
    _, ev_u, lab_u = _run_source(uniform)
    assert uniform.steps == uniform.frames
    for sel, sel_u, tol in (((lab == 0), (lab_u == 0), 0.1), ((lab > 0), (lab_u > 0), 0.1),
                            ((lab <= -1000), (lab_u <= -1000), 0.1),
                            ((lab == -1), (lab_u == -1), 0.15)):
        a, b = int(sel.sum()), int(sel_u.sum())
        assert b > 500 and abs(a - b) <= tol * b, (a, b)
    assert abs(ev["p"].mean() - ev_u["p"].mean()) < 0.02


def _run_source(src: SimSource) -> tuple[list, np.ndarray, np.ndarray]:
    batches, labels = [], []
    for b, lab in src.iter_labelled():
        batches.append(b)
        labels.append(lab)
    return batches, np.concatenate([b.events for b in batches]), np.concatenate(labels)


def test_occluded_fraction_known_answers() -> None:
    from payload.sources.sim.scene import _box_corners, occluded_fraction

    person = _box_corners(0.0, 0.0, 0.0, 0.3, 0.3, 1.75)  # at the origin, 1.75 m tall
    cam = np.array([0.0, 0.0, 20.0])
    over = np.array([[0.0, 0.0, 3.0, 2.0, 1.8]])  # a crown at 3 m right above
    assert occluded_fraction(person, cam, over) == 1.0
    assert occluded_fraction(person, cam, np.array([[6.0, 0.0, 3.0, 2.0, 1.8]])) == 0.0
    # a crown below the person's top (a 1 m bush) hides nothing seen from above
    assert occluded_fraction(person, cam, np.array([[0.0, 0.0, 1.0, 2.0, 1.8]])) == 0.0
    # the crown's edge through the middle of the person: about half is hidden
    half = occluded_fraction(person, cam, np.array([[-2.0, 0.0, 3.0, 2.0, 1.8]]))
    assert 0.3 <= half <= 0.7
    assert occluded_fraction(person, cam, np.zeros((0, 5))) == 0.0


def test_a_walker_under_a_crown_is_not_visible_and_makes_no_events() -> None:
    # Day seed 1 (the README demo's flight): person 1 walks under a tree crown after ~7 s.
    # The truth's visible flag must follow occlusion, which the events confirm.
    cfg = SimConfig(duration_s=9.0, seed=1)
    src = SimSource(cfg)
    counts = np.zeros(45, np.int64)
    for b, lab in src.iter_labelled():
        sel = lab == 1
        np.add.at(counts, b.events["t"][sel] // 200_000, 1)
    vis = np.array([next(t.visible for t in src.truth_at(k * 200_000 + 100_000).targets
                         if t.target_id == 1) for k in range(45)])
    assert vis[:30].all() and not vis[38:].any()  # walks in the open, then under the crown
    assert counts[:30].min() > 300 and counts[38:].max() < 30  # events per 200 ms
    hidden = SimSource(dataclasses.replace(cfg, occluded_fraction_max=1.0))
    assert all(t.visible for t in hidden.truth_at(8_500_000).targets if t.target_id == 1)
