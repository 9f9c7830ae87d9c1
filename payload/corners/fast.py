"""eFAST (Mueggler et al., BMVC 2017): the paper's corner detector."""

from __future__ import annotations

import numpy as np

from payload.corners import _kernels
from payload.corners.base import CIRCLE3, CIRCLE4, SaeDetector
from payload.events import Sensor


class EFastDetector(SaeDetector):
    """One SAE per polarity; an event is a corner when, on the radius-3 circle (16 px), a
    contiguous arc of 3-6 elements is newer than all the others, and on the radius-4 circle
    (20 px) an arc of 4-8 is. Events closer than 4 px to the border are never corners."""

    def __init__(self, sensor: Sensor) -> None:
        super().__init__(sensor)

    def _run(self, t: np.ndarray, x: np.ndarray, y: np.ndarray, p: np.ndarray,
             out: np.ndarray) -> None:
        _kernels.efast(t, x, y, p, self._sae, CIRCLE3, CIRCLE4, out)
