"""Geolocation against the simulator's true world positions (truth boxes -> locate -> world_m).

The simulator's telemetry is exact, so errors here come from the geometry only (box centre
vs ground point, attitude interpolation between 50 Hz samples). A second set of tests injects
noise of known size into pixels and telemetry and checks the reported 95 % radius holds ~95 %
of the actual errors.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from payload.config.schema import GeolocationConfig, SimConfig
from payload.geodesy import enu_to_latlon
from payload.geolocation import Geolocator, TelemetryHistory
from payload.geolocation.frames import radius_for_probability, rot_body_cam, rot_world_cam
from payload.records import MotionLevel, TargetKind, TelemetrySample
from payload.track import Track, TrackStatus

sim_source = pytest.importorskip("payload.sources.sim.source")
sim_camera = pytest.importorskip("payload.sources.sim.camera")

# the simulator's telemetry is exact: small sigmas (vibration aliasing aside)
EXACT = GeolocationConfig(attitude_sigma_deg=0.05, yaw_sigma_deg=0.05, position_sigma_m=0.02,
                          altitude_sigma_m=0.02)


def _cov(sigma_px: float) -> tuple:
    s2 = sigma_px * sigma_px
    return tuple(tuple(s2 if i == j else 0.0 for j in range(4)) for i in range(4))


def _sim(**kw):
    cfg = SimConfig(altitude_m=30.0, duration_s=12.0, **kw)
    src = sim_source.SimSource(cfg)
    tel = [src.telemetry_at(t) for t in range(0, 12_000_001, cfg.telemetry_period_us)]
    return cfg, src, tel


def _cases(cfg, src, step_us=50_000):
    """(t_us, target truth, box centre, image velocity px/s) of fully visible intruders.

    The image velocity is taken over 400 ms, as a Kalman track smooths it: the default
    0.05 deg vibration at 25 Hz alone moves the image by ~45 px/s peak, and a walker's box
    (the bound of its drawn legs, torso and head) breathes with the stride."""
    for t in range(420_000, 11_800_000, step_us):
        now = src.truth_at(t)
        before = {tg.target_id: tg for tg in src.truth_at(t - 400_000).targets}
        for tg in now.targets:
            if tg.kind is TargetKind.DISTRACTOR or not tg.visible:
                continue
            x0, y0, x1, y1 = tg.box_px
            if x0 <= 0 or y0 <= 0 or x1 >= cfg.width_px or y1 >= cfg.height_px:
                continue  # a clipped box's centre is not the target's
            b = before[tg.target_id].box_px
            c = ((x0 + x1) / 2, (y0 + y1) / 2)
            vel = ((c[0] - (b[0] + b[2]) / 2) / 0.4, (c[1] - (b[1] + b[3]) / 2) / 0.4)
            yield t, tg, c, vel


def _errors(geo_cfg, sim_kw, sigma_px=0.0, noise=None, seed=0):
    cfg, src, tel = _sim(**sim_kw)
    geo = Geolocator(geo_cfg, src.info.camera, (cfg.origin_lat_deg, cfg.origin_lon_deg))
    hist = TelemetryHistory(tel)
    rng = np.random.default_rng(seed)
    err, acc, verr = [], [], []
    for t, tg, c, vel in _cases(cfg, src):
        u, v = c
        if sigma_px:
            u, v = u + rng.normal(0, sigma_px), v + rng.normal(0, sigma_px)
        h = hist if noise is None else _noisy_history(tel, t, noise, rng)
        tr = Track(tg.target_id, t, (u, v, vel[0], vel[1]), _cov(max(sigma_px, 1e-3)),
                   tg.box_px, TrackStatus.CONFIRMED, 10, 0)
        f = geo.locate(tr, h)
        assert f is not None
        err.append(math.hypot(f.east_m - tg.world_m[0], f.north_m - tg.world_m[1]))
        acc.append(f.horizontal_accuracy_m)
        verr.append(math.hypot(f.velocity_east_mps - tg.velocity_mps[0],
                               f.velocity_north_mps - tg.velocity_mps[1]))
    assert len(err) > 100
    return np.array(err), np.array(acc), np.array(verr)


def _noisy_history(tel, t_us, noise, rng):
    """Telemetry around ``t_us`` with one error draw (EKF errors are slow: a bias per fix)."""
    att, yaw, pos, alt = noise
    d_r, d_p = rng.normal(0, math.radians(att), 2)
    d_y = rng.normal(0, math.radians(yaw))
    de, dn, da = rng.normal(0, pos), rng.normal(0, pos), rng.normal(0, alt)
    out = []
    for s in tel:
        if abs(s.t_us - t_us) > 300_000:
            continue
        lat, lon = enu_to_latlon(s.enu_m[0] + de, s.enu_m[1] + dn, 37.4109, -6.0016)
        out.append(replace(s, lat_deg=lat, lon_deg=lon, alt_m=s.alt_m + da,
                           roll_rad=s.roll_rad + d_r, pitch_rad=s.pitch_rad + d_p,
                           yaw_rad=s.yaw_rad + d_y))
    return TelemetryHistory(out)


@pytest.mark.parametrize("sim_kw", [
    {},
    {"tilt_deg": 30.0},
    {"motion": MotionLevel.PATROL},
    {"vibration_amp_deg": 1.0},
    {"motion": MotionLevel.PATROL, "tilt_deg": 20.0, "vibration_amp_deg": 0.5},
], ids=["nadir-hover", "tilt30", "patrol", "vibration1deg", "patrol-tilt-vib"])
def test_error_against_true_world_positions_at_30m(sim_kw: dict) -> None:
    err, _, verr = _errors(EXACT, sim_kw)
    print(f"{sim_kw}: n={len(err)} median={np.median(err):.3f} m "
          f"p95={np.percentile(err, 95):.3f} m velocity median={np.median(verr):.3f} m/s")
    assert np.median(err) <= 1.0
    assert np.percentile(err, 95) <= 3.0
    # ground velocity (truth walkers 1-2 m/s, cars more) from the image velocity + poses
    assert np.median(verr) <= 0.3


@pytest.mark.parametrize("sim_kw, noise", [
    ({}, (0.3, 1.0, 0.3, 0.3)),
    ({"tilt_deg": 30.0, "motion": MotionLevel.PATROL}, (0.5, 2.0, 0.5, 0.5)),
], ids=["nadir", "tilt30-patrol"])
def test_reported_accuracy_is_consistent_with_the_error(sim_kw: dict, noise: tuple) -> None:
    # GIVEN pixel noise of 1.5 px and telemetry errors of known sigma, told to the geolocator
    att, yaw, pos, alt = noise
    cfg = GeolocationConfig(attitude_sigma_deg=att, yaw_sigma_deg=yaw, position_sigma_m=pos,
                            altitude_sigma_m=alt, pixel_sigma_floor_px=0.0)
    err, acc, _ = _errors(cfg, sim_kw, sigma_px=1.5, noise=noise, seed=4)
    inside = float(np.mean(err <= acc))
    print(f"{sim_kw}: fraction within the reported 95 % radius = {inside:.3f}, "
          f"median radius {np.median(acc):.2f} m, median error {np.median(err):.2f} m")
    # THEN about 95 % of the actual errors fall inside the reported radius
    assert 0.90 <= inside <= 0.99


def test_vibration_beyond_telemetry_nyquist_needs_it_in_the_attitude_sigma() -> None:
    # 25 Hz vibration sampled by 50 Hz telemetry cannot be interpolated: the config's
    # attitude sigma must carry its rms (1 deg amplitude -> ~0.75 deg rms on roll)
    cfg = replace(EXACT, attitude_sigma_deg=0.75)
    err, acc, _ = _errors(cfg, {"vibration_amp_deg": 1.0})
    assert float(np.mean(err <= acc)) >= 0.9
    err, acc, _ = _errors(EXACT, {"vibration_amp_deg": 1.0})
    assert float(np.mean(err <= acc)) < 0.6  # told nothing, it is overconfident


def test_rotations_match_the_simulator() -> None:
    for tilt in (0.0, 25.0):
        cam = sim_camera.PinholeCamera(346, 260, 324.0, tilt)
        R_bc = rot_body_cam(cam.model.mount_rpy_rad)
        for rpy in ((0.0, 0.0, 0.0), (0.1, -0.05, 2.0), (-0.2, 0.3, -1.0)):
            assert np.allclose(rot_world_cam(*rpy, R_bc), cam.rot_world_cam(*rpy), atol=1e-12)


def test_ground_point_inverts_projection_with_distortion() -> None:
    # GIVEN a distorted camera tilted 20 deg, a pose, and ground points projected with OpenCV
    import cv2

    from payload.records import CameraModel
    cam = CameraModel(346, 260, 320.0, 322.0, 170.0, 132.0, (-0.25, 0.08, 0.001, -0.0005, 0.0),
                      (0.0, math.radians(20.0), 0.0))
    geo = Geolocator(GeolocationConfig(), cam, (37.4, -6.0))
    tel = TelemetrySample(0, 37.4, -6.0, 25.0, (0.0, 0.0, 25.0), (0.0, 0.0, 0.0), 0.05, -0.03, 0.7)
    pose = TelemetryHistory([tel]).pose_at(0)
    assert pose is not None
    R_wc = rot_world_cam(0.05, -0.03, 0.7, rot_body_cam(cam.mount_rpy_rad))
    axis = R_wc[:, 2]  # optical axis in ENU: aim the test points around where it lands
    centre = np.array([0.0, 0.0, 25.0]) + (-25.0 / axis[2]) * axis
    pts = centre + np.array([[0.0, 0.0, 0.0], [6.0, -3.0, 0.0], [-5.0, 4.0, 0.0],
                             [8.0, 6.0, 0.0]])
    R_cw = R_wc.T
    rvec, _ = cv2.Rodrigues(R_cw)
    tvec = -R_cw @ np.array([0.0, 0.0, 25.0])
    K = np.array([[320.0, 0, 170.0], [0, 322.0, 132.0], [0, 0, 1]])
    uv, _ = cv2.projectPoints(pts, rvec, tvec, K, np.array(cam.dist_coeffs))
    for (u, v), p in zip(uv.reshape(-1, 2), pts, strict=True):
        assert 0 <= u < 346 and 0 <= v < 260
        g = geo.ground_point(float(u), float(v), pose, 0.0)
        assert g is not None
        assert g == pytest.approx((p[0], p[1]), abs=2e-3)  # WHEN/THEN: back to within 2 mm


def test_no_fix_without_usable_telemetry() -> None:
    from payload.records import CameraModel
    geo = Geolocator(GeolocationConfig(), CameraModel(346, 260, 324, 324, 173, 130), (37.4, -6.0))
    tr = Track(1, 1_000_000, (173.0, 130.0, 0.0, 0.0), _cov(1.0), (168, 125, 178, 135),
               TrackStatus.CONFIRMED, 5, 0)
    assert geo.locate(tr, []) is None
    tel = TelemetrySample(0, 37.4, -6.0, 30.0, (0.0, 0.0, 30.0), (0.0, 0.0, 0.0), 0.0, 0.0, 0.0)
    assert geo.locate(tr, [tel]) is None  # 1 s stale > max_telemetry_gap_us
    level = TelemetrySample(1_000_000, 37.4, -6.0, 30.0, (0.0, 0.0, 30.0), (0, 0, 0),
                            0.0, math.radians(95.0), 0.0)  # nose up past vertical: camera sees sky
    assert geo.locate(tr, [level]) is None
    assert geo.failures == {"no_telemetry": 1, "stale_telemetry": 1, "ray_misses_ground": 1}


def test_radius_for_probability_known_values() -> None:
    assert radius_for_probability(np.eye(2) * 4.0, 0.95) == pytest.approx(2.0 * 2.4477, rel=1e-3)
    # one-dimensional: 95 % two-sided is 1.95996 sigma
    assert radius_for_probability(np.diag([9.0, 0.0]), 0.95) == pytest.approx(3 * 1.96, rel=2e-3)
    rng = np.random.default_rng(0)
    C = np.array([[4.0, 1.5], [1.5, 1.0]])
    x = rng.multivariate_normal([0, 0], C, 200_000)
    r = radius_for_probability(C, 0.95)
    assert float(np.mean(np.hypot(x[:, 0], x[:, 1]) <= r)) == pytest.approx(0.95, abs=0.003)


def _radius_by_bisection(cov: np.ndarray, probability: float) -> float:
    """The plain reference: 60 bisection steps on the same quarter-turn integral."""
    lam = np.clip(np.linalg.eigvalsh(cov), 0.0, None)
    if lam.max() <= 0.0:
        return 0.0
    phi = (np.arange(256) + 0.5) * (np.pi / 2 / 256)
    var = np.maximum(lam[0] * np.cos(phi) ** 2 + lam[1] * np.sin(phi) ** 2, 1e-30)
    lo, hi = 0.0, 4.0 * float(np.sqrt(lam.max()))
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if float(np.mean(1.0 - np.exp(-mid * mid / (2.0 * var)))) < probability:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


@settings(max_examples=200, deadline=None)
@given(st.floats(1e-6, 1e4), st.floats(0.0, 1.0), st.floats(0.0, 3.14159),
       st.sampled_from([0.5, 0.68, 0.9, 0.95, 0.99]))
def test_radius_newton_agrees_with_bisection(s1: float, ratio: float, angle: float,
                                            probability: float) -> None:
    c, s = np.cos(angle), np.sin(angle)
    R = np.array([[c, -s], [s, c]])
    cov = R @ np.diag([s1 * s1, (ratio * s1) ** 2]) @ R.T
    assert radius_for_probability(cov, probability) == pytest.approx(
        _radius_by_bisection(cov, probability), rel=1e-9, abs=1e-12 * s1)
