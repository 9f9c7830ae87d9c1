"""Lockstep merge: the parts of one object become one reported track (constructed detections)."""

from __future__ import annotations

import numpy as np
import pytest

from payload.config.schema import TrackingConfig
from payload.detection import Detection
from payload.errors import ConfigError
from payload.track import Track, TrackStatus
from payload.tracking import MultiTargetTracker
from payload.tracking.lockstep import (
    box_gap_px,
    group_snapshot,
    in_lockstep,
    motion_gaps_px,
    union_box,
)
from tests.tracking.helpers import SENSOR, STEP_US, det


def _box_det(t_us: int, x0: float, y0: float, x1: float, y1: float) -> Detection:
    return Detection(t_us=t_us, box_px=(x0, y0, x1, y1),
                     centroid_px=((x0 + x1) / 2, (y0 + y1) / 2), n_events=80,
                     n_corner_tracks=4, score=1.0)


def _car_parts(t_us: int, front_x: float, y: float = 130.0) -> list[Detection]:
    """An 84 px car split by the clusterer into a 36 px front and a 36 px rear cluster
    with a 12 px hole between them (the front cluster is seen first)."""
    return [_box_det(t_us, front_x - 36, y - 15, front_x, y + 15),
            _box_det(t_us, front_x - 84, y - 15, front_x - 48, y + 15)]


def _reported(tracks: list[Track]) -> list[Track]:
    return [t for t in tracks if t.status in (TrackStatus.CONFIRMED, TrackStatus.COASTING)]


def test_two_lockstep_parts_of_one_car_become_one_track_with_the_older_id() -> None:
    # GIVEN a car at 100 px/s seen as two partial clusters; the rear cluster appears 50 ms
    # after the front one, so the front part's track is the older
    cfg = TrackingConfig()
    tr = MultiTargetTracker(cfg, SENSOR)
    deleted: list[int] = []
    history: list[list[Track]] = []
    for k in range(80):
        t = k * STEP_US
        parts = _car_parts(t, 110 + 100 * t * 1e-6)
        out = tr.process(parts if k >= 5 else parts[:1], t)
        deleted += [o.track_id for o in out if o.status is TrackStatus.DELETED]
        history.append(_reported(out))
    # THEN both parts were confirmed as two tracks (ids 1 and 2) before the merge ...
    assert any({o.track_id for o in h} == {1, 2} for h in history)
    # ... and after merge_after_us one track is reported: the older id, the union box
    last = history[-1]
    assert [o.track_id for o in last] == [1]
    t_end = 79 * STEP_US
    front = 110 + 100 * t_end * 1e-6
    x0, y0, x1, y1 = last[0].box_px
    assert x0 == pytest.approx(front - 84, abs=2.0) and x1 == pytest.approx(front, abs=2.0)
    assert (y0, y1) == pytest.approx((115.0, 145.0), abs=1.0)
    assert last[0].state[0] == pytest.approx(front - 42, abs=2.0)  # the union's centre
    assert last[0].state[2] == pytest.approx(100.0, abs=5.0)
    # the absorbed id was reported deleted exactly once, and the merge is counted
    assert deleted == [2]
    assert tr.stats.gauges["merged"] == 1.0
    # and the merge happened about merge_after_us after both parts were confirmed
    both = next(k for k, h in enumerate(history) if {o.track_id for o in h} == {1, 2})
    merged = next(k for k, h in enumerate(history) if k > both and len(h) == 1)
    assert (merged - both) * STEP_US == pytest.approx(cfg.merge_after_us, abs=3 * STEP_US)


@pytest.mark.parametrize("speed_px_s", [12.0, 25.0])
def test_two_walkers_passing_each_other_stay_two_tracks(speed_px_s: float) -> None:
    # GIVEN two walkers 12 px apart (boxes 2 px apart) walking in opposite directions,
    # passing each other in the middle of the run (at 12 px/s each they are within the
    # merge gap for 1.6 s, and |dv| = 24 px/s is inside the absolute velocity bound)
    tr = MultiTargetTracker(TrackingConfig(), SENSOR)
    ids_a: set[int] = set()
    ids_b: set[int] = set()
    half = 50.0 / speed_px_s
    for k in range(int(2 * half / (STEP_US * 1e-6))):
        t = k * STEP_US
        s = t * 1e-6
        a, b = (100 + speed_px_s * s, 120.0), (200 - speed_px_s * s, 132.0)
        out = _reported(tr.process([det(t, *a), det(t, *b)], t))
        for truth, ids in ((a, ids_a), (b, ids_b)):
            near = [o for o in out if np.hypot(o.state[0] - truth[0], o.state[1] - truth[1]) < 5]
            ids.update(o.track_id for o in near)
    # THEN each walker keeps its own id, and nothing was merged
    assert len(ids_a) == 1 and len(ids_b) == 1 and ids_a != ids_b
    assert tr.stats.gauges.get("merged", 0.0) == 0.0


def test_group_keeps_its_id_when_the_older_part_leaves_the_image() -> None:
    # GIVEN a merged car group whose front part drives out of the image (right edge)
    tr = MultiTargetTracker(TrackingConfig(), SENSOR)
    ids: list[set[int]] = []
    for k in range(300):
        t = k * STEP_US
        front = 110 + 100 * t * 1e-6
        parts = [d for d in _car_parts(t, front) if d.box_px[0] < SENSOR.width_px - 2]
        out = tr.process(parts if k >= 5 else parts[:1], t)
        ids.append({o.track_id for o in _reported(out)})
    # THEN once merged, the car is reported under id 1 only, also after the front part
    # (the group's first track) has left: no id switch to the rear part's id
    merged_from = next(k for k, s in enumerate(ids) if s == {1} and k > 20)
    assert all(s == {1} for s in ids[merged_from:])
    assert tr.stats.dropped["left_image"] >= 1  # the front part's track did leave


def test_a_part_that_leaves_the_lockstep_is_split_off_under_its_own_id() -> None:
    # GIVEN two tracks merged in lockstep, then one of them turns away at 60 px/s
    cfg = TrackingConfig()
    tr = MultiTargetTracker(cfg, SENSOR)
    out: list[Track] = []
    deleted: list[int] = []
    for k in range(150):
        t = k * STEP_US
        s = t * 1e-6
        a = (60 + 40 * s, 100.0)
        b = (80 + 40 * s, 100.0 + (60 * (s - 0.7) if s > 0.7 else 0.0))
        out = tr.process([det(t, *a, size=16), det(t, *b, size=16)], t)
        deleted += [o.track_id for o in out if o.status is TrackStatus.DELETED]
        if k == 69:
            assert [o.track_id for o in _reported(out)] == [1]  # merged by 0.7 s
    # THEN after merge_after_us apart, the turned part is its own track again, under the id
    # it had before the merge (reported deleted at the merge, like a re-identified track)
    assert deleted == [2]
    assert sorted(o.track_id for o in _reported(out)) == [1, 2]
    assert tr.stats.gauges["split"] == 1.0
    turned = next(o for o in out if o.track_id == 2)
    assert turned.state[1] > 110.0 and turned.state[3] == pytest.approx(60.0, abs=10.0)


@pytest.mark.parametrize("coasting_may_lock, merged", [(False, 0.0), (True, 1.0)])
def test_a_coasting_track_does_not_merge_with_a_confirmed_one(coasting_may_lock: bool,
                                                              merged: float) -> None:
    # GIVEN a track B that is confirmed beside a confirmed track A (same velocity, boxes
    # 4 px apart) and loses its detections 2 packages later: it coasts beside A for the
    # 0.3 s coast timeout, in lockstep by prediction only
    cfg = TrackingConfig()
    tr = MultiTargetTracker(cfg, SENSOR)
    if coasting_may_lock:  # the rule under test switched off: coasting tracks build locks
        tr._groups.confirmed_only = False
    stop_b = None
    for k in range(100):
        t = k * STEP_US
        s = t * 1e-6
        dets = [det(t, 60 + 40 * s, 100.0, size=16)]
        if k >= 20 and (stop_b is None or k < stop_b):
            dets.append(det(t, 80 + 40 * s, 100.0, size=16))
        out = tr.process(dets, t)
        if stop_b is None and any(o.track_id == 2 and o.status is TrackStatus.CONFIRMED
                                  for o in out):
            stop_b = k + 3
    # THEN B never merged into A; A is reported alone under its id
    assert tr.stats.gauges["merged"] == merged
    assert [o.track_id for o in _reported(out)] == [1]


def test_merge_disabled_keeps_parts_apart() -> None:
    tr = MultiTargetTracker(TrackingConfig(merge_after_us=0), SENSOR)
    for k in range(80):
        t = k * STEP_US
        out = tr.process(_car_parts(t, 110 + 100 * t * 1e-6), t)
    assert sorted(o.track_id for o in _reported(out)) == [1, 2]


def test_lockstep_needs_touching_boxes_and_agreeing_velocities() -> None:
    P = np.diag([4.0, 4.0, 25.0, 25.0])
    xa = np.array([100.0, 100.0, 100.0, 0.0])
    box_a = (80.0, 90.0, 120.0, 110.0)
    kw = {"max_gap_px": 15.0, "max_dv_px_s": 40.0, "max_dv_fraction": 0.5, "gate": 13.8}
    # 5 px/s apart, boxes 10 px apart: one object
    xb = np.array([150.0, 100.0, 105.0, 0.0])
    assert in_lockstep(xa, P, box_a, xb, P, (130.0, 90.0, 170.0, 110.0), **kw)
    # same velocities, boxes 20 px apart: two objects
    assert not in_lockstep(xa, P, box_a, xb, P, (140.0, 90.0, 180.0, 110.0), **kw)
    # 30 px/s apart with velocity std 5 px/s: outside the filters' gate
    xc = np.array([150.0, 100.0, 130.0, 0.0])
    assert not in_lockstep(xa, P, box_a, xc, P, (130.0, 90.0, 170.0, 110.0), **kw)
    # 60 px/s apart, but a young track's velocity covariance passes it: the cap refuses
    big = np.diag([4.0, 4.0, 1e4, 1e4])
    xd = np.array([150.0, 100.0, 160.0, 0.0])
    assert not in_lockstep(xa, big, box_a, xd, big, (130.0, 90.0, 170.0, 110.0), **kw)
    # two slow walkers passing: 24 px/s apart is inside the cap but twice their speed
    xe = np.array([100.0, 100.0, 12.0, 0.0])
    xf = np.array([150.0, 100.0, -12.0, 0.0])
    assert not in_lockstep(xe, big, box_a, xf, big, (130.0, 90.0, 170.0, 110.0), **kw)
    assert in_lockstep(xe, big, box_a, xf, big, (130.0, 90.0, 170.0, 110.0),
                       **{**kw, "max_dv_fraction": 10.0})


def test_box_helpers() -> None:
    assert box_gap_px((0, 0, 10, 10), (15, 0, 20, 10)) == 5
    assert box_gap_px((0, 0, 10, 10), (5, 5, 20, 20)) == -5
    assert union_box([(0, 5, 10, 10), (8, 0, 20, 7)]) == (0, 0, 20, 10)


def test_group_snapshot_shows_confirmed_parts_only() -> None:
    cov = tuple(tuple(float(i == j) for j in range(4)) for i in range(4))

    def tk(x0: float, status: TrackStatus, hits: int) -> Track:
        return Track(track_id=1, t_us=0, state=(x0 + 5, 5.0, 1.0, 0.0), covariance=cov,  # type: ignore[arg-type]
                     box_px=(x0, 0.0, x0 + 10, 10.0), status=status, hits=hits, age_us=hits)

    g = group_snapshot([tk(0, TrackStatus.CONFIRMED, 30), tk(20, TrackStatus.CONFIRMED, 10),
                        tk(60, TrackStatus.COASTING, 50)])
    assert g.box_px == (0.0, 0.0, 30.0, 10.0) and g.status is TrackStatus.CONFIRMED
    assert g.state[:2] == (15.0, 5.0) and g.hits == 50 and g.age_us == 50
    c = group_snapshot([tk(0, TrackStatus.COASTING, 3), tk(20, TrackStatus.COASTING, 4)])
    assert c.box_px == (0.0, 0.0, 30.0, 10.0) and c.status is TrackStatus.COASTING


def test_merge_grace_longer_than_merge_time_is_rejected() -> None:
    with pytest.raises(ConfigError, match="tracking.merge_grace_us"):
        TrackingConfig(merge_after_us=100_000, merge_grace_us=200_000)


def test_a_timed_out_part_does_not_hand_its_old_id_to_a_new_track() -> None:
    # GIVEN a car merged from two part tracks (the rear part's id is reported deleted at the
    # merge) whose rear part loses its cluster for 0.4 s (its track times out inside the
    # group), then the rear cluster is seen again while the front part is still tracked
    tr = MultiTargetTracker(TrackingConfig(), SENSOR)
    merged_away: list[int] = []
    ids_after: set[int] = set()
    for k in range(160):
        t = k * STEP_US
        front, rear = _car_parts(t, 110 + 100 * t * 1e-6)
        dets = [front] if 50 <= k < 90 else [front, rear]
        out = tr.process(dets if k >= 5 else [front], t)
        if k < 50:
            merged_away += [o.track_id for o in out if o.status is TrackStatus.DELETED]
        if k >= 90:
            ids_after |= {o.track_id for o in out if o.status is TrackStatus.CONFIRMED}
    # THEN the re-found part is a new track (then merged again), never the old part id: in
    # the sim a car's part timed out inside its group handed its old id to the whole car
    # re-found later (an id switch)
    assert len(merged_away) == 1 and merged_away[0] != 1
    assert 1 in ids_after and merged_away[0] not in ids_after
    assert tr.stats.gauges["merged"] == 2.0


def _edges(t_us: int, front_x: float, y: float = 130.0, hole_px: float = 30.0) -> list[Detection]:
    """A car moving along +x seen as its leading and trailing edges (16 px clusters each):
    its uniform roof in between makes no events, so the clusters are ``hole_px`` apart."""
    rear_x1 = front_x - 16 - hole_px
    return [_box_det(t_us, front_x - 16, y - 15, front_x, y + 15),
            _box_det(t_us, rear_x1 - 16, y - 15, rear_x1, y + 15)]


def test_motion_gaps_project_on_the_velocity_and_its_normal() -> None:
    a, b = (0.0, 0.0, 10.0, 10.0), (40.0, 2.0, 50.0, 12.0)
    # moving along x: 30 px apart along the motion, overlapping across it
    assert motion_gaps_px(a, b, 100.0, 0.0) == pytest.approx((30.0, -8.0))
    # moving along y: the same boxes are side by side
    assert motion_gaps_px(a, b, 0.0, -50.0) == pytest.approx((-8.0, 30.0))
    # diagonal motion: projections of 10 px squares on a unit diagonal are 14.1 px long
    along, across = motion_gaps_px((0.0, 0.0, 10.0, 10.0), (30.0, 30.0, 40.0, 40.0), 1.0, 1.0)
    assert along == pytest.approx(30.0 * 2**0.5 - 10.0 * 2**0.5)
    assert across == pytest.approx(-10.0 * 2**0.5)
    assert motion_gaps_px(a, b, 0.0, 0.0) == (float("inf"), float("inf"))


def test_lockstep_allows_a_longer_gap_only_along_the_motion() -> None:
    P = np.diag([4.0, 4.0, 25.0, 25.0])
    kw = {"max_gap_px": 15.0, "max_dv_px_s": 40.0, "max_dv_fraction": 0.5, "gate": 13.8}
    front, rear = (150.0, 90.0, 166.0, 110.0), (104.0, 90.0, 120.0, 110.0)  # 30 px apart in x
    along_x = np.array([158.0, 100.0, 100.0, 0.0]), np.array([112.0, 100.0, 100.0, 0.0])
    assert not in_lockstep(along_x[0], P, front, along_x[1], P, rear, **kw)
    assert in_lockstep(along_x[0], P, front, along_x[1], P, rear, **kw, max_gap_along_px=40.0)
    # beyond the along-motion bound
    assert not in_lockstep(along_x[0], P, front, along_x[1], P, rear, **kw,
                           max_gap_along_px=25.0)
    # the same boxes moving along y are side by side (two walkers abreast): apart
    along_y = np.array([158.0, 100.0, 0.0, 100.0]), np.array([112.0, 100.0, 0.0, 100.0])
    assert not in_lockstep(along_y[0], P, front, along_y[1], P, rear, **kw,
                           max_gap_along_px=40.0)
    # following along x but offset across it by 20 px (> max_gap_px): apart
    low = (104.0, 130.0, 120.0, 150.0)
    assert not in_lockstep(along_x[0], P, front, along_x[1], P, low, **kw,
                           max_gap_along_px=40.0)


def test_leading_and_trailing_edges_of_a_car_become_one_track() -> None:
    # GIVEN a car at 100 px/s seen as its two edges 30 px apart along its motion
    def run(cfg: TrackingConfig) -> list[Track]:
        tr = MultiTargetTracker(cfg, SENSOR)
        for k in range(80):
            t = k * STEP_US
            out = tr.process(_edges(t, 110 + 100 * t * 1e-6), t)
        return _reported(out)

    # THEN with the along-motion gap (default 40 px) it is one track with the union box
    last = run(TrackingConfig())
    assert [o.track_id for o in last] == [1]
    front = 110 + 100 * 79 * STEP_US * 1e-6
    x0, _, x1, _ = last[0].box_px
    assert x0 == pytest.approx(front - 62, abs=2.0) and x1 == pytest.approx(front, abs=2.0)
    # and without it (15 px, the box gap alone) the two edges stay two tracks
    assert len(run(TrackingConfig(merge_max_gap_along_px=15.0))) == 2


def test_two_walkers_abreast_at_the_along_gap_stay_two() -> None:
    # GIVEN two walkers side by side, 30 px apart across their common motion (25 px/s along x)
    tr = MultiTargetTracker(TrackingConfig(), SENSOR)
    for k in range(150):
        t = k * STEP_US
        x = 100 + 25 * t * 1e-6
        out = tr.process([_box_det(t, x - 6, 100, x + 6, 120),
                          _box_det(t, x - 6, 150, x + 6, 170)], t)
    # THEN they are never merged: the longer gap holds only along the motion
    assert tr.stats.gauges.get("merged", 0.0) == 0.0
    assert sorted(o.track_id for o in _reported(out)) == [1, 2]


def test_a_group_whose_parts_time_out_together_is_deleted_once_and_its_id_given_once() -> None:
    # GIVEN a car merged from two parts (id 1) that vanishes: both parts time out in one call
    tr = MultiTargetTracker(TrackingConfig(), SENSOR)
    deleted: list[int] = []
    later: list[list[Track]] = []
    for k in range(200):
        t = k * STEP_US
        s = t * 1e-6
        front = 110 + 60 * s
        if k < 80:
            dets = _car_parts(t, front) if k >= 5 else _car_parts(t, front)[:1]
        elif k < 130:
            dets = []
        else:  # then two targets near the two parts' predictions, moving apart
            dets = [det(t, front - 18, 130 - 40 * (s - 1.3), 20),
                    det(t, front - 66, 130 + 40 * (s - 1.3), 20)]
        out = tr.process(dets, t)
        deleted += [o.track_id for o in out if o.status is TrackStatus.DELETED]
        if k >= 130:
            later.append(_reported(out))
    # THEN the group's id was reported deleted once (the merged-away part's id 2 before it)
    assert deleted == [2, 1]
    # and at most one of the two new targets took id 1 back: each is reported on its own,
    # never as one union box of two targets that were never tested for lockstep
    assert tr.stats.gauges["reidentified"] == 1.0
    assert all(len(h) == 2 and len({o.track_id for o in h}) == 2 for h in later if len(h) > 1)
    assert any(len(h) == 2 for h in later)
