"""Per-event accumulation and per-pixel colouring of event frames (numba).

Reference twins: ``tests/kernels/ref_frames.py``.
"""

from __future__ import annotations

import numpy as np

from payload._numba import njit

COUNT_MAX = 65535  # uint16 counters saturate instead of wrapping


@njit
def accumulate(x: np.ndarray, y: np.ndarray, p: np.ndarray, on: np.ndarray,
               off: np.ndarray) -> None:
    """Add one count per event to ``on`` (p != 0) or ``off`` (p == 0), both uint16 (h, w),
    saturating at 65535. Coordinates must be inside the arrays (the batch was validated)."""
    for i in range(x.shape[0]):
        yy = y[i]
        xx = x[i]
        if p[i] != 0:
            if on[yy, xx] < COUNT_MAX:
                on[yy, xx] += 1
        elif off[yy, xx] < COUNT_MAX:
            off[yy, xx] += 1


@njit
def colorize(on: np.ndarray, off: np.ndarray, saturation: int, rgb: np.ndarray) -> None:
    """RGB (h, w, 3) uint8: red = ON level, blue = OFF level, green 0, black where silent.

    level = min(255, count * 255 // saturation): ``saturation`` events give full colour.
    The levels come from a table of ``saturation + 1`` entries built once per frame: an
    integer division per pixel and polarity was a third of the frame's cost.
    """
    lut = np.empty(saturation + 1, np.uint8)
    for c in range(saturation + 1):
        v = c * 255 // saturation
        lut[c] = 255 if v > 255 else v
    h, w = on.shape
    for r in range(h):
        for c in range(w):
            a = on[r, c]
            b = off[r, c]
            rgb[r, c, 0] = lut[saturation if a > saturation else a]
            rgb[r, c, 1] = 0
            rgb[r, c, 2] = lut[saturation if b > saturation else b]


@njit
def accumulate_until(t: np.ndarray, x: np.ndarray, y: np.ndarray, p: np.ndarray, i0: int,
                     t_end_us: int, hist: np.ndarray, counts: np.ndarray) -> int:
    """Count events ``i0, i0 + 1, ...`` while ``t[i] < t_end_us`` (``t`` sorted, µs) into
    ``hist`` uint16 ``(h, w, 2)``: ``[..., 0]`` ON (p != 0), ``[..., 1]`` OFF, saturating at
    65535; add the ON / OFF events taken to ``counts[0]`` / ``counts[1]`` (int64). Returns
    the index of the first event not taken. One pass over the strided event fields
    (instead of a ``searchsorted`` and a ``count_nonzero`` that copy them first), and
    branch-free on the polarity: a 50/50 ON/OFF branch mispredicts on every other event."""
    n = t.shape[0]
    i = i0
    n_off = 0
    while i < n and t[i] < t_end_us:
        k = np.int64(p[i] == 0)
        v = hist[y[i], x[i], k]
        hist[y[i], x[i], k] = v + (v < COUNT_MAX)
        n_off += int(k)
        i += 1
    counts[0] += i - i0 - n_off
    counts[1] += n_off
    return i
