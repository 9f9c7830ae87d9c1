"""Numpy twin of ``payload.clustering._gate_kernels.box_components`` (the detection gate's
merge step as it ran before the kernel)."""

from __future__ import annotations

import numpy as np


def box_components(boxes: np.ndarray, gap_px: float) -> np.ndarray:
    """Label of the connected component of each box; boxes touch within ``gap_px``."""
    n = len(boxes)
    lab = np.arange(n)
    if n < 2:
        return lab
    x0, y0, x1, y1 = (boxes[:, k] for k in range(4))
    touch = ((x0[:, None] - gap_px < x1[None, :]) & (x0[None, :] - gap_px < x1[:, None])
             & (y0[:, None] - gap_px < y1[None, :]) & (y0[None, :] - gap_px < y1[:, None]))
    # label propagation: min label over neighbours until stable (<= n rounds, n is small)
    for _ in range(n):
        new = np.where(touch, lab[None, :], n).min(axis=1)
        if np.array_equal(new, lab):
            break
        lab = new
    return lab


def box_polarity_counts(x: np.ndarray, y: np.ndarray, p: np.ndarray, boxes: np.ndarray
                        ) -> np.ndarray:
    """``(m, 2)`` ON / OFF event counts inside each box (``x1``/``y1`` exclusive)."""
    out = np.zeros((len(boxes), 2), np.int64)
    for k, (x0, y0, x1, y1) in enumerate(boxes):
        inside = (x >= x0) & (x < x1) & (y >= y0) & (y < y1)
        out[k, 0] = np.count_nonzero(inside & (p != 0))
        out[k, 1] = np.count_nonzero(inside & (p == 0))
    return out


def integrate_gyro(t_us: np.ndarray, w_rad_s: np.ndarray, r0: np.ndarray, t0_us: int
                   ) -> np.ndarray:
    """Plain twin of ``payload._imu_kernels.integrate_gyro``: the rotation vector of each interval
    through scipy-free Rodrigues via the matrix exponential of the skew matrix (series)."""
    out = np.empty((len(t_us), 3, 3))
    r = r0.copy()
    t_prev = t0_us
    for k in range(len(t_us)):
        dt = (int(t_us[k]) - t_prev) * 1e-6
        t_prev = int(t_us[k])
        a = w_rad_s[k] * dt
        skew = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
        e = np.eye(3)
        term = np.eye(3)
        for j in range(1, 20):  # exp series: exact to float precision for small angles
            term = term @ skew / j
            e = e + term
        r = r @ e
        out[k] = r
    return out
