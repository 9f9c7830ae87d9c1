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

