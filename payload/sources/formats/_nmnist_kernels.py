"""Compiled decoder for N-MNIST / N-Caltech101 ``.bin`` records (5 bytes per event).

Record: byte 0 = x, byte 1 = y, byte 2 bit 7 = polarity, bits 22..0 of bytes 2-4 =
timestamp (µs, big-endian). A record with y == 240 is not an event but a timestamp overflow
marker: every later timestamp gains 2**13 µs (as in Orchard's ``Read_Ndataset.m``).
"""

from __future__ import annotations

import numpy as np

from payload._numba import njit

OVERFLOW_Y = 240
OVERFLOW_STEP_US = 1 << 13


@njit
def decode_nmnist(
    raw: np.ndarray,
    t_offset_us: int,
    prev_t_us: int,
    out_t: np.ndarray,
    out_x: np.ndarray,
    out_y: np.ndarray,
    out_p: np.ndarray,
) -> tuple[int, int, int, int]:
    """Decode ``len(raw) // 5`` records of ``raw`` (uint8).

    ``t_offset_us`` is the overflow offset carried from earlier blocks. Decoding stops at
    the first event whose time is below ``prev_t_us`` (damage).
    Returns ``(n_events, n_records_consumed, t_offset_us, prev_t_us)``.
    """
    n_rec = raw.shape[0] // 5
    k = 0
    for i in range(n_rec):
        b = i * 5
        y = raw[b + 1]
        if y == OVERFLOW_Y:
            t_offset_us += OVERFLOW_STEP_US
            continue
        t = ((np.int64(raw[b + 2]) & 127) << 16) | (np.int64(raw[b + 3]) << 8) | np.int64(raw[b + 4])
        t += t_offset_us
        if t < prev_t_us:
            return k, i, t_offset_us, prev_t_us
        out_t[k] = t
        out_x[k] = raw[b]
        out_y[k] = y
        out_p[k] = raw[b + 2] >> 7
        prev_t_us = int(t)
        k += 1
    return k, n_rec, t_offset_us, prev_t_us
