"""Closed-loop event packaging (paper IV-A).

The span of stream time in each package is made equal to the time the pipeline needed for
the last packages: when processing takes 8 ms, the next package holds 8 ms of events, so the
pipeline is neither starved (responsiveness) nor flooded (overflow). The span is the mean
busy time of the last ``history`` packages times ``headroom``, clamped to
``[min_span_us, max_span_us]``; a package also closes at ``max_events``. With the paper's
span = busy time the loop runs at 100 % load by construction: any fixed per-package cost is
never amortised and every hiccup (a sink taking the GIL) turns into lag. With ``headroom`` h
the loop aims at a load of 1/h: for a cost ``busy = F + c R span`` (F fixed per package, c
per event, R the event rate) the span settles at ``h F / (1 - h c R)``, and a pause of D ms
(the machine descheduling the process) is worked off in ``D L / (1 - L)``. The default 3
(33 %) amortises the ~1.5 ms fixed cost over ~8 ms packages at 2 Mev/s and works a pause
off in D/2 (at 1.25, 80 %, it took 4 D and rate control discarded where the CPU would have
sufficed); where the per-event work alone passes 1/h the span goes to ``max_span_us`` and
rate control's ``target_load`` guards the overload. ``mode = fixed`` uses ``fixed_span_us``
instead, for runs that must not depend on the machine's speed (tests, scoring campaigns).

Packages are built from the source's slices (``source.slice_span_us``), which are never
split: the slices set the granularity of the package span.
"""

from __future__ import annotations

from collections import deque

from payload.config.schema import PackagingConfig, PackagingMode
from payload.events import EventBatch, Sensor, concat_events
from payload.stage import StageStats


class Packager:
    name = "packaging"

    def __init__(self, cfg: PackagingConfig, sensor: Sensor) -> None:
        self.cfg = cfg
        self.sensor = sensor
        self.stats = StageStats(self.name)
        self._parts: list[EventBatch] = []
        self._n = 0
        self._busy_us: deque[float] = deque(maxlen=cfg.history)

    @property
    def target_span_us(self) -> int:
        if self.cfg.mode is PackagingMode.FIXED:
            return self.cfg.fixed_span_us
        if not self._busy_us:
            return self.cfg.min_span_us
        mean = sum(self._busy_us) / len(self._busy_us) * self.cfg.headroom
        return int(min(max(mean, self.cfg.min_span_us), self.cfg.max_span_us))

    def feedback(self, busy_ns: int) -> None:
        """Report the wall time the pipeline spent on the last package."""
        self._busy_us.append(busy_ns / 1e3)

    def _emit(self) -> EventBatch:
        parts = self._parts
        if len(parts) == 1:
            pkg = parts[0]
        else:
            pkg = EventBatch(
                concat_events([p.events for p in parts]), self.sensor,
                parts[0].t_begin_us, parts[-1].t_end_us,
                tuple(r for p in parts for r in p.truth),
                tuple(r for p in parts for r in p.telemetry),
            )
        self._parts = []
        self._n = 0
        self.stats.gauges["span_us"] = pkg.span_us
        self.stats.gauges["target_span_us"] = self.target_span_us
        return pkg

    def process(self, batch: EventBatch) -> list[EventBatch]:
        """Add one slice; return the packages it completed (zero or one)."""
        with self.stats.timed() as io:
            self._parts.append(batch)
            self._n += len(batch)
            span = batch.t_end_us - self._parts[0].t_begin_us
            out = []
            if span >= self.target_span_us or self._n >= self.cfg.max_events:
                out.append(self._emit())
            io[:] = [len(batch), sum(len(p) for p in out)]
        return out

    def flush(self) -> list[EventBatch]:
        """The last, partial package at the end of the stream."""
        return [self._emit()] if self._parts else []
