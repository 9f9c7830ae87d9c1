"""Compiled IMU helpers (plain twins in tests/kernels/ref_gate.py): the camera's orientation
from its gyro, for the gate's derotation (``payload.clustering._gate_gyro``) and the axes
estimate (``payload.imu_axes``)."""

from __future__ import annotations

import numpy as np

from payload._numba import njit


@njit
def integrate_gyro(t_us: np.ndarray, w_rad_s: np.ndarray, r0: np.ndarray, t0_us: int,
                   out: np.ndarray) -> None:
    """Orientations of a camera from its angular rates: ``out[k]`` (3x3, camera -> fixed
    frame) = ``out[k-1] @ exp([w_k dt_k]x)`` with ``dt_k = t_k - t_{k-1}`` (µs, sample 0
    against ``t0_us``, the time of ``r0``) and ``w`` (``(n, 3)`` rad/s, camera axes) held
    over the interval before its sample; Rodrigues' formula, then one Gram-Schmidt step per
    sample so that the product stays a rotation over minutes."""
    r = r0.copy()
    t_prev = t0_us
    for k in range(t_us.shape[0]):
        dt = (t_us[k] - t_prev) * 1e-6
        t_prev = t_us[k]
        ax, ay, az = w_rad_s[k, 0] * dt, w_rad_s[k, 1] * dt, w_rad_s[k, 2] * dt
        th = np.sqrt(ax * ax + ay * ay + az * az)
        e = np.eye(3)
        if th > 0.0:
            kx, ky, kz = ax / th, ay / th, az / th
            s, c = np.sin(th), 1.0 - np.cos(th)
            e[0, 0] = 1.0 - c * (ky * ky + kz * kz)
            e[0, 1] = -s * kz + c * kx * ky
            e[0, 2] = s * ky + c * kx * kz
            e[1, 0] = s * kz + c * kx * ky
            e[1, 1] = 1.0 - c * (kx * kx + kz * kz)
            e[1, 2] = -s * kx + c * ky * kz
            e[2, 0] = -s * ky + c * kx * kz
            e[2, 1] = s * kx + c * ky * kz
            e[2, 2] = 1.0 - c * (kx * kx + ky * ky)
        r = r @ e
        # re-orthonormalise the columns (float error grows as sqrt(samples) otherwise)
        c0 = r[:, 0] / np.sqrt(np.sum(r[:, 0] ** 2))
        c1 = r[:, 1] - np.sum(c0 * r[:, 1]) * c0
        c1 = c1 / np.sqrt(np.sum(c1 ** 2))
        r[:, 0] = c0
        r[:, 1] = c1
        r[:, 2] = np.cross(c0, c1)
        out[k] = r
