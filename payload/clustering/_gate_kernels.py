"""Compiled per-package helper of the detection gate (plain-numpy twin in tests/kernels)."""

from __future__ import annotations

import numpy as np

from payload._numba import njit


@njit
def box_components(boxes: np.ndarray, gap_px: float) -> np.ndarray:
    """Label of the connected component of each box (``(n, 4)`` float64 ``x0, y0, x1, y1``
    px); two boxes touch when they overlap once both are grown by ``gap_px``.

    The label propagation of the numpy version step for step (each round, a box takes the
    smallest label among the boxes it touches, itself included when it touches itself;
    ``n`` when it touches none; until nothing changes, at most ``n`` rounds), in one call
    instead of ~4 numpy operations per round.
    """
    n = boxes.shape[0]
    lab = np.arange(n)
    if n < 2:
        return lab
    touch = np.zeros((n, n), np.bool_)
    for i in range(n):
        for j in range(n):
            touch[i, j] = (boxes[i, 0] - gap_px < boxes[j, 2]
                           and boxes[j, 0] - gap_px < boxes[i, 2]
                           and boxes[i, 1] - gap_px < boxes[j, 3]
                           and boxes[j, 1] - gap_px < boxes[i, 3])
    new = np.empty(n, np.int64)
    for _ in range(n):
        changed = False
        for i in range(n):
            m = n
            for j in range(n):
                if touch[i, j] and lab[j] < m:
                    m = lab[j]
            new[i] = m
            changed |= m != lab[i]
        if not changed:
            break
        lab[:] = new
    return lab


@njit
def box_polarity_counts(rows: np.ndarray, boxes: np.ndarray, out: np.ndarray) -> None:
    """``out[k] = (ON, OFF)`` events inside box ``k`` (``(m, 4)`` float64 ``x0, y0, x1, y1``
    px, ``x1``/``y1`` exclusive; an event at pixel ``(x, y)`` is inside when
    ``x0 <= x < x1`` and ``y0 <= y < y1``); ``out`` is ``(m, 2)`` int64, zeroed here. An
    event inside several boxes counts in each. ``rows`` are the events as contiguous
    ``(n, 8)`` int16 rows of ``EVENT_DTYPE`` (x at 4, y at 5, the polarity byte low in 6):
    strided field views cost ~3 ns per event here."""
    m = boxes.shape[0]
    out[:, :] = 0
    # integer bounds (pixels are integers: x >= x0 <=> x >= ceil(x0), x < x1 <=> x < ceil(x1))
    # and branch-free sums: events fall in and out of the boxes at random
    for k in range(m):
        x0 = np.int64(np.ceil(boxes[k, 0]))
        x1 = np.int64(np.ceil(boxes[k, 2]))
        y0 = np.int64(np.ceil(boxes[k, 1]))
        y1 = np.int64(np.ceil(boxes[k, 3]))
        n_in = np.int64(0)
        n_on = np.int64(0)
        for i in range(rows.shape[0]):
            xi = np.int64(rows[i, 4])
            yi = np.int64(rows[i, 5])
            inside = np.int64((xi >= x0) & (xi < x1) & (yi >= y0) & (yi < y1))
            n_in += inside
            n_on += inside & np.int64((rows[i, 6] & 0xFF) != 0)
        out[k, 0] = n_on
        out[k, 1] = n_in - n_on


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
