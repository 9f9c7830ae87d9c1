"""``MultiTargetTracker``: detections of one package in, the current tracks out.

Per call (one package): every live track's Kalman filter predicts to ``t_us``; detections are
associated in two rounds (matching cascade): confirmed and coasting tracks first, then
tentative tracks with the detections left, so a fresh tentative track never steals the
detection of an established one. Then the lifecycle runs:

- an unmatched detection outside every gate starts a tentative track; one inside some gate
  is a second detection of a tracked object (a split cluster) and is counted as a drop
  (``duplicate_detections``), never a new track;
- tentative -> confirmed once it has ``confirm_hits`` hits within its first
  ``confirm_window`` updates (otherwise deleted, ``tentative_expired``, as after
  ``coast_timeout_us`` unsupported) *and* its filtered
  centre has moved ``confirm_min_displacement_px`` from its birth centroid: a track with the
  hits but without the motion stays tentative (not reported) until ``confirm_max_age_us``
  after birth (then ``no_motion``) or until unsupported for ``coast_after_us``
  (``tentative_unsupported``). Swaying vegetation and texture under vibration oscillate in
  place; intruders translate;
- confirmed -> coasting when unsupported for ``coast_after_us``, or for
  ``established_coast_after_us`` once it has ``established_hits`` hits (or when the tracking
  checker says so, :meth:`MultiTargetTracker.coast`); coasting -> confirmed on the next hit,
  same id;
- deleted after ``coast_timeout_us`` without a hit (``coast_timeout``) or when the predicted
  centre leaves the image (``left_image``). The time limits hold across a gap in the stream
  (one call seconds after the last): a track already past its limit takes no detection and
  ends in that call, as it would have at a call in between, instead of taking any detection
  with a gate grown over the gap;
- a track deleted by ``coast_timeout`` is remembered for ``reid_window_us`` after its
  timeout: a new track that confirms inside its predicted gate takes its id back (gauge
  ``reidentified``). A walker
  lost for longer than the coast timeout (a cluster dropout, a crown) comes back with its
  id instead of counting an id switch;
- two confirmed tracks in lockstep (``payload.tracking.lockstep``: boxes within
  ``merge_max_gap_px``, or one behind the other along the motion within
  ``merge_max_gap_along_px``, a car's leading and trailing edges; velocities within ``merge_max_dv_px_s``, ``merge_max_dv_fraction`` of their speed and
  the filters' gate) for
  ``merge_after_us`` are the parts of one object (a car split into two clusters): they are
  reported as one track with the older id and the union box; the younger id is reported
  ``DELETED`` once (gauge ``merged``). Both part filters go on, each on its own cluster, and
  the group keeps its id while any part lives (a car whose front part left the image keeps
  its id on the rear part). A member out of lockstep with every other member for
  ``merge_after_us`` leaves the group under its own id from before the merge (a fresh one
  when that is the group's id or another track's; gauge ``split``).

The box of a track is centred on the filtered centre with the per-axis median size of the
last ``size_window_hits`` associated detections: a cluster that briefly merges with a shadow
or a crown makes one huge box, which the median ignores.

Ids come from a counter of this instance (starting at 1): two trackers never share state.
"""

from __future__ import annotations

import math
import statistics
from collections import deque
from dataclasses import dataclass, field, replace

import numpy as np
from filterpy.kalman import KalmanFilter

from payload.config.schema import TrackingConfig
from payload.detection import Detection, compact_box
from payload.events import Sensor
from payload.stage import StageStats
from payload.track import Track, TrackStatus
from payload.tracking.association import assign, gate_threshold, mahalanobis_cost
from payload.tracking.kalman import KalmanFilterFactory, NoiseModel
from payload.tracking.kalman import predict as kf_predict
from payload.tracking.lockstep import LockstepGroups, group_snapshot


@dataclass
class _TrackState:
    """Mutable per-track bookkeeping; frozen :class:`Track` snapshots are made from it."""

    track_id: int
    kf: KalmanFilter
    born_us: int
    t_us: int
    last_hit_us: int
    size_px: tuple[float, float]
    score: float
    born_px: tuple[float, float] = (0.0, 0.0)  # birth centroid (px), for the motion rule
    status: TrackStatus = TrackStatus.TENTATIVE
    hits: int = 1
    updates: int = 1  # tracker calls since birth, the birth call included
    misses: int = 0
    hits_ok: bool = False  # M of N reached; confirmation may still wait for the motion
    sizes: deque[tuple[float, float]] = field(default_factory=deque)  # recent (w, h) px
    shown_px: tuple[float, float] = (0.0, 0.0)  # reported box size: of the compact boxes
    shown_sizes: deque[tuple[float, float]] = field(default_factory=deque)
    uid: int = 0  # internal key, never reported (track_id is shared within a lockstep group)
    own_id: int = 0  # the id it had before joining a lockstep group (== track_id outside one)
    apart_since_us: int | None = None  # in a group but in lockstep with no other member

    def box_px(self) -> tuple[float, float, float, float]:
        x, y = float(self.kf.x[0]), float(self.kf.x[1])
        w, h = self.size_px
        return (x - w / 2, y - h / 2, x + w / 2, y + h / 2)

    def snapshot(self, status: TrackStatus | None = None) -> Track:
        x0, x1, x2, x3 = self.kf.x.tolist()  # Python floats: the values float(x[i]) gives
        w, h = self.shown_px
        ew, eh = self.size_px
        cov = tuple(map(tuple, self.kf.P.tolist()))
        return Track(
            track_id=self.track_id,
            t_us=self.t_us,
            state=(x0, x1, x2, x3),
            covariance=cov,  # type: ignore[arg-type]
            box_px=(x0 - w / 2, x1 - h / 2, x0 + w / 2, x1 + h / 2),
            status=self.status if status is None else status,
            hits=self.hits,
            age_us=self.t_us - self.born_us,
            misses=self.misses,
            score=self.score,
            extent_px=(x0 - ew / 2, x1 - eh / 2, x0 + ew / 2, x1 + eh / 2),
        )


@dataclass(frozen=True, slots=True)
class _Lost:
    """A confirmed track deleted by the coast timeout, kept for re-identification."""

    track_id: int
    t_us: int  # time of its state
    x: np.ndarray
    P: np.ndarray
    # when the coast timeout ended it: earlier than t_us when no call came in between (a gap
    # in the stream); the re-identification window runs from here
    ended_us: int


class _IdAllocator:
    """Per-tracker id source (no class-level counter, unlike SORT)."""

    def __init__(self) -> None:
        self._next = 1

    def take(self) -> int:
        i = self._next
        self._next += 1
        return i


class MultiTargetTracker:
    """Kalman multi-target tracker in image coordinates.

    :param cfg: the ``tracking`` config section.
    :param sensor: image size, for the ``left_image`` rule (``None``: never leaves).
    """

    name = "tracker"

    def __init__(self, cfg: TrackingConfig, sensor: Sensor | None = None) -> None:
        if not isinstance(cfg, TrackingConfig):
            raise TypeError(f"cfg must be a TrackingConfig, got {type(cfg).__name__}")
        self.cfg = cfg
        self.sensor = sensor
        self.stats = StageStats(self.name)
        self._factory = KalmanFilterFactory(NoiseModel(
            cfg.q_accel_px_s2, cfg.r_floor_px, cfg.r_box_fraction, cfg.init_speed_sigma_px_s))
        self._gate = gate_threshold(cfg.gate_probability)
        self._ids = _IdAllocator()
        self._tracks: list[_TrackState] = []
        self._lost: list[_Lost] = []
        self._reidentified = 0
        self._uids = _IdAllocator()
        self._groups = LockstepGroups(
            cfg.merge_after_us, cfg.merge_grace_us, cfg.merge_max_gap_px, cfg.merge_max_dv_px_s,
            cfg.merge_max_dv_fraction, self._gate, self._ids.take,
            max_gap_along_px=cfg.merge_max_gap_along_px)
        self._last_t_us: int | None = None

    # -- public API --------------------------------------------------------------------------
    def process(self, detections: list[Detection], t_us: int) -> list[Track]:
        """Advance to ``t_us`` (µs) with the detections of one package.

        Returns every live track (tentative, confirmed, coasting) and, once, each track
        deleted in this call with status ``DELETED``.
        """
        with self.stats.timed() as io:
            if self._last_t_us is not None and t_us < self._last_t_us:
                raise ValueError(f"tracker time went backwards: {t_us} < {self._last_t_us} µs")
            self._last_t_us = t_us
            out = self._step(detections, t_us)
            io[:] = [len(detections), len(out)]
        return out

    def coast(self, track_id: int) -> bool:
        """Send a confirmed track (every part of a lockstep group) to coasting (the tracking
        checker's verdict)."""
        hit = False
        for st in self._tracks:
            if st.track_id == track_id and st.status is TrackStatus.CONFIRMED:
                st.status = TrackStatus.COASTING
                hit = True
        if hit:
            self.stats.drop("checker_coasted")
        return hit

    def tracks(self) -> list[Track]:
        """Snapshots of the live tracks at their last time (a lockstep group as one)."""
        return self._reported()

    def _reported(self) -> list[Track]:
        groups: dict[int, list[Track]] = {}
        for st in self._tracks:
            groups.setdefault(st.track_id, []).append(st.snapshot())
        return [group_snapshot(g) for g in groups.values()]

    # -- one step ----------------------------------------------------------------------------
    def _step(self, dets: list[Detection], t_us: int) -> list[Track]:
        for st in self._tracks:
            self._factory.predict(st.kf, (t_us - st.t_us) * 1e-6)
            st.t_us = t_us
            st.updates += 1
        # before any detection can take a lost id: a gap in the stream longer than the
        # window must not hand an id on with a covariance grown over the whole gap
        self._lost = [lo for lo in self._lost if t_us - lo.ended_us <= self.cfg.reid_window_us
                      and self._predicted_in_image(lo, t_us)]
        z = np.array([d.centroid_px for d in dets], dtype=np.float64).reshape(-1, 2)
        R = np.array([self._factory.noise.measurement_noise(d) for d in dets]).reshape(-1, 2, 2)
        matched: dict[int, int] = {}  # track index -> detection index
        free = list(range(len(dets)))
        in_gate = np.zeros(len(dets), dtype=bool)
        # a track already past its time limit (no call in between to end it: a gap of seconds
        # in the stream) has P grown until its gate holds any detection in the image; it ends
        # in this call's lifecycle and must not first take a detection (and its id) with it
        usable = [i for i, st in enumerate(self._tracks) if not self._expired(st, t_us)]
        established = [i for i in usable if self._tracks[i].status is not TrackStatus.TENTATIVE]
        tentative = [i for i in usable if self._tracks[i].status is TrackStatus.TENTATIVE]
        for group in (established, tentative):
            if not group or not free:
                continue
            cost = self._cost(group, z[free], R[free])
            a = assign(cost, self._gate)
            for gi, dj in a.pairs:
                matched[group[gi]] = free[dj]
            in_gate[np.array(free)[a.in_some_gate]] = True
            free = [free[j] for j in a.unmatched_detections]
        self.stats.gauges["gated_out_detections"] = float(int((~in_gate).sum()))

        for i, st in enumerate(self._tracks):
            j = matched.get(i)
            if j is not None:
                self._hit(st, dets[j], R[j])
            else:
                st.misses += 1
        out: list[Track] = []
        keep: list[_TrackState] = []
        ended: list[tuple[_TrackState, str]] = []
        for st in self._tracks:
            reason = self._lifecycle(st, t_us)
            if reason is None:
                keep.append(st)
            else:
                self.stats.drop(reason)
                ended.append((st, reason))
        self._tracks = keep
        live_ids = {st.track_id for st in keep}
        gone: dict[int, list[tuple[_TrackState, str]]] = {}
        for st, reason in ended:
            if st.track_id in live_ids:
                # a part of a lockstep group ended; the group's id lives on. Its own id from
                # before the merge is not offered for re-identification: a car's part that
                # timed out handed it to the car re-found later (sim, day hover s4)
                continue
            gone.setdefault(st.track_id, []).append((st, reason))
        for tid, members in gone.items():
            # every part of a group can end in one call (a car's parts time out together):
            # one DELETED report and one lost entry per id, else two new tracks could both
            # take the id back and be reported as one union box without any lockstep test
            out.append(replace(group_snapshot([st.snapshot() for st, _ in members]),
                               status=TrackStatus.DELETED))
            timed_out = [st for st, r in members if r == "coast_timeout"]
            if timed_out and self.cfg.reid_window_us > 0:
                lo = group_snapshot([st.snapshot() for st in timed_out])
                ended_us = min(t_us, max(st.last_hit_us for st in timed_out)
                               + self.cfg.coast_timeout_us)
                if t_us - ended_us <= self.cfg.reid_window_us:
                    self._lost.append(_Lost(tid, lo.t_us, np.array(lo.state, dtype=np.float64),
                                            np.array(lo.covariance, dtype=np.float64),
                                            ended_us))
        born: list[Detection] = []
        for j in free:
            d = dets[j]
            # two detections of one new object in the same package: the second is a duplicate
            dup = bool(in_gate[j]) or any(_inside(d.centroid_px, b.box_px) for b in born)
            if self._birth(d, t_us, dup):
                born.append(d)
        if self.cfg.merge_after_us > 0:
            out.extend(self._groups.update(t_us, self._tracks))
            self.stats.gauges["merged"] = float(self._groups.merged)
            self.stats.gauges["split"] = float(self._groups.split)
        out.extend(self._reported())
        self.stats.gauges["tracks"] = float(len(self._tracks))
        self.stats.gauges["confirmed"] = float(sum(
            st.status is TrackStatus.CONFIRMED for st in self._tracks))
        self.stats.gauges["coasting"] = float(sum(
            st.status is TrackStatus.COASTING for st in self._tracks))
        return out

    def _cost(self, idx: list[int], z: np.ndarray, R: np.ndarray) -> np.ndarray:
        kfs = [self._tracks[i].kf for i in idx]
        # H selects (x, y): H x and H P H^T are these slices, bit for bit for finite states
        # (a non-finite one is deleted as diverged, and could not be snapshot anyway)
        pred_z = np.array([kf.x[:2] for kf in kfs])
        pred_S = np.array([kf.P[:2, :2] for kf in kfs])
        return mahalanobis_cost(pred_z, pred_S, z, R)

    def _hit(self, st: _TrackState, det: Detection, R: np.ndarray) -> None:
        self._factory.update(st.kf, det, R)
        st.hits += 1
        st.misses = 0
        st.last_hit_us = st.t_us
        st.size_px = self._size(st, det)
        st.shown_px = self._shown(st, det)
        st.score = det.score
        if st.status is TrackStatus.COASTING:
            st.status = TrackStatus.CONFIRMED
        elif st.status is TrackStatus.TENTATIVE:
            if st.hits >= self.cfg.confirm_hits and st.updates <= self.cfg.confirm_window:
                st.hits_ok = True
            if st.hits_ok and self._moved(st):
                st.status = TrackStatus.CONFIRMED
                self._reidentify(st)

    def _reidentify(self, st: _TrackState) -> None:
        """Give a newly confirmed track the id of the lost track whose prediction it fits best
        (squared Mahalanobis distance of the two position estimates within the gate)."""
        best, best_d2 = None, self._gate
        for lo in self._lost:
            x, P = kf_predict(lo.x, lo.P, (st.t_us - lo.t_us) * 1e-6, self.cfg.q_accel_px_s2)
            y = st.kf.x[:2] - x[:2]
            S = P[:2, :2] + st.kf.P[:2, :2]
            d2 = float(y @ np.linalg.solve(S, y))
            if d2 <= best_d2:
                best, best_d2 = lo, d2
        if best is not None:
            self._lost.remove(best)
            st.track_id = st.own_id = best.track_id
            self._reidentified += 1
            self.stats.gauges["reidentified"] = float(self._reidentified)

    def _predicted_in_image(self, lo: _Lost, t_us: int) -> bool:
        """Is a lost track's constant-velocity prediction still in the image? One that has
        left would have been deleted (``left_image``) had it lived: its id is not handed on
        (night patrol, sim: a 1.45 s old track predicted 44 px left of the image gave its
        id to a new target)."""
        if self.sensor is None:
            return True
        dt_s = (t_us - lo.t_us) * 1e-6
        x = float(lo.x[0] + lo.x[2] * dt_s)
        y = float(lo.x[1] + lo.x[3] * dt_s)
        m = self.cfg.exit_margin_px
        return -m <= x <= self.sensor.width_px + m and -m <= y <= self.sensor.height_px + m

    def _shown(self, st: _TrackState, det: Detection) -> tuple[float, float]:
        """Per-axis median (px) of the last ``size_window_hits`` compact-box sizes
        (``tracking.box_sigma``): the reported box's size."""
        return _windowed_median(st.shown_sizes, _compact_size(det, self.cfg.box_sigma),
                                self.cfg.size_window_hits)

    def _size(self, st: _TrackState, det: Detection) -> tuple[float, float]:
        """Per-axis median (px) of the last ``size_window_hits`` detection sizes."""
        return _windowed_median(st.sizes, (det.width_px, det.height_px),
                                self.cfg.size_window_hits)

    def _expired(self, st: _TrackState, t_us: int) -> bool:
        """Is ``st`` unsupported for longer than :meth:`_lifecycle` lets it live?"""
        cfg = self.cfg
        limit_us = (cfg.coast_after_us if st.status is TrackStatus.TENTATIVE and st.hits_ok
                    else cfg.coast_timeout_us)
        return t_us - st.last_hit_us > limit_us

    def _moved(self, st: _TrackState) -> bool:
        """Has the filtered centre left the birth centroid by the confirmation displacement?"""
        d_min = self.cfg.confirm_min_displacement_px
        if d_min <= 0.0:
            return True
        x, y = st.kf.x[0], st.kf.x[1]
        return math.hypot(x - st.born_px[0], y - st.born_px[1]) >= d_min

    def _lifecycle(self, st: _TrackState, t_us: int) -> str | None:
        """Status change after the association; a drop reason when the track ends."""
        cfg = self.cfg
        xs = st.kf.x.tolist()
        if self.sensor is not None:
            x, y = xs[0], xs[1]
            m = cfg.exit_margin_px
            if not (-m <= x <= self.sensor.width_px + m and -m <= y <= self.sensor.height_px + m):
                return "left_image"
        if not all(math.isfinite(v) for v in xs):
            return "diverged"
        unsupported_us = t_us - st.last_hit_us
        if st.status is TrackStatus.TENTATIVE:
            if not st.hits_ok:
                # the window is in updates, but a track unseen for the coast timeout ends
                # whatever the package rate (one update can span a gap of seconds)
                expired = (st.updates >= cfg.confirm_window
                           or unsupported_us >= cfg.coast_timeout_us)
                return "tentative_expired" if expired else None
            # has the hits, waits for the motion: only while it is still seen
            if t_us - st.born_us >= cfg.confirm_max_age_us:
                return "no_motion"
            return "tentative_unsupported" if unsupported_us >= cfg.coast_after_us else None
        if unsupported_us >= cfg.coast_timeout_us:
            return "coast_timeout"
        # a long-supported track is most likely a real target missed for a few packages
        coast_us = (cfg.established_coast_after_us if st.hits >= cfg.established_hits
                    else cfg.coast_after_us)
        if st.status is TrackStatus.CONFIRMED and unsupported_us >= coast_us:
            st.status = TrackStatus.COASTING
        return None

    def _birth(self, det: Detection, t_us: int, duplicate: bool) -> bool:
        if duplicate:
            self.stats.drop("duplicate_detections")
            return False
        if det.score < self.cfg.birth_min_score:
            self.stats.drop("low_score_detections")
            return False
        if len(self._tracks) >= self.cfg.max_tracks:
            self.stats.drop("track_capacity")
            return False
        kf = self._factory.create_filter(det)
        st = _TrackState(
            track_id=self._ids.take(), kf=kf, born_us=t_us, t_us=t_us, last_hit_us=t_us,
            size_px=(det.width_px, det.height_px), score=det.score, born_px=det.centroid_px,
            uid=self._uids.take())
        st.own_id = st.track_id
        st.sizes.append(st.size_px)
        st.shown_px = _compact_size(det, self.cfg.box_sigma)
        st.shown_sizes.append(st.shown_px)
        self._tracks.append(st)
        if self.cfg.confirm_hits <= 1:
            st.hits_ok = True
            if self._moved(st):
                st.status = TrackStatus.CONFIRMED
                self._reidentify(st)  # confirmed without a hit: _hit never offers it a lost id
        return True


def _inside(p: tuple[float, float], box: tuple[float, float, float, float]) -> bool:
    return box[0] <= p[0] <= box[2] and box[1] <= p[1] <= box[3]


def _compact_size(det: Detection, sigmas: float) -> tuple[float, float]:
    """(w, h) px of the detection's compact box (``payload.detection.compact_box``)."""
    x0, y0, x1, y1 = compact_box(det, sigmas)
    return (x1 - x0, y1 - y0)


def _windowed_median(window: deque[tuple[float, float]], size: tuple[float, float],
                     n: int) -> tuple[float, float]:
    """Append ``size`` to ``window`` (at most ``n`` kept); the per-axis median."""
    window.append(size)
    if len(window) > n:
        window.popleft()
    if len(window) == 1:
        return window[0]
    # a handful of floats per track and package: statistics.median beats numpy's overhead
    return (statistics.median(w for w, _ in window), statistics.median(h for _, h in window))
