"""The simulated camera IMU against the simulator's own trajectory and telemetry."""

from __future__ import annotations

import math

import numpy as np
import pytest

from payload.config.schema import SimConfig
from payload.imu import IMU_DTYPE, ImuArray, concat_imu
from payload.records import MotionLevel
from payload.sources.sim import SimSource
from payload.sources.sim.trajectory import G_MPS2

SMALL = dict(width_px=128, height_px=96, focal_px=120.0, ground_tile_px=1024,
             n_people=0, n_vehicles=0, n_distractors=0)
EXACT = dict(imu_gyro_noise_rad_s=0.0, imu_accel_noise_mps2=0.0, imu_gyro_bias_rad_s=0.0)
VIB_HZ = 31.0  # not the default 25: the spectrum must follow the config


def imu_of(batches: list) -> ImuArray:
    return concat_imu([b.imu for b in batches])


def gyro(imu: ImuArray) -> np.ndarray:
    return np.stack([imu["gx"], imu["gy"], imu["gz"]], axis=1).astype(np.float64)


def accel(imu: ImuArray) -> np.ndarray:
    return np.stack([imu["ax"], imu["ay"], imu["az"]], axis=1).astype(np.float64)


def rot_exp(w: np.ndarray) -> np.ndarray:
    """Rodrigues: the rotation of the rotation vector ``w``."""
    th = float(np.linalg.norm(w))
    K = np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])
    if th < 1e-12:
        return np.eye(3) + K
    return np.eye(3) + math.sin(th) / th * K + (1 - math.cos(th)) / th**2 * (K @ K)


def integrate(w: np.ndarray, k0: int, k1: int, dt: float) -> list[np.ndarray]:
    """The body (camera) rotation from sample ``k0`` to every sample up to ``k1`` (``k0 >= 1``,
    ``k1 <= len - 2``): strapdown integration, each step's rotation vector from the cubic of
    samples k-1..k+2 (4th order: a trapezoid errs 1 % on a 62 Hz harmonic at 1 kHz) with
    the coning term (1/12) dθ_prev x dθ (without it, ~2.5 µrad/s of drift here)."""
    R, out, prev = np.eye(3), [np.eye(3)], np.zeros(3)
    for k in range(k0, k1):
        d = (-w[k - 1] + 13 * w[k] + 13 * w[k + 1] - w[k + 2]) * dt / 24
        R = R @ rot_exp(d + np.cross(prev, d) / 12)
        out.append(R)
        prev = d
    return out


def rot_angle(R: np.ndarray) -> float:
    return math.acos(min(1.0, max(-1.0, (np.trace(R) - 1) / 2)))


@pytest.fixture(scope="module")
def hover() -> tuple[SimSource, list]:
    """1 s of noise-free hover, no drift, 0.2 deg of vibration at VIB_HZ."""
    cfg = SimConfig(duration_s=1.0, hover_drift_m=0.0, vibration_hz=VIB_HZ,
                    vibration_amp_deg=0.2, **EXACT, **SMALL)
    src = SimSource(cfg)
    return src, list(src)


def test_samples_on_the_rate_grid_inside_their_batches(hover: tuple[SimSource, list]) -> None:
    _, batches = hover
    for b in batches:
        b.validate()
        assert np.all((b.imu["t"] >= b.t_begin_us) & (b.imu["t"] < b.t_end_us))
    np.testing.assert_array_equal(imu_of(batches)["t"], np.arange(1000) * 1000)
    # a rate whose period is not whole µs: rounded to the µs, none lost or doubled
    batches = list(SimSource(SimConfig(duration_s=0.05, imu_rate_hz=3000.0, **SMALL)))
    for b in batches:
        assert np.all((b.imu["t"] >= b.t_begin_us) & (b.imu["t"] < b.t_end_us))
    np.testing.assert_array_equal(imu_of(batches)["t"], np.rint(np.arange(150) * 1e6 / 3000))


def test_integrated_gyro_is_the_camera_rotation(hover: tuple[SimSource, list]) -> None:
    src, batches = hover
    imu = imu_of(batches)
    w = gyro(imu)
    dt = 1e-3
    tel = [s for b in batches for s in b.telemetry]
    R_true = {s.t_us: src.camera.rot_world_cam(s.roll_rad, s.pitch_rad, s.yaw_rad) for s in tel}
    # from the telemetry sample at 20 ms (every step then has its cubic's 4 samples)
    R0 = R_true[20_000]
    rel = integrate(w, 20, len(w) - 2, dt)
    errs = [rot_angle((R0 @ rel[k - 20]).T @ R_true[int(t)])
            for k, t in enumerate(imu["t"]) if int(t) in R_true and 20 <= k < len(w) - 2]
    moved = max(rot_angle(R0.T @ R) for R in R_true.values())
    assert len(errs) == 49  # 20, 40, ..., 980 ms
    assert moved > math.radians(0.3)  # the vibration (0.2 deg and its harmonic) to follow
    assert max(errs) < 2e-6  # rad (1.0e-6 measured): 0.04 % of that

    # the gyro spectrum peaks at the vibration frequency (1 s at 1 kHz: 1 Hz bins)
    spec = (np.abs(np.fft.rfft(w - w.mean(axis=0), axis=0)) ** 2).sum(axis=1)
    freqs = np.fft.rfftfreq(len(w), dt)
    assert freqs[np.argmax(spec)] == VIB_HZ
    harmonic = spec[freqs == 2 * VIB_HZ][0]
    assert 0.01 * spec.max() < harmonic < spec.max()  # the 0.3x second harmonic, 2x in rate


def test_hover_accelerometer_reads_g_upwards(hover: tuple[SimSource, list]) -> None:
    src, batches = hover
    imu = imu_of(batches)
    a = accel(imu)
    np.testing.assert_allclose(np.linalg.norm(a, axis=1), G_MPS2, atol=1e-5)
    # nadir camera: the optical axis (z) points down, so +g upwards reads az = -g
    assert np.all(a[:, 2] < -0.999 * G_MPS2)
    at = {int(t): k for k, t in enumerate(imu["t"])}
    for s in (s for b in batches for s in b.telemetry):
        R_wc = src.camera.rot_world_cam(s.roll_rad, s.pitch_rad, s.yaw_rad)
        up_cam = R_wc.T @ np.array([0.0, 0.0, 1.0])
        np.testing.assert_allclose(a[at[s.t_us]] / G_MPS2, up_cam, atol=2e-6)


@pytest.mark.parametrize("tilt_deg", [0.0, 30.0])
def test_still_camera_known_answers(tilt_deg: float) -> None:
    """No vibration, no drift: level attitude, only the hover's slow yaw wander turns."""
    src = SimSource(SimConfig(tilt_deg=tilt_deg, hover_drift_m=0.0, vibration_amp_deg=0.0,
                              **EXACT, **SMALL))
    t_us = np.arange(0, 2_000_000, 10_000)
    imu = src.imu.samples(t_us)
    st, ct = math.sin(math.radians(tilt_deg)), math.cos(math.radians(tilt_deg))
    # up in camera axes: -y (image up is forward) tilted in with the optical axis
    np.testing.assert_allclose(accel(imu), np.tile([0.0, -st * G_MPS2, -ct * G_MPS2],
                                                   (len(t_us), 1)), atol=1e-5)
    # NED yaw turns about body down = (0, sin, cos) in camera axes
    tr = src.trajectory
    yaw_rate = 0.03 * 2 * math.pi * 0.02 * np.cos(2 * math.pi * 0.02 * t_us * 1e-6
                                                  + tr.vib_phase[4])
    np.testing.assert_allclose(gyro(imu), yaw_rate[:, None] * [0.0, st, ct], atol=1e-8)


@pytest.mark.parametrize("motion", [MotionLevel.PATROL, MotionLevel.AGGRESSIVE])
def test_gyro_follows_turning_flight(motion: MotionLevel) -> None:
    src = SimSource(SimConfig(motion=motion, tilt_deg=20.0, vibration_amp_deg=0.1, **EXACT,
                              **SMALL))
    t_us = np.arange(0, 4_000_001, 1000)
    w = gyro(src.imu.samples(t_us))
    cam = src.camera

    def rot_at(t: int) -> np.ndarray:
        p = src.trajectory.pose(t * 1e-6)
        return cam.rot_world_cam(p.roll_rad, p.pitch_rad, p.yaw_rad)

    R = rot_at(1000) @ integrate(w, 1, len(t_us) - 2, 1e-3)[-1]
    R_end = rot_at(int(t_us[-2]))
    turned = rot_angle(rot_at(1000).T @ R_end)
    assert turned > math.radians(20)  # a turn of the loop, not only vibration
    assert rot_angle(R.T @ R_end) < 2e-6  # rad, after 4 s of flight


def test_same_seed_same_imu_noise_and_bias_as_configured() -> None:
    cfg = SimConfig(duration_s=0.2, seed=7, **SMALL)
    a1, a2 = imu_of(list(SimSource(cfg))), imu_of(list(SimSource(cfg)))
    assert len(a1) == 200 and a1.tobytes() == a2.tobytes()
    assert imu_of(list(SimSource(SimConfig(duration_s=0.2, seed=8, **SMALL)))).tobytes() \
        != a1.tobytes()
    # the samples do not depend on how the stream is cut into batches
    src = SimSource(cfg)
    src.imu.reset()
    cuts = [0, 1, 999, 1000, 1001, 57_123, 99_999, 100_000, 150_000, 200_000]
    assert concat_imu([src.imu.until(c) for c in cuts[1:]]).tobytes() == a1.tobytes()
    # noise: white, the configured std; bias: constant, within +- the configured bound
    t_us = np.arange(0, 3_000_000, 1000)
    exact = SimSource(SimConfig(seed=7, **EXACT, **SMALL)).imu.samples(t_us)
    src.imu.reset()
    noisy = src.imu.until(3_000_000)
    dg, da = gyro(noisy) - gyro(exact), accel(noisy) - accel(exact)
    bias = src.imu.gyro_bias
    assert np.all(np.abs(bias) <= cfg.imu_gyro_bias_rad_s)
    assert np.abs(bias).max() > 0.1 * cfg.imu_gyro_bias_rad_s
    np.testing.assert_allclose(dg.mean(axis=0), bias,
                               atol=4 * cfg.imu_gyro_noise_rad_s / math.sqrt(len(t_us)))
    np.testing.assert_allclose(da.mean(axis=0), 0.0,
                               atol=4 * cfg.imu_accel_noise_mps2 / math.sqrt(len(t_us)))
    np.testing.assert_allclose(dg.std(axis=0), cfg.imu_gyro_noise_rad_s, rtol=0.05)
    np.testing.assert_allclose(da.std(axis=0), cfg.imu_accel_noise_mps2, rtol=0.05)
    assert np.all(np.abs(np.corrcoef(dg[1:, 0], dg[:-1, 0])[0, 1]) < 0.05)


def test_no_imu_at_rate_zero_and_the_events_do_not_depend_on_it() -> None:
    off = list(SimSource(SimConfig(duration_s=0.1, imu_rate_hz=0.0, **SMALL)))
    on = list(SimSource(SimConfig(duration_s=0.1, **SMALL)))
    assert all(len(b.imu) == 0 and b.imu.dtype == IMU_DTYPE for b in off)
    assert len(imu_of(on)) == 100
    assert [(b.t_begin_us, b.t_end_us) for b in off] == [(b.t_begin_us, b.t_end_us) for b in on]
    assert all(a.events.tobytes() == b.events.tobytes() for a, b in zip(off, on, strict=True))


@pytest.mark.parametrize("motion", [MotionLevel.HOVER, MotionLevel.PATROL, MotionLevel.AGGRESSIVE])
def test_vectorised_trajectory_is_the_pose(motion: MotionLevel) -> None:
    """The IMU's vectorised ``positions`` / ``attitudes`` are ``position`` / ``pose``."""
    tr = SimSource(SimConfig(motion=motion, vibration_amp_deg=0.2, **SMALL)).trajectory
    t = np.linspace(-0.1, 40.0, 4001)  # through legs and turns of the loop
    poses = [tr.pose(float(x)) for x in t]
    np.testing.assert_allclose(tr.positions(t), [p.pos_m for p in poses], rtol=0, atol=1e-12)
    np.testing.assert_allclose(tr.attitudes(t), [(p.roll_rad, p.pitch_rad, p.yaw_rad)
                                                 for p in poses], rtol=0, atol=1e-11)
