"""The noise-filter stage: drops isolated events before the APM (``noise_filter`` config)."""

from __future__ import annotations

import numpy as np

from payload._buffers import GrowBuffer
from payload.config.schema import NoiseFilterConfig
from payload.events import EventBatch, Sensor
from payload.noisefilter import _kernels
from payload.stage import StageStats

_NEVER_US = -(2**62)


class BackgroundActivityFilter:
    """Background-activity filter: an event survives when a neighbour fired shortly before.

    :param cfg: the ``noise_filter`` section.
    :param sensor: geometry; one int64 timestamp per pixel (+ a 1 px border).

    Shot noise is independent per pixel: at rate ``r`` Hz/px an event has a neighbour within
    ``T`` in the 3x3 with probability ``1 - exp(-8 r T)`` (night, 3.5 Hz/px, 5 ms: 0.13),
    whereas a moving edge fires its neighbours within a few ms. ``process(batch)`` returns
    the kept events; drops are counted as ``stats.dropped["ba_isolated"]`` (events off the
    sensor as ``ba_off_sensor``).
    """

    name = "noise_filter"

    def __init__(self, cfg: NoiseFilterConfig, sensor: Sensor) -> None:
        self.cfg = cfg
        self.sensor = sensor
        self.stats = StageStats(self.name)
        self._last_t = np.full((sensor.height_px + 2, sensor.width_px + 2), _NEVER_US, np.int64)
        self._keep = GrowBuffer(np.bool_)

    def mask(self, batch: EventBatch) -> np.ndarray:
        """Update the timestamp map with ``batch``; bool keep mask per event."""
        return self._mask(batch)[0]

    def _mask(self, batch: EventBatch) -> tuple[np.ndarray, int]:
        """The keep mask and the number of events off the sensor (not kept, not stamped)."""
        ev = batch.events
        n = len(ev)
        if not self.cfg.enabled:
            return np.ones(n, dtype=np.bool_), 0
        keep = self._keep.take(n)
        n_off = 0
        if n:
            _, n_off = _kernels.ba_filter(ev["t"], ev["x"], ev["y"], self._last_t,
                                          self.cfg.window_us, self.cfg.min_support, keep)
        return keep, n_off

    def process(self, batch: EventBatch) -> EventBatch:
        if not self.cfg.enabled:
            self.stats.add(len(batch), len(batch), 0)
            return batch
        with self.stats.timed() as io:
            keep, n_off = self._mask(batch)
            out = batch.with_events(np.compress(keep, batch.events))
            io[:] = [len(batch), len(out)]
        self.stats.drop("ba_isolated", len(batch) - len(out) - n_off)
        self.stats.drop("ba_off_sensor", n_off)
        if len(batch):
            self.stats.gauges["noise_keep_fraction"] = len(out) / len(batch)
        return out
