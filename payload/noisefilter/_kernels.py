"""Compiled background-activity (nearest-neighbour in space-time) noise filter kernel.

State handed in by the wrapper and mutated here:

- ``last_t`` int64 ``(height + 2, width + 2)``: time of the last event of each pixel, with a
  one-pixel border that never fires, so the 3x3 look-up needs no bounds checks. "Never fired"
  is a large negative time. An event off the sensor (``x`` outside ``[0, width)`` or ``y``
  outside ``[0, height)``) is not kept and stamps nothing: it would otherwise stamp the
  border (which then supports the edge pixels) or write past the map.
"""

from __future__ import annotations

import numpy as np

from payload._numba import njit


@njit
def ba_filter(t: np.ndarray, x: np.ndarray, y: np.ndarray, last_t: np.ndarray,
              window_us: int, min_support: int, keep: np.ndarray) -> tuple[int, int]:
    """Keep an event when at least ``min_support`` of its 8 neighbours fired within
    ``window_us`` before it (``t - last <= window_us``); every event then stamps its own pixel,
    kept or not (Delbruck's filter: the pixel's own past does not count, so a hot pixel
    does not support itself). Writes ``keep[i]``; returns ``(kept, off_sensor)``."""
    stride = last_t.shape[1]
    width = stride - 2
    height = last_t.shape[0] - 2
    flat = last_t.ravel()
    n_kept = 0
    n_off = 0
    for i in range(t.shape[0]):
        ti = t[i]
        xi = np.int64(x[i])
        yi = np.int64(y[i])
        if xi < 0 or xi >= width or yi < 0 or yi >= height:
            keep[i] = False
            n_off += 1
            continue
        b = (yi + 1) * stride + xi + 1
        lim = ti - window_us
        s = ((flat[b - stride - 1] >= lim) + (flat[b - stride] >= lim)
             + (flat[b - stride + 1] >= lim) + (flat[b - 1] >= lim) + (flat[b + 1] >= lim)
             + (flat[b + stride - 1] >= lim) + (flat[b + stride] >= lim)
             + (flat[b + stride + 1] >= lim))
        k = s >= min_support
        keep[i] = k
        n_kept += k
        flat[b] = ti
    return n_kept, n_off
