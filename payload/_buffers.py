"""A reusable per-batch output array, so stages allocate nothing per batch in steady state."""

from __future__ import annotations

from typing import Any

import numpy as np


class GrowBuffer:
    """``take(n)`` returns a view of ``n`` elements of one array that only ever grows
    (doubling), so its contents are valid until the next ``take``."""

    def __init__(self, dtype: Any) -> None:
        self._a = np.empty(0, dtype=dtype)

    def take(self, n: int) -> np.ndarray:
        if self._a.shape[0] < n:
            self._a = np.empty(max(n, 2 * self._a.shape[0]), dtype=self._a.dtype)
        return self._a[:n]
