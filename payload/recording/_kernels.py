"""Per-event packing of the ``/events`` columns (numba), one pass over the event records.

Reference twin: ``tests/kernels/ref_recording.py``.
"""

from __future__ import annotations

import numpy as np

from payload._numba import njit


@njit
def pack_columns(t: np.ndarray, x: np.ndarray, y: np.ndarray, p: np.ndarray, t_base_us: int,
                 dt_out: np.ndarray, x_out: np.ndarray, y_out: np.ndarray,
                 p_out: np.ndarray) -> None:
    """Write ``dt_out[i] = t[i] - t_base_us`` (uint32, µs), ``x_out`` / ``y_out`` (int16, the
    bit pattern the format stores as u16) and the polarity bits ``p_out`` (uint8,
    ``ceil(n / 8)`` bytes, bit ``i % 8`` of byte ``i // 8`` = event ``i`` is ON; unused high
    bits of the last byte 0, as ``numpy.packbits(bitorder="little")``). The caller checked
    that every ``t - t_base_us`` fits in a u32. Replaces four numpy passes and three
    temporaries over the strided fields (the writer thread's largest Python-side cost)."""
    n = t.shape[0]
    bits = 0
    for i in range(n):
        dt_out[i] = t[i] - t_base_us
        x_out[i] = x[i]
        y_out[i] = y[i]
        if p[i] != 0:
            bits |= 1 << (i & 7)
        if (i & 7) == 7:
            p_out[i >> 3] = bits
            bits = 0
    if n & 7:
        p_out[n >> 3] = bits
