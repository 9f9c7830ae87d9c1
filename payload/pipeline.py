"""The data flow, top to bottom: one package in, its results out.

``build_pipeline`` constructs every stage from its config section and the sensor size;
``Pipeline.process`` runs them in flow order on one package. Sources, pacing and sinks
(recorder, publishers) are wired around it by ``payload.runner``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from payload.config.schema import PayloadConfig
from payload.events import EventBatch, Sensor
from payload.rate import RateMeter
from payload.stage import StageStats


@dataclass
class PackageResult:
    """What one package produced, for the sinks."""

    batch: EventBatch
    rate_hz: float
    messages: list[tuple[str, str, int, Any]] = field(default_factory=list)
    """``(topic, schema_name, t_us, json_obj)`` records for the log and publishers."""


@dataclass
class Pipeline:
    rate: RateMeter

    def stages(self) -> list[Any]:
        return [self.rate]

    def process(self, batch: EventBatch) -> PackageResult:
        rate_hz = self.rate.process(batch)
        return PackageResult(batch=batch, rate_hz=rate_hz)

    def stats(self) -> list[StageStats]:
        return [s.stats for s in self.stages()]


def build_pipeline(cfg: PayloadConfig, sensor: Sensor) -> Pipeline:
    return Pipeline(rate=RateMeter(cfg.rate, sensor))
