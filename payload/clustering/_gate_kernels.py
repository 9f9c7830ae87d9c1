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
def box_polarity_counts(x: np.ndarray, y: np.ndarray, p: np.ndarray, boxes: np.ndarray,
                        out: np.ndarray) -> None:
    """``out[k] = (ON, OFF)`` events inside box ``k`` (``(m, 4)`` float64 ``x0, y0, x1, y1``
    px, ``x1``/``y1`` exclusive; an event at pixel ``(x, y)`` is inside when
    ``x0 <= x < x1`` and ``y0 <= y < y1``); ``out`` is ``(m, 2)`` int64, zeroed here. An
    event inside several boxes counts in each."""
    m = boxes.shape[0]
    out[:, :] = 0
    if m == 0:
        return
    # the union of the boxes: most events of a package lie outside every box
    ux0, uy0, ux1, uy1 = boxes[0, 0], boxes[0, 1], boxes[0, 2], boxes[0, 3]
    for k in range(1, m):
        ux0 = min(ux0, boxes[k, 0])
        uy0 = min(uy0, boxes[k, 1])
        ux1 = max(ux1, boxes[k, 2])
        uy1 = max(uy1, boxes[k, 3])
    for i in range(x.shape[0]):
        xi = float(x[i])
        yi = float(y[i])
        if xi < ux0 or xi >= ux1 or yi < uy0 or yi >= uy1:
            continue
        col = 0 if p[i] else 1
        for k in range(m):
            if boxes[k, 0] <= xi < boxes[k, 2] and boxes[k, 1] <= yi < boxes[k, 3]:
                out[k, col] += 1
