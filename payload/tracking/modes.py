"""Detect mode and track mode (seed 000, issue 5 item 3).

The pipeline calls :meth:`ModeSelector.process` between the APM filter and the corners with
the APM-kept events of the package and the tracks the tracking stage returned for the
*previous* package (after the tracking checker: a failed track is already coasting).

- **Track mode**: at least one track is ``CONFIRMED`` (it passed its last check). Only the
  events inside the union of the live tracks' regions go on to the expensive stages. A
  track's region is its box swept along its velocity from the track's time to the package
  end (so a moving target stays inside) and dilated by ``roi_margin_px``, clipped to the
  sensor. Tentative and coasting tracks get a region too (configurable): a target found at a
  full pass must keep being seen to collect the hits that confirm it, and a briefly hidden
  target must be seen again to recover its id.
- **Full pass**: in track mode, the first package that starts ``detect_period_us`` or more
  after the last full-pass start, and every package that starts less than
  ``detect_span_us`` after it, runs on everything, to find new intruders (a newcomer needs a
  few packages of corners and corner tracks before the gate reports it).
- **Detect mode**: no healthy track, so every package runs on the full sensor.

Counters: ``stats.dropped["outside_roi"]`` (events skipped), gauges ``mode`` (0 detect,
1 track), ``full_pass`` (1 when the package ran on the full sensor), ``mode_switches``,
``full_passes`` (pass starts, detect-mode packages included), ``roi_fraction`` (share of the sensor area in the regions, union upper
bound: overlaps count twice).
"""

from __future__ import annotations

from collections.abc import Sequence
from enum import IntEnum

import numpy as np

from payload.config.schema import ModeConfig
from payload.events import EventBatch, Sensor
from payload.stage import StageStats
from payload.track import Track, TrackStatus
from payload.tracking import _kernels as K


class Mode(IntEnum):
    DETECT = 0
    TRACK = 1


class ModeSelector:
    """Keeps only the salient events near the live tracks while some track is healthy.

    :param cfg: the ``modes`` config section.
    :param sensor: sensor geometry (regions are clipped to it).
    """

    name = "modes"

    def __init__(self, cfg: ModeConfig, sensor: Sensor) -> None:
        if not isinstance(cfg, ModeConfig):
            raise TypeError(f"cfg must be a ModeConfig, got {type(cfg).__name__}")
        if not isinstance(sensor, Sensor):
            raise TypeError(f"sensor must be a Sensor, got {type(sensor).__name__}")
        self.cfg = cfg
        self.sensor = sensor
        self.stats = StageStats(self.name)
        self.mode = Mode.DETECT
        self._last_full_us: int | None = None
        self._keep = np.zeros(0, dtype=np.bool_)  # grown to the largest package, reused
        self._switches = 0
        self._full_passes = 0
        statuses = [TrackStatus.CONFIRMED]
        if cfg.include_tentative:
            statuses.append(TrackStatus.TENTATIVE)
        if cfg.include_coasting:
            statuses.append(TrackStatus.COASTING)
        self._roi_statuses = frozenset(statuses)

    def process(self, salient: EventBatch, tracks: Sequence[Track]) -> EventBatch:
        """The events of ``salient`` the expensive stages should see (all of them or the ROIs).

        :param salient: the APM-kept events of this package.
        :param tracks: the tracking stage's tracks from the previous package (state at its end).
        """
        with self.stats.timed() as io:
            out = self._select(salient, tracks)
            io[:] = [len(salient), len(out)]
        return out

    def regions(self, tracks: Sequence[Track], t_end_us: int) -> np.ndarray:
        """``(k, 4)`` float64 ROI boxes ``(x0, y0, x1, y1)`` px of ``tracks`` up to ``t_end_us``."""
        m = self.cfg.roi_margin_px
        w, h = float(self.sensor.width_px), float(self.sensor.height_px)
        rows = []
        # plain floats: a handful of tracks, where numpy's per-call overhead would dominate
        for t in tracks:
            if t.status not in self._roi_statuses:
                continue
            dt_s = max(t_end_us - t.t_us, 0) * 1e-6
            dx, dy = t.state[2] * dt_s, t.state[3] * dt_s
            x0, y0, x1, y1 = t.region_px  # where its events fall (the bounds' size)
            rows.append((min(max(x0 + min(dx, 0.0) - m, 0.0), w),
                         min(max(y0 + min(dy, 0.0) - m, 0.0), h),
                         min(max(x1 + max(dx, 0.0) + m, 0.0), w),
                         min(max(y1 + max(dy, 0.0) + m, 0.0), h)))
        return np.array(rows, dtype=np.float64).reshape(-1, 4)

    def _select(self, salient: EventBatch, tracks: Sequence[Track]) -> EventBatch:
        cfg = self.cfg
        healthy = cfg.enabled and any(t.status is TrackStatus.CONFIRMED for t in tracks)
        mode = Mode.TRACK if healthy else Mode.DETECT
        if mode is not self.mode:
            self._switches += 1
            self.mode = mode
        t_us = salient.t_begin_us
        since_us = None if self._last_full_us is None else t_us - self._last_full_us
        due = since_us is None or since_us >= cfg.detect_period_us
        # a pass spans detect_span_us: corners and clusters of a newcomer need a few packages
        in_pass = since_us is not None and since_us < cfg.detect_span_us
        full = mode is Mode.DETECT or due or in_pass
        g = self.stats.gauges
        g["mode"] = float(mode)
        g["full_pass"] = float(full)
        g["mode_switches"] = float(self._switches)
        if full:
            if mode is Mode.DETECT or due:
                self._last_full_us = t_us
                self._full_passes += 1
                g["full_passes"] = float(self._full_passes)
            g["roi_fraction"] = 1.0
            return salient
        boxes = self.regions(tracks, salient.t_end_us)
        area = float(np.sum((boxes[:, 2] - boxes[:, 0]) * (boxes[:, 3] - boxes[:, 1])))
        g["roi_fraction"] = min(area / (self.sensor.width_px * self.sensor.height_px), 1.0)
        ev = salient.events
        n = len(ev)
        if self._keep.shape[0] < n:
            self._keep = np.zeros(max(n, 2 * self._keep.shape[0]), dtype=np.bool_)
        keep = self._keep[:n]
        n_in = K.mask_in_boxes(np.ascontiguousarray(ev["x"]), np.ascontiguousarray(ev["y"]),
                               boxes, keep)
        self.stats.drop("outside_roi", n - n_in)
        return salient.with_events(ev[keep])
