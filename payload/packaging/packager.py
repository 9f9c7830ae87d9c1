"""Closed-loop event packaging (paper IV-A).

The span of stream time in each package is made equal to the time the pipeline needed for
the last packages: when processing takes 8 ms, the next package holds 8 ms of events, so the
pipeline is neither starved (responsiveness) nor flooded (overflow). Busy times are wall
time and spans stream time: a replay at ``speed`` k delivers k ms of stream per wall ms, so
spans are the wall-time rule times k (a live camera: k = 1). The span is the mean
busy time of the last ``history`` packages times ``headroom``, clamped to
``[min_span_us, max_span_us]``; a package also closes at ``max_events``. With the paper's
span = busy time the loop runs at 100 % load by construction: any fixed per-package cost is
never amortised and every hiccup (a sink taking the GIL) turns into lag. With ``headroom`` h
the loop aims at a load of 1/h: for a cost ``busy = F + c R span`` (F fixed per package, c
per event, R the event rate) the span settles at ``h F / (1 - h c R)``, and a pause of D ms
(the machine descheduling the process) is worked off in ``D L / (1 - L)`` at load L.
``headroom`` = 1.25 gives the 80 % that rate control's ``target_load`` allows.

That alone leaves the loop at 80 % where the CPU would suffice many times over: at 2 Mev/s
the ~1.5 ms fixed Python cost of a package was most of its cost, packages were ~2-4 ms, a
100 ms pause took ~400 ms to work off and rate control discarded 8-16 % on a loaded machine.
A larger headroom cannot fix it, since its span also grows with the per-event load and
diverges to ``max_span_us`` where that load passes 1/h (33 ms packages, ~20 ms latency at
2 Mev/s on a contended core with h = 2.5). So ``fixed_share`` adds a floor: the packager fits
``cpu = F + slope n`` over its own packages (their sizes and the loop thread's CPU time
each took, exponentially weighted over ~``fit_packages``) and keeps every span at least ``F / fixed_share``: the
per-package overhead takes at most that share of real time, whatever the per-event load.
The fit needs sizes that vary (>= 10 % relative spread); a steady stream makes packages of
one size, and the fit then never held, so that the same stream settled at ~3 ms packages on
one run and ~8 ms on the next (1.56 s of the 12 Mev/s bench stream: 380-620 packages against
196, 28 against 34 Mev/s), as its first packages happened to vary or not. While the sizes do
not vary enough and no fit has held yet, the packager alternates its span by
``+- fit_dither`` (persistent excitation, as in any system identification): the fit holds
within ~``fit_packages`` packages, and the dithering stops for good (dithering on would keep
the spans varying about the floor and pull the concave fit's intercept down). The floor is
capped at ``fixed_floor_max_us``: the cost is not quite linear in the size (concave), so the
intercept fitted over bigger packages comes out bigger, and the floor could feed on itself
(fits of 3-4 ms on the loaded VM, 17-33 ms packages, instead of ~1-1.5 ms).

``mode = fixed`` uses ``fixed_span_us`` instead, for runs that must not depend on the
machine's speed (tests, scoring campaigns). Packages are built from the source's slices
(``source.slice_span_us``), which are never split: the slices set the granularity of the
package span.
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable

from payload.config.schema import PackagingConfig, PackagingMode
from payload.events import EventBatch, Sensor, concat_events
from payload.imu import concat_imu
from payload.stage import StageStats


class Packager:
    name = "packaging"

    def __init__(self, cfg: PackagingConfig, sensor: Sensor,
                 cpu_clock_ns: Callable[[], int] = time.thread_time_ns,
                 speed: float = 1.0) -> None:
        """``cpu_clock_ns``: CPU time of the calling (loop) thread in ns (a test hook).
        ``speed``: stream seconds delivered per wall second (1 for a live camera; a replay
        at ``pacing = factor``): busy times are wall time, spans stream time."""
        if not speed > 0:
            raise ValueError(f"speed must be > 0, got {speed}")
        self.cfg = cfg
        self.speed = speed
        self._cpu_ns = cpu_clock_ns
        self.sensor = sensor
        self.stats = StageStats(self.name)
        self._parts: list[EventBatch] = []
        self._n = 0
        self._busy_us: deque[float] = deque(maxlen=cfg.history)
        # (size, thread CPU ns at emission) of packages emitted, awaiting their feedback
        self._sent: deque[tuple[int, int]] = deque(maxlen=64)
        # Exponentially weighted sums of the cost fit cpu_us = fixed_us + slope * n: weight,
        # n, busy, n^2, n*busy (plain floats, once per package)
        self._sums = (0.0, 0.0, 0.0, 0.0, 0.0)
        self.fixed_us: float | None = None  # fitted fixed cost per package (µs), if known
        self._sizes_vary = False  # the fit's package sizes spread by >= 10 %
        self._dither_up = False  # the sign of the next package's span dither

    @property
    def target_span_us(self) -> int:
        if self.cfg.mode is PackagingMode.FIXED:
            return self.cfg.fixed_span_us
        if not self._busy_us:
            return self.cfg.min_span_us
        span = sum(self._busy_us) / len(self._busy_us) * self.cfg.headroom
        if self.fixed_us is not None and self.cfg.fixed_share > 0:
            span = max(span, min(self.fixed_us / self.cfg.fixed_share,
                                 self.cfg.fixed_floor_max_us))
        # Wall µs -> stream µs. A replay at k x real time delivers k µs of stream per wall µs:
        # spans equal to the busy time then held 1/k of the events the pipeline could take
        # and never caught up (3x overload bench: spans pinned at 8 ms while each took 4.8 ms
        # of the 4 ms of wall time they covered; latency grew without bound).
        span *= self.speed
        span = min(max(span, self.cfg.min_span_us), self.cfg.max_span_us)
        if (self.cfg.fixed_share > 0 and self.fixed_us is None and not self._sizes_vary
                and self._sums[0] >= 3.0):
            # excite the fit (one size cannot separate fixed from per-event cost); after
            # the clamp, so that a span held at a bound varies too
            d = self.cfg.fit_dither
            span = min(max(span * (1.0 + (d if self._dither_up else -d)),
                           self.cfg.min_span_us), self.cfg.max_span_us)
        return int(span)

    def feedback(self, busy_ns: int) -> None:
        """Report the wall time the pipeline spent on the last package (packages are
        reported in the order they were emitted; a report with no package emitted before it
        only feeds the headroom rule)."""
        self._busy_us.append(busy_ns / 1e3)
        if self._sent:
            # The fit takes the loop thread's CPU time from emission to this report, not the
            # wall time: run-queue waits and machine pauses (tens of ms, unrelated to the
            # package's size) made the wall-time intercept swing to 10+ ms.
            n, cpu0_ns = self._sent.popleft()
            self._fit(n, (self._cpu_ns() - cpu0_ns) / 1e3)

    def _fit(self, n: int, cpu_us: float) -> None:
        """Update ``cpu = fixed + slope * n`` with one package (CPU µs, ``n`` events). The fit needs package sizes
        that vary (>= 10 % relative spread) and a positive slope and intercept; otherwise
        ``fixed_us`` keeps its last value (None until the first good fit)."""
        decay = 1.0 - 1.0 / self.cfg.fit_packages
        x, y = float(n), cpu_us
        w, sn, sy, snn, sny = (v * decay + a for v, a in
                               zip(self._sums, (1.0, x, y, x * x, x * y), strict=True))
        self._sums = (w, sn, sy, snn, sny)
        var_n = snn / w - (sn / w) ** 2
        self._sizes_vary = var_n > (0.1 * sn / w) ** 2
        if self._sizes_vary:
            slope = (sny / w - (sn / w) * (sy / w)) / var_n
            fixed = sy / w - slope * sn / w
            if slope > 0.0 and fixed >= 0.0:
                self.fixed_us = fixed
        self.stats.gauges["fixed_us"] = round(self.fixed_us or 0.0, 1)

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
                concat_imu([p.imu for p in parts]),
            )
        self._parts = []
        self._n = 0
        self._sent.append((len(pkg), self._cpu_ns()))
        self._dither_up = not self._dither_up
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
        # events taken in but in no package yet: events_in = events_out + pending_events in
        # every /stats record (the package being filled is no drop)
        self.stats.gauges["pending_events"] = self._n
        return out

    def flush(self) -> list[EventBatch]:
        """The last, partial package at the end of the stream."""
        if not self._parts:
            return []
        pkg = self._emit()
        # counted out like any package (not as a batch: no slice came in): uncounted, the
        # final record had the last package's events in the noise filter's events_in but
        # in neither the packager's events_out nor a drop
        self.stats.events_out += len(pkg)
        self.stats.gauges["pending_events"] = 0
        return [pkg]
