"""Arc* (Alzugaray & Chli, RA-L 2018): eFAST's circles with a greedy arc search."""

from __future__ import annotations

import numpy as np

from payload.corners import _kernels
from payload.corners.base import CIRCLE3, CIRCLE4, SAE_EMPTY_US, SaeDetector
from payload.errors import ConfigError
from payload.events import Sensor


class ArcStarDetector(SaeDetector):
    """Arc*: an event updates its polarity's SAE only if that pixel's last same-polarity
    event is older than ``refractory_us`` (50 ms, in µs) or the other polarity fired since;
    then the newest arc is grown greedily from the newest circle element. A corner has a
    newest arc of 3-6 of 16 and 4-8 of 20 elements (or, with ``accept_majority_arcs``, 10-13
    and 12-16: the same corner seen from its other side)."""

    def __init__(self, sensor: Sensor, refractory_us: int = 50_000,
                 accept_majority_arcs: bool = True) -> None:
        if refractory_us < 0:
            raise ConfigError("corners.refractory_us", f"must be >= 0, got {refractory_us}")
        super().__init__(sensor)
        self.refractory_us = refractory_us
        self.accept_majority_arcs = accept_majority_arcs
        self._latest = np.full_like(self._sae, SAE_EMPTY_US)

    def _run(self, t: np.ndarray, x: np.ndarray, y: np.ndarray, p: np.ndarray,
             out: np.ndarray) -> None:
        _kernels.arc_star(t, x, y, p, self._sae, self._latest, CIRCLE3, CIRCLE4,
                          self.refractory_us, self.accept_majority_arcs, out)
