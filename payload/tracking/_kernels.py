"""Per-event kernels of the tracking checker (numba; plain-Python twins in tests/kernels)."""

from __future__ import annotations

import numpy as np

from payload._numba import njit


@njit
def count_in_boxes(x: np.ndarray, y: np.ndarray, boxes: np.ndarray, counts: np.ndarray) -> int:
    """Add to ``counts[k]`` the events whose pixel centre lies in ``boxes[k]``.

    :param x: event columns (int16, px); :param y: event rows.
    :param boxes: ``(k, 4)`` float64 ``(x0, y0, x1, y1)`` px, half-open ``[x0, x1)``; pixel
        ``(i, j)`` has its centre at ``(i + 0.5, j + 0.5)``. Boxes may overlap: an event
        counts in each box that holds it.
    :param counts: ``(k,)`` int64, incremented in place.
    :return: events that fell in at least one box.
    """
    n_in = 0
    k = boxes.shape[0]
    for i in range(x.shape[0]):
        cx = x[i] + 0.5
        cy = y[i] + 0.5
        hit = False
        for b in range(k):
            if boxes[b, 0] <= cx < boxes[b, 2] and boxes[b, 1] <= cy < boxes[b, 3]:
                counts[b] += 1
                hit = True
        if hit:
            n_in += 1
    return n_in


@njit
def mask_in_boxes(x: np.ndarray, y: np.ndarray, boxes: np.ndarray, keep: np.ndarray) -> int:
    """Set ``keep[i]`` when event ``i``'s pixel centre lies in any of ``boxes`` (the ROI union).

    Same box convention as :func:`count_in_boxes` (float64 ``(x0, y0, x1, y1)`` px, half-open,
    pixel centres at ``+ 0.5``). ``keep`` is a ``(n,)`` bool array, overwritten in place.

    :return: number of kept events.
    """
    n_in = 0
    k = boxes.shape[0]
    for i in range(x.shape[0]):
        cx = x[i] + 0.5
        cy = y[i] + 0.5
        hit = False
        for b in range(k):
            # bitwise, not short-circuit: events are random w.r.t. boxes, branches mispredict
            hit |= ((boxes[b, 0] <= cx) & (cx < boxes[b, 2])
                    & (boxes[b, 1] <= cy) & (cy < boxes[b, 3]))
        keep[i] = hit
        n_in += hit
    return n_in
