"""The gate's image-frame motion check with the camera's IMU: known answers on constructed
sightings of a panning camera (no pose, so the check runs in the image).

A camera pans at 20 °/s about its y axis: a static thing slides ~113 px/s through the image
and passes the image travel test unless the sightings are derotated by the gyro; an
intruder moving in the world is still reported.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from payload.clustering._gate_gyro import GyroAttitude
from payload.clustering.gate import DetectionGate
from payload.config import load_config
from payload.detection import Detection
from payload.events import Sensor
from payload.imu import NO_IMU, make_imu

SENSOR = Sensor(346, 260)
F_PX, CX, CY = 324.0, 173.0, 130.0
CFG = dataclasses.replace(load_config().detection, min_persistence_us=0, min_hits=1,
                          min_corner_tracks=0, image_min_travel_m=0.25,
                          ground_window_us=500_000, min_travel_snr=4.0, focal_px=F_PX)
PAN_RAD_S = np.radians(20.0)


def _ry(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def _pixel(t_us: int, world_angle_rad: float) -> tuple[float, float]:
    """Pixel of the fixed-frame direction at azimuth ``world_angle_rad`` (about y) seen by
    the camera panned to ``PAN_RAD_S * t``."""
    d = np.array([np.sin(world_angle_rad), 0.05, np.cos(world_angle_rad)])
    c = _ry(PAN_RAD_S * t_us * 1e-6).T @ d
    return CX + F_PX * c[0] / c[2], CY + F_PX * c[1] / c[2]


def _imu(t0_us: int, t1_us: int) -> np.ndarray:
    t = np.arange(-(-t0_us // 1000) * 1000, t1_us, 1000)  # the 1 kHz grid in [t0, t1)
    if not len(t):
        return NO_IMU
    return make_imu(t, np.tile([0.0, 0.0, -9.81], (len(t), 1)),
                    np.tile([0.0, PAN_RAD_S, 0.0], (len(t), 1)))


def _fly(cfg: object, angle_of_t: object, imu: bool, axes: str | None = "x,y,z"
         ) -> tuple[int, DetectionGate]:
    gate = DetectionGate(cfg, SENSOR, None, axes)  # type: ignore[arg-type]
    reported = 0
    for k in range(100):
        t0, t1 = 10_000 * k, 10_000 * (k + 1)
        if imu:
            gate.note_imu(_imu(t0, t1))
        tc = t0 + 5_000
        u, v = _pixel(tc, angle_of_t(tc))  # type: ignore[operator]
        d = Detection(tc, (u - 4, v - 5, u + 4, v + 5), (u, v), 50, 3, 0.5, 1)
        reported += len(gate.process([d], None, t1))
    return reported, gate


def test_a_static_thing_seen_by_a_panning_camera_is_not_reported_with_the_gyro() -> None:
    def static(t_us: int) -> float:
        return 0.17

    # WITHOUT the IMU it slides 113 px/s through the image: the image check passes it
    before, _ = _fly(CFG, static, imu=False)
    assert before > 50
    # WITH the gyro its derotated position stays put: held as static
    after, gate = _fly(CFG, static, imu=True)
    assert after == 0
    assert gate.stats.dropped["gate_static_image"] >= 90
    assert gate.stats.gauges["imu_samples"] >= 990
    # and the gyro is not used when the config says off, or with 'auto' when the recording
    # does not state its IMU's axes
    off, _ = _fly(dataclasses.replace(CFG, imu_to_camera="off"), static, imu=True)
    assert off == before
    unknown, _ = _fly(CFG, static, imu=True, axes=None)
    assert unknown == before
    # an explicit mapping overrides the recording's: the IMU mounted upside down (x,-y,-z)
    # reads -w on y, so the same motion needs the mapping to cancel
    flipped = dataclasses.replace(CFG, imu_to_camera="x,-y,-z")
    gate = DetectionGate(flipped, SENSOR, None, "x,y,z")
    for k in range(100):
        t0, t1 = 10_000 * k, 10_000 * (k + 1)
        imu_dev = _imu(t0, t1)
        if len(imu_dev):
            imu_dev = imu_dev.copy()
            imu_dev["gy"] *= -1.0
        gate.note_imu(imu_dev)
        u, v = _pixel(t0 + 5_000, 0.17)
        gate.process([Detection(t0 + 5_000, (u - 4, v - 5, u + 4, v + 5), (u, v), 50, 3, 0.5,
                                1)], None, t1)
    assert gate.stats.dropped["gate_static_image"] >= 90


def test_an_intruder_moving_against_the_pan_is_still_reported() -> None:
    # GIVEN something moving 0.1 rad/s in the world (32 px/s, 2 m/s at 20 m) while the
    # camera pans the other way faster
    def walker(t_us: int) -> float:
        return 0.17 - 0.1 * t_us * 1e-6

    reported, gate = _fly(CFG, walker, imu=True)
    # THEN it is reported once it has netted the travel bar (well before the end)
    assert reported > 50
    assert gate.stats.dropped.get("gate_static_image", 0) < 40


def test_attitude_follows_the_gyro_and_restarts_after_a_gap() -> None:
    g = GyroAttitude(F_PX, CX, CY, keep_us=2_000_000)
    g.add(_imu(0, 500_000))
    r = g.at(499_000)
    assert r is not None
    np.testing.assert_allclose(r, _ry(PAN_RAD_S * 0.499), atol=1e-9)  # identity at t = 0
    # a ray derotated into the first orientation is the fixed direction's pixel at t = 0
    u, v = _pixel(400_000, 0.17)
    ref = g.at(0)
    assert ref is not None
    p = g.derotate(g.ray(g.at(400_000), u, v), ref)  # type: ignore[arg-type]
    assert p is not None
    assert np.allclose(p, _pixel(0, 0.17), atol=1e-6)
    assert g.at(600_000) is None  # 100 ms past the last sample: no orientation
    epoch = g.epoch
    g.add(_imu(700_000, 800_000))  # after a 200 ms gap: a new fixed frame
    assert g.epoch == epoch + 1
    np.testing.assert_allclose(g.at(700_000), np.eye(3), atol=1e-12)  # type: ignore[arg-type]


def test_a_gap_inside_one_batch_restarts_the_frame_as_between_two() -> None:
    # GIVEN a pan that stops during a 50 ms IMU dropout: the first sample after it reads
    # 0 rad/s, the rate held over the dropout is not the one the camera turned at
    before, after = _imu(0, 100_000), _imu(150_000, 250_000)
    after["gy"] = 0.0
    split = GyroAttitude(F_PX, CX, CY, keep_us=2_000_000)
    split.add(before)
    split.add(after)
    whole = GyroAttitude(F_PX, CX, CY, keep_us=2_000_000)
    whole.add(np.concatenate((before, after)))
    # THEN one batch holding the gap restarts the fixed frame just as two batches do
    assert whole.epoch == split.epoch == 2
    assert whole.samples == split.samples == 200
    for t in (50_000, 160_000, 249_000):
        a, b = whole.at(t), split.at(t)
        assert (a is None) == (b is None)
        if a is not None:
            np.testing.assert_allclose(a, b, atol=1e-12)  # type: ignore[arg-type]
    np.testing.assert_allclose(whole.at(200_000), np.eye(3), atol=1e-12)  # type: ignore[arg-type]


def test_samples_without_a_rate_are_skipped_not_integrated() -> None:
    g = GyroAttitude(F_PX, CX, CY, keep_us=2_000_000)
    imu = _imu(0, 100_000)
    imu["gz"][10:20] = np.nan
    g.add(imu)
    assert g.skipped == 10 and g.samples == 90
    r = g.at(99_000)
    assert r is not None and np.isfinite(r).all()
    np.testing.assert_allclose(r, _ry(PAN_RAD_S * 0.099), atol=1e-3)  # 10 ms held over


def test_axes_mapping_is_checked() -> None:
    import pytest

    from payload.errors import ConfigError
    from payload.imu import axes_matrix

    np.testing.assert_array_equal(axes_matrix("x,-y,-z"), np.diag([1.0, -1.0, -1.0]))
    for bad in ("x,y", "x,y,w", "x,x,z", "-x,y,z"):  # short, unknown, repeated, a mirror
        with pytest.raises(ValueError, match="IMU axes"):
            axes_matrix(bad)
    with pytest.raises(ConfigError, match="detection.imu_to_camera"):
        dataclasses.replace(CFG, imu_to_camera="x,y")


def test_axes_mapping_takes_one_sign_per_axis() -> None:
    import pytest

    from payload.imu import axes_matrix

    np.testing.assert_array_equal(axes_matrix(" +x , -y , -z "), np.diag([1.0, -1.0, -1.0]))
    # a doubled sign is a typo, not a sign: "x,+-y,+-z" was read as the aligned "x,y,z"
    # and "--x,-y,z" as "-x,-y,z" (both rotations, so the mirror check let them through)
    for bad in ("x,+-y,+-z", "--x,-y,z", "x,-+y,-+z", "x,y,++z"):
        with pytest.raises(ValueError, match="IMU axes"):
            axes_matrix(bad)
