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
