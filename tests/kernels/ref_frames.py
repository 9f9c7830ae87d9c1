"""Plain-Python twins of ``payload.frames._kernels``."""

from __future__ import annotations

import numpy as np


def accumulate(x, y, p, on: np.ndarray, off: np.ndarray) -> None:
    for xx, yy, pp in zip(x.tolist(), y.tolist(), p.tolist(), strict=True):
        target = on if pp else off
        target[yy, xx] = min(int(target[yy, xx]) + 1, 65535)


def colorize(on: np.ndarray, off: np.ndarray, saturation: int) -> np.ndarray:
    h, w = on.shape
    rgb = np.zeros((h, w, 3), np.uint8)
    for r in range(h):
        for c in range(w):
            rgb[r, c, 0] = min(255, int(on[r, c]) * 255 // saturation)
            rgb[r, c, 2] = min(255, int(off[r, c]) * 255 // saturation)
    return rgb


def accumulate_until(t, x, y, p, i0: int, t_end_us: int, hist: np.ndarray,
                     counts: np.ndarray) -> int:
    i = i0
    tl = t.tolist()
    while i < len(tl) and tl[i] < t_end_us:
        k = 0 if p[i] else 1
        hist[y[i], x[i], k] = min(int(hist[y[i], x[i], k]) + 1, 65535)
        counts[k] += 1
        i += 1
    return i
