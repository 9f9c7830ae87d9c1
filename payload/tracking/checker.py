"""Tracking checker (seed 000): does each confirmed track still have event support?

Every package, the events the APM kept are counted inside each confirmed track's box dilated
by ``margin_px`` (clipped to the sensor). Each track learns its own event density (events per
px^2 per s) during ``warmup_us`` after it is first seen confirmed, then keeps an EMA of it.
Packages are accumulated until ``min_expected_events`` are expected (a short package of a
small target expects ~1 event: its absence says nothing); then the window is judged:

    healthy  <=>  observed >= min_ratio * expected

A failed check is reported (the pipeline calls ``MultiTargetTracker.coast(id)``), the track's
learnt density is forgotten, and it re-learns when it is confirmed again.
:meth:`TrackingChecker.healthy_tracks` is the detect-mode fallback signal: empty means no
track can be trusted and the full-sensor detection pass must run.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from payload.config.schema import TrackCheckConfig
from payload.events import EventBatch, Sensor
from payload.stage import StageStats
from payload.track import Track, TrackStatus
from payload.tracking import _kernels as K


@dataclass
class _Support:
    """Per-track memory of the checker."""

    since_us: int  # first seen confirmed (start of warm-up)
    density: float = -1.0  # learnt events/px^2/s; < 0 while warming up
    count: int = 0  # events in the current window (or warm-up)
    exposure: float = 0.0  # px^2 * s of the current window
    expected: float = 0.0  # events expected in the current window


@dataclass(frozen=True, slots=True)
class CheckReport:
    """Verdict of one package: ids that passed (or are still learning) and ids that failed."""

    healthy: tuple[int, ...]
    failed: tuple[int, ...]


class TrackingChecker:
    """Validates confirmed tracks against the event support in their predicted region.

    :param cfg: the ``track_check`` config section.
    :param sensor: sensor geometry (boxes are clipped to it).
    """

    name = "track_check"

    def __init__(self, cfg: TrackCheckConfig, sensor: Sensor) -> None:
        if not isinstance(cfg, TrackCheckConfig):
            raise TypeError(f"cfg must be a TrackCheckConfig, got {type(cfg).__name__}")
        if not isinstance(sensor, Sensor):
            raise TypeError(f"sensor must be a Sensor, got {type(sensor).__name__}")
        self.cfg = cfg
        self.sensor = sensor
        self.stats = StageStats(self.name)
        self._support: dict[int, _Support] = {}
        self._healthy: tuple[int, ...] = ()

    def healthy_tracks(self) -> tuple[int, ...]:
        """Ids of the confirmed tracks that passed (or were still learning) at the last check."""
        return self._healthy

    def process(self, batch: EventBatch, tracks: list[Track]) -> CheckReport:
        """Check ``tracks`` (their state at the package end) against ``batch.events``."""
        with self.stats.timed() as io:
            report = self._check(batch, tracks)
            io[0] = len(batch.events)
            io[1] = int(self.stats.gauges.get("events_in_boxes", 0))
        self._healthy = report.healthy
        return report

    def _check(self, batch: EventBatch, tracks: list[Track]) -> CheckReport:
        cfg = self.cfg
        live = [t for t in tracks if t.status is TrackStatus.CONFIRMED]
        ids = {t.track_id for t in live}
        for tid in [i for i in self._support if i not in ids]:
            del self._support[tid]  # coasting, deleted or gone: re-learn when confirmed again
        if not cfg.enabled:
            return CheckReport(tuple(sorted(ids)), ())
        boxes = self._boxes(live)
        counts = np.zeros(len(live), dtype=np.int64)
        ev = batch.events
        if len(live) and len(ev):
            x = np.ascontiguousarray(ev["x"])
            y = np.ascontiguousarray(ev["y"])
            self.stats.gauges["events_in_boxes"] = float(K.count_in_boxes(x, y, boxes, counts))
        else:
            self.stats.gauges["events_in_boxes"] = 0.0
        span_s = max(batch.t_end_us - batch.t_begin_us, 1) * 1e-6
        healthy: list[int] = []
        failed: list[int] = []
        for k, tr in enumerate(live):
            area = float((boxes[k, 2] - boxes[k, 0]) * (boxes[k, 3] - boxes[k, 1]))
            sup = self._support.setdefault(tr.track_id, _Support(since_us=batch.t_begin_us))
            ok = self._judge(sup, int(counts[k]), area * span_s, batch.t_end_us)
            (healthy if ok else failed).append(tr.track_id)
        for tid in failed:
            del self._support[tid]
        self.stats.drop("failed_checks", len(failed))
        self.stats.gauges["healthy"] = float(len(healthy))
        return CheckReport(tuple(healthy), tuple(failed))

    def _judge(self, sup: _Support, count: int, exposure: float, t_end_us: int) -> bool:
        cfg = self.cfg
        sup.count += count
        sup.exposure += exposure
        if sup.density < 0.0:  # warming up: learn the track's own density
            if t_end_us - sup.since_us < cfg.warmup_us:
                return True
            if sup.count == 0 or sup.exposure <= 0.0:
                return False  # a whole warm-up without a single event: no support at all
            sup.density = sup.count / sup.exposure
            sup.count, sup.exposure = 0, 0.0
            return True
        sup.expected += sup.density * exposure
        if sup.expected < cfg.min_expected_events:
            return True  # not enough evidence yet either way
        ok = sup.count >= cfg.min_ratio * sup.expected
        if ok:
            observed = sup.count / sup.exposure
            sup.density += cfg.rate_alpha * (observed - sup.density)
        sup.count, sup.exposure, sup.expected = 0, 0.0, 0.0
        return ok

    def _boxes(self, tracks: list[Track]) -> np.ndarray:
        """Dilated boxes clipped to the sensor, ``(k, 4)`` float64 contiguous."""
        m = self.cfg.margin_px
        w, h = self.sensor.width_px, self.sensor.height_px
        rows = []
        # plain floats for a handful of tracks: min(max(v, lo), hi) is np.clip's value
        for t in tracks:
            x0, y0, x1, y1 = t.region_px  # where its events fall (the bounds' size)
            x0 = min(max(x0 - m, 0.0), w)
            y0 = min(max(y0 - m, 0.0), h)
            x1 = min(max(x1 + m, 0.0), w)
            y1 = min(max(y1 + m, 0.0), h)
            # a box pushed entirely off the sensor keeps zero area (and never expects events);
            # NaN propagates as np.maximum does
            rows.append((x0, y0, x1 if x1 >= x0 or x1 != x1 else x0,
                         y1 if y1 >= y0 or y1 != y1 else y0))
        return np.array(rows, dtype=np.float64).reshape(-1, 4)
