"""The rule table: where the primary track sits in the image.

After the seed's gaze table (a short offset vector means "straight", a long one a direction
by its angle): the track centre's offset from the image centre, each axis normalised by half
the image size, is ``CENTRED`` inside ``dead_band`` (no command: the target is well in view,
and chasing every pixel of drift would steer on detection jitter), else the direction of its
dominant axis. The guidance sends a command only outside the dead band; the zone also says in
the status which way the target drifts.
"""

from __future__ import annotations

import math
from enum import Enum


class Zone(str, Enum):
    CENTRED = "centred"
    LEFT = "left"
    RIGHT = "right"
    UP = "up"  # towards the image top
    DOWN = "down"


def image_zone(x_px: float, y_px: float, width_px: int, height_px: int,
               dead_band: float) -> tuple[Zone, float]:
    """Zone of the point ``(x_px, y_px)`` and its normalised distance from the image centre
    (0 at the centre, 1 at the middle of an edge, ~1.41 in a corner).

    :raises ValueError: for a non-positive image size or a dead band outside [0, 1].
    """
    if width_px <= 0 or height_px <= 0:
        raise ValueError(f"image size must be > 0, got {width_px} x {height_px}")
    if not 0.0 <= dead_band <= 1.0:
        raise ValueError(f"dead_band must be in [0, 1], got {dead_band}")
    dx = (x_px - width_px / 2.0) / (width_px / 2.0)
    dy = (y_px - height_px / 2.0) / (height_px / 2.0)
    r = math.hypot(dx, dy)
    if r < dead_band:
        return Zone.CENTRED, r
    if abs(dx) >= abs(dy):
        return (Zone.RIGHT if dx > 0 else Zone.LEFT), r
    return (Zone.DOWN if dy > 0 else Zone.UP), r
