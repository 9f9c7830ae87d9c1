"""The simulated camera's IMU: gyro and accelerometer samples on a fixed rate grid.

The IMU is rigid with the camera and aligned with its OpenCV axes (x right, y down, z along
the optical axis); the camera sits at the vehicle's position (no lever arm). At each grid time
``t_k = round(k * 1e6 / imu_rate_hz)`` µs of stream time:

- gyro: the camera's angular velocity in camera axes, from the trajectory's rotation
  ``R_wc`` (camera to world ENU): ``R_wc(t - h)^T R_wc(t + h) = exp([w]x 2h)``, ``w`` from its
  skew part (``h`` = 10 µs, so the 400 Hz vibration limit and its harmonic are resolved),
  plus a constant per-axis bias (drawn once per seed) and white noise;
- accelerometer: the specific force ``R_wc(t)^T (a(t) + g e_up)``, ``a`` the second
  difference of the position over 1 ms, plus white noise; at rest it reads +g upwards, so a
  nadir camera (optical axis down) reads ``az = -g``;
- ``temp_c`` NaN (not modelled).

Samples are computed ahead in blocks of ``_BLOCK_S`` of stream time (one vectorised pass per
block, not per batch: a batch holds 0-5 samples at 1 kHz), each block's noise from its own
generator ``[seed, 5, block]``, so the samples do not depend on how the stream is cut.
The IMU draws from no generator the renderer uses: the events are the same with or without.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from payload.config.schema import SimConfig
from payload.imu import NO_IMU, ImuArray, concat_imu, make_imu
from payload.sources.sim.camera import PinholeCamera
from payload.sources.sim.trajectory import G_MPS2, Trajectory

_ROT_FD_S = 10e-6  # half-step of the rotation's central difference (800 Hz: 0.04 % error)
_ACC_FD_S = 1e-3  # step of the position's second difference (the path is smooth)
_BLOCK_S = 0.25  # stream time computed per vectorised pass (~0.8 ms at 1 kHz)


class SimImu:
    """The IMU samples of a :class:`~payload.sources.sim.SimSource` (see the module doc)."""

    def __init__(self, cfg: SimConfig, trajectory: Trajectory, camera: PinholeCamera) -> None:
        self.rate_hz = cfg.imu_rate_hz
        self.period_us = 1e6 / cfg.imu_rate_hz if cfg.imu_rate_hz > 0 else math.inf
        self.gyro_noise = cfg.imu_gyro_noise_rad_s
        self.accel_noise = cfg.imu_accel_noise_mps2
        self.seed = cfg.seed
        self.gyro_bias = (np.random.default_rng([cfg.seed, 4]).uniform(-1.0, 1.0, 3)
                          * cfg.imu_gyro_bias_rad_s)
        self._trajectory = trajectory
        self._camera = camera
        self._block_n = max(1, round(cfg.imu_rate_hz * _BLOCK_S))
        self.reset()

    def reset(self) -> None:
        """Start a new run at ``k = 0`` (the stream replays the same samples)."""
        self._buf: ImuArray = NO_IMU  # computed, not yet returned
        self._buf_t = np.zeros(0, np.int64)  # their times
        self._next_k = 0  # first sample not computed
        self._next_t = 0  # its time
        self._first_t = 0  # time of the first sample in _buf (else _next_t)

    def grid_us(self, k: npt.ArrayLike) -> npt.NDArray[np.int64]:
        """Stream time (µs) of sample ``k``."""
        return np.rint(np.asarray(k, dtype=np.float64) * self.period_us).astype(np.int64)

    def until(self, t_us: int) -> ImuArray:
        """Every sample not yet returned with ``t < t_us`` (sorted; ``NO_IMU`` if none).

        Called once per batch (~0.2-5 ms at 0-5 samples): plain int compares when there is
        nothing to return, one ``searchsorted`` when there is."""
        if self.rate_hz <= 0:
            return NO_IMU
        while self._next_t < t_us:
            self._extend()
        if self._first_t >= t_us:
            return NO_IMU
        k = int(self._buf_t.searchsorted(t_us))
        out = self._buf[:k]
        self._buf, self._buf_t = self._buf[k:], self._buf_t[k:]
        self._first_t = int(self._buf_t[0]) if self._buf_t.shape[0] else self._next_t
        return out

    def _extend(self) -> None:
        """Compute the next block (its noise from its own generator)."""
        n = self._block_n
        b = self._next_k // n
        t = self.grid_us(np.arange(self._next_k, self._next_k + n + 1))
        block = self.samples(t[:n], np.random.default_rng([self.seed, 5, b]))
        self._buf = concat_imu([self._buf, block])
        self._buf_t = np.ascontiguousarray(self._buf["t"])
        self._first_t = int(self._buf_t[0])
        self._next_k += n
        self._next_t = int(t[n])

    def samples(self, t_us: npt.ArrayLike, rng: np.random.Generator | None = None) -> ImuArray:
        """The IMU at the times ``t_us`` (n,): bias always, white noise when ``rng`` is given."""
        t_i = np.asarray(t_us, dtype=np.int64).reshape(-1)
        t = t_i * 1e-6
        n = t.shape[0]
        h = _ROT_FD_S
        R = self._camera.rot_world_cam_many(
            self._trajectory.attitudes(np.concatenate([t - h, t, t + h])))
        R0, R1, R2 = R[:n], R[n:2 * n], R[2 * n:]
        M = np.einsum("nji,njk->nik", R0, R2)  # R0^T R2: the rotation over 2h, camera axes
        v = 0.5 * np.stack([M[:, 2, 1] - M[:, 1, 2], M[:, 0, 2] - M[:, 2, 0],
                            M[:, 1, 0] - M[:, 0, 1]], axis=1)  # sin(angle) * axis
        s = np.linalg.norm(v, axis=1)
        scale = np.arcsin(np.minimum(s, 1.0)) / np.where(s > 0, s, 1.0)
        scale[s == 0] = 1.0
        gyro = v * (scale / (2 * h))[:, None] + self.gyro_bias
        H = _ACC_FD_S
        p = self._trajectory.positions(np.concatenate([t - H, t, t + H]))
        f_w = (p[:n] - 2 * p[n:2 * n] + p[2 * n:]) / (H * H)
        f_w[:, 2] += G_MPS2  # specific force: minus gravity, i.e. +g upwards at rest
        accel = np.einsum("nji,nj->ni", R1, f_w)  # R1^T f_w: in camera axes
        if rng is not None:
            gyro += rng.normal(0.0, self.gyro_noise, (n, 3))
            accel += rng.normal(0.0, self.accel_noise, (n, 3))
        return make_imu(t_i, accel, gyro)  # temperature not modelled: NaN
