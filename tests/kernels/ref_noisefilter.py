"""Plain-Python twin of ``payload.noisefilter._kernels`` (unpadded map, explicit bounds)."""

from __future__ import annotations

import numpy as np


def ba_filter(t, x, y, last_t, window_us, min_support):
    """``last_t`` is ``(height, width)`` int64; returns the keep mask."""
    h, w = last_t.shape
    keep = []
    for ti, xi, yi in zip(t.tolist(), x.tolist(), y.tolist(), strict=True):
        s = 0
        for dy in (-1, 0, 1):
            for dx in (-1, 0, 1):
                if dx == 0 and dy == 0:
                    continue
                u, v = xi + dx, yi + dy
                # Python ints: ``ti - last`` with last = "never" (-2^62) overflows int64
                # once ti > 2^62; the kernel compares ``last >= ti - window_us`` instead
                if 0 <= u < w and 0 <= v < h and ti - int(last_t[v, u]) <= window_us:
                    s += 1
        keep.append(s >= min_support)
        last_t[yi, xi] = ti
    return np.array(keep, dtype=bool)
