"""Compiled background-activity (nearest-neighbour in space-time) noise filter kernel.

State handed in by the wrapper and mutated here:

- ``last_t`` int64 ``(height + 2, width + 2)``: time of the last event of each pixel, with a
  one-pixel border that never fires, so the 3x3 look-up needs no bounds checks. "Never fired"
  is a large negative time.
"""

from __future__ import annotations

import numpy as np

from payload._numba import njit


@njit
def ba_filter(t: np.ndarray, x: np.ndarray, y: np.ndarray, last_t: np.ndarray,
              window_us: int, min_support: int, keep: np.ndarray) -> int:
    """Keep an event when at least ``min_support`` of its 8 neighbours fired within
    ``window_us`` before it (``t - last <= window_us``); every event then stamps its own pixel,
    kept or not (Delbruck's filter: the pixel's own past does not count, so a hot pixel
    does not support itself). Writes ``keep[i]``; returns the number kept."""
    stride = last_t.shape[1]
    flat = last_t.ravel()
    n_kept = 0
    for i in range(t.shape[0]):
        ti = t[i]
        b = (y[i] + 1) * stride + x[i] + 1
        lim = ti - window_us
        s = ((flat[b - stride - 1] >= lim) + (flat[b - stride] >= lim)
             + (flat[b - stride + 1] >= lim) + (flat[b - 1] >= lim) + (flat[b + 1] >= lim)
             + (flat[b + stride - 1] >= lim) + (flat[b + stride] >= lim)
             + (flat[b + stride + 1] >= lim))
        k = s >= min_support
        keep[i] = k
        n_kept += k
        flat[b] = ti
    return n_kept
