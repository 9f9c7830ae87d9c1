"""Plain-Python twin of ``payload.recording._kernels``."""

from __future__ import annotations

import numpy as np


def pack_columns(t, x, y, p, t_base_us: int, dt_out: np.ndarray, x_out: np.ndarray,
                 y_out: np.ndarray, p_out: np.ndarray) -> None:
    tl, xl, yl, pl = t.tolist(), x.tolist(), y.tolist(), p.tolist()
    for i in range(len(tl)):
        dt_out[i] = tl[i] - t_base_us
        x_out[i] = xl[i]
        y_out[i] = yl[i]
    for k in range((len(pl) + 7) // 8):
        byte = 0
        for b, pp in enumerate(pl[8 * k:8 * k + 8]):
            byte |= (1 if pp else 0) << b
        p_out[k] = byte
