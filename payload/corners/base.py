"""The corner-detector contract and the state every detector shares (SAE, circles, stats)."""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Protocol, runtime_checkable

import numpy as np

from payload._buffers import GrowBuffer
from payload.events import EventBatch, Sensor
from payload.stage import StageStats

# Bresenham circles of radius 3 (16 px) and 4 (20 px), clockwise from (0, +r), as (dx, dy):
# the order of both reference implementations.
CIRCLE3 = np.array([[0, 3], [1, 3], [2, 2], [3, 1], [3, 0], [3, -1], [2, -2], [1, -3],
                    [0, -3], [-1, -3], [-2, -2], [-3, -1], [-3, 0], [-3, 1], [-2, 2], [-1, 3]],
                   dtype=np.int32)
CIRCLE4 = np.array([[0, 4], [1, 4], [2, 3], [3, 2], [4, 1], [4, 0], [4, -1], [3, -2],
                    [2, -3], [1, -4], [0, -4], [-1, -4], [-2, -3], [-3, -2], [-4, -1], [-4, 0],
                    [-4, 1], [-3, 2], [-2, 3], [-1, 4]], dtype=np.int32)

# "Never fired": older than any stream time, with room for t + refractory without overflow.
SAE_EMPTY_US = np.int64(-(2**62))


@runtime_checkable
class CornerDetector(Protocol):
    """A corner stage: ``process(batch)`` returns the batch of the events that are corners.

    ``mask(batch)`` gives the same answer as a bool array over ``batch.events`` (the SAE is
    updated either way; call one of the two per batch, not both).
    """

    name: str
    stats: StageStats

    def mask(self, batch: EventBatch) -> np.ndarray: ...

    def process(self, batch: EventBatch) -> EventBatch: ...


class SaeDetector(ABC):
    """Base of the SAE detectors: owns the surfaces, the output buffer and the stage stats."""

    name = "corners"

    def __init__(self, sensor: Sensor) -> None:
        self.sensor = sensor
        self.stats = StageStats(self.name)
        self._sae = np.full((2, sensor.height_px, sensor.width_px), SAE_EMPTY_US, np.int64)
        self._out = GrowBuffer(np.bool_)

    @abstractmethod
    def _run(self, t: np.ndarray, x: np.ndarray, y: np.ndarray, p: np.ndarray,
             out: np.ndarray) -> None:
        ...

    def mask(self, batch: EventBatch) -> np.ndarray:
        ev = batch.events
        out = self._out.take(len(ev))
        if len(ev):
            self._run(np.ascontiguousarray(ev["t"]), np.ascontiguousarray(ev["x"]),
                      np.ascontiguousarray(ev["y"]), np.ascontiguousarray(ev["p"]), out)
        return out

    def process(self, batch: EventBatch) -> EventBatch:
        with self.stats.timed() as io:
            # np.compress: 3x faster than a boolean index on the 16-byte records
            out = batch.with_events(np.compress(self.mask(batch), batch.events))
            io[:] = [len(batch), len(out)]
        if len(batch):
            self.stats.gauges["corner_fraction"] = len(out) / len(batch)
        return out
