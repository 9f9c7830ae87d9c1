"""Plain-Python twin of ``payload.rate._kernels``."""

from __future__ import annotations

import numpy as np

_MASK = (1 << 64) - 1


def random_keep(words_in: np.ndarray, words_out: np.ndarray, keep_below: int,
                state: np.ndarray) -> int:
    s = int(state[0])
    j = 0
    rows = words_in.tolist()
    for i in range(len(rows)):
        s = (s + 0x9E3779B97F4A7C15) & _MASK
        z = s
        z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & _MASK
        z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & _MASK
        z ^= z >> 31
        if (z >> 11) < int(keep_below):
            words_out[j, 0], words_out[j, 1] = rows[i]
            j += 1
    state[0] = s
    return j
