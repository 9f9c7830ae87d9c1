"""Corner events (seed 002 IV-C): eFAST or Arc* on the events the APM keeps.

``make_detector(cfg, sensor)`` builds the one ``cfg.method`` selects. Both keep one surface
of active events per polarity and return, from ``process(batch)``, the batch of the events
that are corners (``mask(batch)`` gives the bool mask instead).
"""

from __future__ import annotations

from payload.config.schema import CornerConfig, CornerMethod
from payload.corners.arc import ArcStarDetector
from payload.corners.base import CornerDetector
from payload.corners.fast import EFastDetector
from payload.events import Sensor

__all__ = ["ArcStarDetector", "CornerDetector", "EFastDetector", "make_detector"]


def make_detector(cfg: CornerConfig, sensor: Sensor) -> CornerDetector:
    """The detector ``cfg.method`` names, built for ``sensor``."""
    if cfg.method is CornerMethod.ARC_STAR:
        return ArcStarDetector(sensor, cfg.refractory_us, cfg.accept_majority_arcs)
    return EFastDetector(sensor)
