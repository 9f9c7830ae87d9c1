"""Event rate over a sliding window of stream time (the paper's *event rate computation*)."""

from __future__ import annotations

from collections import deque

from payload.config.schema import RateConfig
from payload.events import EventBatch, Sensor
from payload.stage import StageStats


class RateMeter:
    """Events/s over the last ``cfg.window_us`` of stream time.

    Per-batch counts are kept in a deque, so the cost is per batch, not per event. A batch
    only partly inside the window counts pro rata to its overlap (batches are short).
    """

    name = "rate_meter"

    def __init__(self, cfg: RateConfig, sensor: Sensor) -> None:
        self.cfg = cfg
        self.sensor = sensor
        self.stats = StageStats(self.name)
        self._hist: deque[tuple[int, int, int]] = deque()  # (t_begin, t_end, n)
        self._sum = 0
        self.rate_hz = 0.0
        self.peak_hz = 0.0

    def process(self, batch: EventBatch) -> float:
        with self.stats.timed() as io:
            n = len(batch)
            io[:] = [n, n]
            self._hist.append((batch.t_begin_us, batch.t_end_us, n))
            self._sum += n
            lo = batch.t_end_us - self.cfg.window_us
            while self._hist and self._hist[0][1] <= lo:
                self._sum -= self._hist.popleft()[2]
            if not self._hist:
                self.rate_hz = 0.0
            else:
                b0, e0, n0 = self._hist[0]
                partial = n0 * (e0 - max(b0, lo)) / (e0 - b0) if e0 > b0 and b0 < lo else n0
                total = self._sum - n0 + partial
                span = batch.t_end_us - max(lo, self._hist[0][0])
                self.rate_hz = total * 1e6 / span if span > 0 else 0.0
            self.peak_hz = max(self.peak_hz, self.rate_hz)
            self.stats.gauges["rate_hz"] = round(self.rate_hz, 1)
            self.stats.gauges["peak_hz"] = round(self.peak_hz, 1)
        return self.rate_hz
