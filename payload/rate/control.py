"""Event rate control: random discard whose fraction adapts so processing keeps up.

The paper (IV-A) discards events at random when the hardware cannot process them all, and
its baseline work showed up to 20 % can go without hurting accuracy. Here the controller
estimates, from the pipeline's measured cost per kept event and the incoming event rate,
which fraction of events it can afford within ``target_load`` of real time:

    load(keep) = cost_ns_per_event * rate_hz * speed * keep * 1e-9   (CPU s per wall s)
    keep       = min(1, (target_load - own_load) / load(1))

with ``own_load`` the controller's own cost on every incoming event (it draws and selects
before anything is discarded), measured like the pipeline's;

smoothed over packages (``smoothing``) so one slow package does not make it flap. It acts
only when the stream has a deadline (live camera or paced replay): an offline run as fast as
possible has all the time it needs and discards nothing. Every discarded event is counted
(``stats.dropped["rate_control"]``); a discard above ``max_discard`` is clamped there and
reported as ``degraded``.
"""

from __future__ import annotations

import time

import numpy as np

from payload.config.schema import RateConfig
from payload.events import EventBatch, Sensor
from payload.stage import StageStats


class RateController:
    name = "rate_control"

    def __init__(self, cfg: RateConfig, sensor: Sensor, realtime: bool,
                 speed: float = 1.0) -> None:
        """``speed``: stream seconds delivered per wall second (``pacing = factor``); a
        replay at 3x leaves a third of the CPU time per stream second."""
        if not speed > 0:
            raise ValueError(f"speed must be > 0, got {speed}")
        self.cfg = cfg
        self.sensor = sensor
        self.realtime = realtime
        self.speed = speed
        self.stats = StageStats(self.name)
        self._rng = np.random.default_rng(cfg.discard_seed)
        self.discard = 0.0
        self._cost_ns = 0.0  # EMA of pipeline ns per kept event
        # EMA of this stage's own ns per *incoming* event: spent on every event, whatever
        # the discard, so it is taken off the budget first (at a 3x replay it is not small).
        self._own_ns = 0.0
        self.degraded = False

    def feedback(self, n_kept: int, busy_ns: int, span_us: int, n_in: int) -> None:
        """Report one processed package: events the pipeline got, CPU time it used, the
        stream time the package covered and the events that arrived in that time."""
        if not self.realtime or span_us <= 0:
            return
        if n_kept > 0:
            cost = busy_ns / n_kept
            a = self.cfg.smoothing
            self._cost_ns = cost if self._cost_ns == 0.0 else (1 - a) * self._cost_ns + a * cost
        rate_hz = n_in * 1e6 / span_us
        # Fixed per-package costs do not shrink with discard; treat them as per-event cost:
        # conservative, the controller then discards a little more than strictly needed.
        load_full = self._cost_ns * rate_hz * 1e-9 * self.speed
        budget = max(self.cfg.target_load - self._own_ns * rate_hz * 1e-9 * self.speed, 0.0)
        keep = 1.0 if load_full <= budget else budget / load_full
        wanted = 1.0 - keep
        a = self.cfg.smoothing
        # React fast to overload, relax slowly: a late package costs more than a lost event.
        self.discard = wanted if wanted > self.discard else (1 - a) * self.discard + a * wanted
        self.degraded = self.discard > self.cfg.max_discard
        self.discard = min(self.discard, self.cfg.max_discard)
        if self.discard < 1e-3:
            self.discard = 0.0

    def process(self, batch: EventBatch) -> EventBatch:
        with self.stats.timed() as io:
            n = len(batch)
            if self.discard <= 0.0 or n == 0:
                out = batch
            else:
                t0 = time.perf_counter_ns()
                keep = self._rng.random(n) >= self.discard
                # np.compress: 3x faster than a boolean index on the 16-byte records
                out = batch.with_events(np.compress(keep, batch.events))
                own = (time.perf_counter_ns() - t0) / n
                a = self.cfg.smoothing
                self._own_ns = own if self._own_ns == 0.0 else (1 - a) * self._own_ns + a * own
                self.stats.drop("rate_control", n - len(out))
            io[:] = [n, len(out)]
            self.stats.gauges["discard_fraction"] = round(self.discard, 4)
            self.stats.gauges["cost_ns_per_event"] = round(self._cost_ns, 1)
            self.stats.gauges["degraded"] = float(self.degraded)
        return out
