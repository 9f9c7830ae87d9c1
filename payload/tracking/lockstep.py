"""Tracks that move together are one object: lockstep test, union box, group snapshot.

The clusterer sees a 70-90 px car as one or two partial clusters (front and rear, 0.3-0.5 of
its width each); each part gets a track, and the two tracks move in lockstep 40-50 px apart.
Neither part's box reaches IoU 0.3 with the car's truth box, so the pair scores a miss and
two false positives, and when the front part leaves the image the rear part takes over the
car under another id.

Two live tracks are *in lockstep* when their boxes touch (gap <= ``max_gap_px``) and their
velocities agree absolutely (``|dv| <= max_dv_px_s``), relative to their speed
(``|dv| <= max_dv_fraction * mean speed``) and within the filters' own uncertainty
(``dv^T (Pv_a + Pv_b)^-1 dv <= gate``, chi-square(2)). The absolute bound is needed because
a young track's velocity covariance is large enough to pass any ``dv``: in the simulator,
tracks of two different targets passing at 2-10 px had ``|dv|`` >= 60 px/s with a
chi-square as low as 0.4, while the two parts of one car had ``|dv|`` 8-40 px/s at
100-150 px/s. The relative bound keeps two walkers passing each other apart at any speed
(opposite directions: ``|dv|`` is twice their speed) and never merges still clutter.

The tracker keeps both part tracks (each follows its own cluster, so one part can coast
while the other is seen) and reports them as one track: the older id, the union of the
members' boxes, the union's centre as position. Pure helpers here; the state lives in
``payload.tracking.tracker``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

from payload.track import Track, TrackStatus

F64 = npt.NDArray[np.float64]
Box = tuple[float, float, float, float]


def box_gap_px(a: Box, b: Box) -> float:
    """Chebyshev gap between two boxes (px): < 0 when they overlap on both axes."""
    return max(a[0] - b[2], b[0] - a[2], a[1] - b[3], b[1] - a[3])


def in_lockstep(xa: F64, Pa: F64, box_a: Box, xb: F64, Pb: F64, box_b: Box, *,
                max_gap_px: float, max_dv_px_s: float, max_dv_fraction: float,
                gate: float) -> bool:
    """Do two tracks (CV states ``x``, covariances ``P``, boxes px) move as one object?"""
    if box_gap_px(box_a, box_b) > max_gap_px:
        return False
    dvx = float(xa[2] - xb[2])
    dvy = float(xa[3] - xb[3])
    dv = math.hypot(dvx, dvy)
    mean_speed = 0.5 * (math.hypot(float(xa[2]), float(xa[3]))
                        + math.hypot(float(xb[2]), float(xb[3])))
    if dv > max_dv_px_s or dv > max_dv_fraction * mean_speed:
        return False
    # velocity blocks of the two covariances; closed-form 2x2 solve
    a = float(Pa[2, 2] + Pb[2, 2])
    b = float(Pa[2, 3] + Pb[2, 3])
    d = float(Pa[3, 3] + Pb[3, 3])
    det = a * d - b * b
    if not det > 0.0:
        return False
    d2 = (d * dvx * dvx - 2.0 * b * dvx * dvy + a * dvy * dvy) / det
    return d2 <= gate


def union_box(boxes: Sequence[Box]) -> Box:
    """Smallest box holding every box (px)."""
    return (min(b[0] for b in boxes), min(b[1] for b in boxes),
            max(b[2] for b in boxes), max(b[3] for b in boxes))


def group_snapshot(members: Sequence[Track]) -> Track:
    """One reported track from the snapshots of a lockstep group (all with the group's id).

    Box: union of the confirmed members' boxes, and of the coasting ones' too when no member
    is confirmed (a part that lost its cluster for a few packages is predicted along with the
    rest). Position: the union's centre. Velocity, covariance, score: of the member with the
    most hits (the best-estimated part). Hits: the most of any member; misses: the fewest;
    age: the oldest member's.
    """
    if len(members) == 1:
        return members[0]
    confirmed = [m for m in members if m.status is TrackStatus.CONFIRMED]
    status = TrackStatus.CONFIRMED if confirmed else TrackStatus.COASTING
    shown = confirmed or [m for m in members if m.status is TrackStatus.COASTING] or list(members)
    box = union_box([m.box_px for m in shown])
    best = max(members, key=lambda m: m.hits)
    cx, cy = (box[0] + box[2]) / 2, (box[1] + box[3]) / 2
    return Track(
        track_id=best.track_id, t_us=best.t_us,
        state=(cx, cy, best.state[2], best.state[3]), covariance=best.covariance,
        box_px=box, status=status, hits=best.hits, age_us=max(m.age_us for m in members),
        misses=min(m.misses for m in members), score=best.score)
