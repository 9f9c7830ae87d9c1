"""Package latencies of a run in bounded memory.

The run loop kept every package's latency in a Python list for the summary's percentiles:
~500 packages per second of stream is 1.8 M floats (~58 MB) per hour of flight, without
bound on a tethered or long patrol mission. :class:`LatencyLog` keeps the first
``exact_cap`` values exactly (percentiles as ``numpy.percentile`` gives them, so short runs,
tests and benchmarks are unchanged) and, for every value, a histogram of log-spaced bins
(1 µs .. 100 s, 2.3 % wide) that answers beyond the cap within a bin's width; the maximum
is always exact. Memory: 0.8 MB for the exact values, 6 kB for the histogram.
"""

from __future__ import annotations

import bisect
from collections import deque

import numpy as np

_BINS_PER_DECADE = 100
_LO_MS, _HI_MS = 1e-3, 1e5
_EDGES_MS = 10.0 ** np.arange(np.log10(_LO_MS), np.log10(_HI_MS) + 1e-9, 1 / _BINS_PER_DECADE)
_EDGES_LIST = _EDGES_MS.tolist()  # bisect on a list: ~0.3 µs a value, not numpy's ~1 µs
QUANTILES = (50, 90, 99)


class LatencyLog:
    """``add`` latencies (ms); ``percentiles()`` p50/p90/p99/max; ``recent()`` the newest.

    :param exact_cap: values kept exactly (``numpy.percentile`` of them while the run has
        no more); beyond it the histogram answers.
    :param recent: how many of the newest values :meth:`recent` returns (the stats records'
        rolling percentiles).
    """

    def __init__(self, exact_cap: int = 100_000, recent: int = 1000) -> None:
        if exact_cap < 1 or recent < 1:
            raise ValueError(f"exact_cap and recent must be >= 1, got {exact_cap}, {recent}")
        self._exact = np.empty(exact_cap, np.float64)
        self._hist = np.zeros(len(_EDGES_MS) + 1, np.int64)  # [0]: below 1 µs, [-1]: above
        self._recent: deque[float] = deque(maxlen=recent)
        self.count = 0
        self.max_ms = 0.0

    def add(self, ms: float) -> None:
        if self.count < len(self._exact):
            self._exact[self.count] = ms
        self._hist[bisect.bisect_right(_EDGES_LIST, ms)] += 1
        self._recent.append(ms)
        self.count += 1
        if ms > self.max_ms or self.count == 1:
            self.max_ms = ms

    def reset(self) -> None:
        """Forget everything (a benchmark leaving its warm-up out)."""
        self._hist[:] = 0
        self._recent.clear()
        self.count = 0
        self.max_ms = 0.0

    @property
    def exact(self) -> bool:
        """Every value is still kept exactly."""
        return self.count <= len(self._exact)

    def values(self) -> np.ndarray:
        """The values added since the start or :meth:`reset` (only while :attr:`exact`)."""
        if not self.exact:
            raise ValueError(f"{self.count} values exceed exact_cap {len(self._exact)}; use "
                             "percentiles()")
        return self._exact[:self.count].copy()

    def recent(self) -> list[float]:
        return list(self._recent)

    def percentiles(self) -> dict[str, float]:
        """``{"p50", "p90", "p99", "max"}`` ms rounded to µs; ``{}`` when empty."""
        if not self.count:
            return {}
        if self.exact:
            q = [float(v) for v in np.percentile(self._exact[:self.count], QUANTILES)]
        else:
            cum = np.cumsum(self._hist)
            q = []
            for p in QUANTILES:
                k = int(np.searchsorted(cum, p / 100 * self.count, side="left"))
                lo = _EDGES_MS[k - 1] if k >= 1 else 0.0
                hi = _EDGES_MS[k] if k < len(_EDGES_MS) else self.max_ms
                q.append(min(float(np.sqrt(lo * hi)) if lo > 0 else hi, self.max_ms))
        return {f"p{p}": round(v, 3) for p, v in zip(QUANTILES, q, strict=True)} | {
            "max": round(float(self.max_ms), 3)}
