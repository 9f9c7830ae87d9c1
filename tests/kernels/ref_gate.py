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
