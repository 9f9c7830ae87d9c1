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
Boxes further apart than ``max_gap_px`` are still in lockstep when one follows the other
along their mean velocity by at most ``max_gap_along_px`` (:func:`motion_gaps_px`): a car
moving along its length fires at its leading and trailing edges, its roof in between makes
no events (sim: 16-55 px apart on 70-90 px cars); two walkers abreast are apart across the
motion and stay apart.

The tracker keeps both part tracks (each follows its own cluster, so one part can coast
while the other is seen) and reports them as one track: the older id, the union of the
members' boxes, the union's centre as position. :class:`LockstepGroups` keeps the pair
timers and re-labels the tracker's track states; the pure helpers below it do the geometry.

Only two *confirmed* tracks build up a lock: a coasting track's velocity is a frozen guess,
so a car's track coasting past a walker whose cluster had fused with the car's (night
patrol, sim) would otherwise merge with the walker's track and hand the walker the car's id.
A group member that is coasting still counts as in lockstep for the split test (it ends at
the coast timeout anyway).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from typing import Any, Protocol

import numpy as np
import numpy.typing as npt

from payload.track import Track, TrackStatus

F64 = npt.NDArray[np.float64]
Box = tuple[float, float, float, float]


def box_gap_px(a: Box, b: Box) -> float:
    """Chebyshev gap between two boxes (px): < 0 when they overlap on both axes."""
    return max(a[0] - b[2], b[0] - a[2], a[1] - b[3], b[1] - a[3])


def motion_gaps_px(a: Box, b: Box, vx: float, vy: float) -> tuple[float, float]:
    """Gaps (px) between two boxes projected on the motion direction ``(vx, vy)`` and on
    its normal: ``(along, across)``, each < 0 when the projections overlap. A box's
    projection on a unit vector ``n`` is its centre's ``c . n`` +- ``|w nx| / 2 + |h ny| / 2``."""
    speed = math.hypot(vx, vy)
    if not speed > 0.0:
        return math.inf, math.inf
    ux, uy = vx / speed, vy / speed

    def gap(nx: float, ny: float) -> float:
        ca = 0.5 * ((a[0] + a[2]) * nx + (a[1] + a[3]) * ny)
        cb = 0.5 * ((b[0] + b[2]) * nx + (b[1] + b[3]) * ny)
        ra = 0.5 * (abs((a[2] - a[0]) * nx) + abs((a[3] - a[1]) * ny))
        rb = 0.5 * (abs((b[2] - b[0]) * nx) + abs((b[3] - b[1]) * ny))
        return abs(ca - cb) - ra - rb

    return gap(ux, uy), gap(-uy, ux)


def in_lockstep(xa: F64, Pa: F64, box_a: Box, xb: F64, Pb: F64, box_b: Box, *,
                max_gap_px: float, max_dv_px_s: float, max_dv_fraction: float,
                gate: float, max_gap_along_px: float | None = None) -> bool:
    """Do two tracks (CV states ``x``, covariances ``P``, boxes px) move as one object?

    ``max_gap_along_px`` (default: ``max_gap_px``): boxes further apart than ``max_gap_px``
    still pass when one follows the other along their mean velocity (projections on its
    normal overlap or are within ``max_gap_px``) at most this far behind: the leading and
    trailing edges of a vehicle moving along its length (a uniform surface in between
    makes no events)."""
    if box_gap_px(box_a, box_b) > max_gap_px:
        if max_gap_along_px is None or max_gap_along_px <= max_gap_px:
            return False
        along, across = motion_gaps_px(box_a, box_b, 0.5 * float(xa[2] + xb[2]),
                                       0.5 * float(xa[3] + xb[3]))
        if along > max_gap_along_px or across > max_gap_px:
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
        misses=min(m.misses for m in members), score=best.score,
        extent_px=union_box([m.region_px for m in shown]))


class _Part(Protocol):
    """What :class:`LockstepGroups` needs of the tracker's per-track state."""

    uid: int
    track_id: int
    own_id: int
    born_us: int
    hits: int
    status: TrackStatus
    kf: Any
    apart_since_us: int | None

    def box_px(self) -> Box: ...

    def snapshot(self, status: TrackStatus | None = None) -> Track: ...


@dataclasses.dataclass
class LockstepGroups:
    """Pair timers and group labels (a group is the tracks sharing one ``track_id``).

    :param merge_after_us: lockstep this long merges two tracks (µs).
    :param grace_us: failed tests this long do not break a lock (µs).
    :param take_id: the tracker's id source, for a member split off under a fresh id.
    """

    merge_after_us: int
    grace_us: int
    max_gap_px: float
    max_dv_px_s: float
    max_dv_fraction: float
    gate: float
    take_id: Callable[[], int]
    max_gap_along_px: float | None = None  # see in_lockstep; None: max_gap_px
    confirmed_only: bool = True  # only two confirmed tracks build up a lock (ablation: False)
    merged: int = 0
    split: int = 0
    # (uid, uid) -> (in lockstep since, last package that passed the test), µs
    _since: dict[tuple[int, int], tuple[int, int]] = dataclasses.field(default_factory=dict)

    def update(self, t_us: int, parts: Sequence[_Part]) -> list[Track]:
        """Merge and split ``parts`` (every live track) at ``t_us``; returns the ``DELETED``
        reports of the ids merged away."""
        live = [p for p in parts if p.status is not TrackStatus.TENTATIVE]
        held: dict[tuple[int, int], tuple[int, int]] = {}
        linked: set[tuple[int, int]] = set()
        for i, a in enumerate(live):
            box_a = a.box_px()
            for b in live[i + 1:]:
                key = (a.uid, b.uid) if a.uid < b.uid else (b.uid, a.uid)
                ok = in_lockstep(a.kf.x, a.kf.P, box_a, b.kf.x, b.kf.P, b.box_px(),
                                 max_gap_px=self.max_gap_px, max_dv_px_s=self.max_dv_px_s,
                                 max_dv_fraction=self.max_dv_fraction, gate=self.gate,
                                 max_gap_along_px=self.max_gap_along_px)
                if ok:
                    linked.add(key)
                both = not self.confirmed_only or (a.status is TrackStatus.CONFIRMED
                                                   and b.status is TrackStatus.CONFIRMED)
                since, last_ok = self._since.get(key, (t_us, t_us))
                if ok and both:
                    held[key] = (since, t_us)
                elif key in self._since and t_us - last_ok <= self.grace_us:
                    held[key] = (since, last_ok)  # a noisy package does not break the lock
        self._since = held
        out = self._merge(t_us, parts, live, held)
        self._split_apart(t_us, parts, live, linked | set(held))
        return out

    def _merge(self, t_us: int, parts: Sequence[_Part], live: Sequence[_Part],
               held: dict[tuple[int, int], tuple[int, int]]) -> list[Track]:
        by_uid = {p.uid: p for p in live}
        out: list[Track] = []
        for (ua, ub), (since, _) in sorted(held.items(), key=lambda kv: kv[1]):
            a, b = by_uid[ua], by_uid[ub]
            if t_us - since < self.merge_after_us or a.track_id == b.track_id:
                continue
            # the id of the group followed longest: its first member's birth
            first = {tid: min(p.born_us for p in parts if p.track_id == tid)
                     for tid in (a.track_id, b.track_id)}
            keep_id, gone_id = sorted((a.track_id, b.track_id), key=lambda i: (first[i], i))
            gone = [p for p in parts if p.track_id == gone_id]
            out.append(dataclasses.replace(group_snapshot([p.snapshot() for p in gone]),
                                           status=TrackStatus.DELETED))
            for p in gone:
                p.track_id = keep_id
            self.merged += 1
        return out

    def _split_apart(self, t_us: int, parts: Sequence[_Part], live: Sequence[_Part],
                     linked: set[tuple[int, int]]) -> None:
        groups: dict[int, list[_Part]] = {}
        for p in live:
            groups.setdefault(p.track_id, []).append(p)
        for members in groups.values():
            if len(members) < 2:
                members[0].apart_since_us = None
                continue
            keep = max(members, key=lambda m: m.hits)  # the best-estimated part keeps the id
            for p in members:
                if any((min(p.uid, o.uid), max(p.uid, o.uid)) in linked
                       for o in members if o is not p):
                    p.apart_since_us = None
                    continue
                if p.apart_since_us is None:
                    p.apart_since_us = t_us
                if p is not keep and t_us - p.apart_since_us >= self.merge_after_us:
                    # back to its own id (reported deleted at the merge, as after a timeout
                    # and re-identification) unless another track holds it or it is the
                    # group's own id
                    taken = p.own_id == p.track_id or any(o.track_id == p.own_id for o in parts)
                    p.track_id = p.own_id = self.take_id() if taken else p.own_id
                    p.apart_since_us = None
                    self.split += 1
