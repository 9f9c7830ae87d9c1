"""DetectionGate on constructed detections with known answers."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import numpy as np

from payload.clustering import CornerTracks
from payload.clustering.gate import DetectionGate
from payload.config import load_config
from payload.config.schema import DetectionGateConfig
from payload.detection import Detection
from payload.events import Sensor

SENSOR = Sensor(346, 260)
# the image-space rules on still constructed boxes: the travel check (its own tests in
# test_gate_ground.py) off
CFG = dataclasses.replace(load_config().detection, image_min_travel_m=0.0)


def det(x0: float, y0: float, x1: float, y1: float, t_us: int, cid: int, n: int = 100
        ) -> Detection:
    return Detection(t_us, (x0, y0, x1, y1), ((x0 + x1) / 2, (y0 + y1) / 2), n, 1, 0.5, cid)


def corners_in(x0: float, y0: float, x1: float, y1: float, k: int, t_us: int) -> CornerTracks:
    xs = [x0 + (x1 - x0) * (i + 0.5) / k for i in range(k)]
    ys = [y0 + (y1 - y0) * (i + 0.5) / k for i in range(k)]
    return CornerTracks.of(xs, ys, [t_us] * k)


def test_fragments_of_a_car_merge_into_one_detection() -> None:
    cfg = dataclasses.replace(CFG, min_persistence_us=0, min_hits=1)
    gate = DetectionGate(cfg, SENSOR)
    parts = [det(100, 100, 125, 130, 5_000, 1, 200), det(127, 100, 150, 130, 6_000, 2, 100),
             det(152, 98, 170, 131, 4_000, 3, 100)]
    out = gate.process(parts, corners_in(100, 100, 170, 130, 6, 6_000), 10_000)
    assert len(out) == 1
    d = out[0]
    assert d.box_px == (100.0, 98.0, 170.0, 131.0)
    assert d.n_events == 400 and d.t_us == 6_000 and d.n_corner_tracks == 6
    # event-weighted centroid: (112.5*200 + 138.5*100 + 161*100) / 400
    assert abs(d.centroid_px[0] - 131.125) < 1e-9


def test_separate_objects_stay_separate() -> None:
    cfg = dataclasses.replace(CFG, min_persistence_us=0, min_hits=1, min_corner_tracks=0)
    gate = DetectionGate(cfg, SENSOR)
    out = gate.process([det(10, 10, 30, 30, 1, 1), det(60, 60, 80, 80, 1, 2)], None, 10_000)
    assert len(out) == 2 and out[0].cluster_id != out[1].cluster_id


def test_object_needs_corner_support() -> None:
    cfg = dataclasses.replace(CFG, min_persistence_us=0, min_hits=1, min_corner_tracks=3)
    gate = DetectionGate(cfg, SENSOR)
    box = (10.0, 10.0, 30.0, 30.0)
    assert gate.process([det(*box, 1_000, 1)], corners_in(*box, 2, 1_000), 10_000) == []
    assert gate.stats.dropped["gate_few_corner_tracks"] == 1
    assert len(gate.process([det(*box, 11_000, 1)], corners_in(*box, 3, 11_000), 20_000)) == 1


def test_persistence_delays_then_keeps_a_stable_id() -> None:
    cfg = dataclasses.replace(CFG, min_corner_tracks=0, min_persistence_us=30_000, min_hits=3)
    gate = DetectionGate(cfg, SENSOR)
    outs = []
    for k in range(6):  # a walker moving 1 px per 10 ms package
        t = 10_000 * (k + 1)
        outs.append(gate.process([det(50 + k, 50, 62 + k, 70, t, 100 + k)], None, t))
    assert [len(o) for o in outs] == [0, 0, 0, 1, 1, 1]  # age 30 ms reached at the 4th
    assert len({o[0].cluster_id for o in outs[3:]}) == 1
    assert gate.stats.dropped["gate_unconfirmed"] == 3


def test_blip_is_forgotten_after_timeout() -> None:
    cfg = dataclasses.replace(CFG, min_corner_tracks=0, min_persistence_us=20_000, min_hits=2,
                              object_timeout_us=50_000)
    gate = DetectionGate(cfg, SENSOR)
    assert gate.process([det(10, 10, 20, 20, 10_000, 1)], None, 10_000) == []
    # same place 200 ms later: a new object, not the continuation of the old one
    assert gate.process([det(10, 10, 20, 20, 210_000, 2)], None, 210_000) == []
    assert gate.n_objects == 1


def test_swaying_object_without_travel_is_not_confirmed() -> None:
    cfg = dataclasses.replace(CFG, min_corner_tracks=0, min_persistence_us=0, min_hits=1,
                              min_travel_px=8.0)
    gate = DetectionGate(cfg, SENSOR)
    got = []
    for k in range(20):  # +-3 px sway
        dx = 3 if k % 2 else -3
        t = 10_000 * (k + 1)
        got += gate.process([det(100 + dx, 100, 120 + dx, 120, t, 1)], None, t)
    assert got == []
    walker = []
    for k in range(20):
        t = 300_000 + 10_000 * k
        walker += gate.process([det(200 + k, 100, 212 + k, 120, t, 2)], None, t)
    assert walker and walker[0].t_us == 300_000 + 10_000 * 8  # 8 px travelled


def test_group_larger_than_any_intruder_is_dropped() -> None:
    # GIVEN 6 m at 20 m altitude behind a 324 px lens = 97.2 px
    cfg = dataclasses.replace(CFG, min_persistence_us=0, min_hits=1, min_corner_tracks=0,
                              max_size_m=6.0, altitude_m=20.0, focal_px=324.0)
    gate = DetectionGate(cfg, SENSOR)
    # WHEN a 90 px car-sized group and a 120 px light pool arrive
    out = gate.process([det(10, 10, 100, 40, 1_000, 1), det(150, 100, 270, 220, 1_000, 2)],
                       None, 10_000)
    # THEN only the car passes and the pool is counted as too large
    assert [d.box_px for d in out] == [(10.0, 10.0, 100.0, 40.0)]
    assert gate.stats.dropped["gate_too_large"] == 1
    # AND from 40 m the same 120 px pool is 14.8 m: still too large, a 90 px box (11 m) too
    high = DetectionGate(dataclasses.replace(cfg, altitude_m=40.0), SENSOR)
    assert high.process([det(10, 10, 100, 40, 1_000, 1)], None, 10_000) == []


def track_array(ids: list[int], xs: list[float], ys: list[float], t_us: int) -> np.ndarray:
    """Corner tracks as CornerTracker returns them (with stable ids)."""
    a = np.zeros(len(ids), dtype=[("id", "<i8"), ("x", "<i2"), ("y", "<i2"),
                                  ("t_last_us", "<i8")])
    a["id"], a["x"], a["y"], a["t_last_us"] = ids, xs, ys, t_us
    return a


def _person_run(cfg: DetectionGateConfig, n_pkg: int) -> list[list[Detection]]:
    """A 7x9 px person walking 1 px per 10 ms package; each package sees only 2 live corner
    tracks, and the track ids change every package (tracks die and are reborn)."""
    gate = DetectionGate(cfg, SENSOR)
    outs = []
    for k in range(n_pkg):
        t = 10_000 * (k + 1)
        x0 = 100.0 + k
        tracks = track_array([2 * k, 2 * k + 1], [x0 + 1, x0 + 5], [101, 107], t)
        outs.append(gate.process([det(x0, 100, x0 + 7, 109, t, 1, 40)], tracks, t))
    return outs


def test_accumulated_corner_tracks_confirm_a_small_person() -> None:
    base = dataclasses.replace(CFG, min_corner_tracks=3, min_persistence_us=30_000, min_hits=3)
    # per package: 2 < 3 tracks, never reported
    per_pkg = _person_run(dataclasses.replace(base, support_window_us=0), 10)
    assert all(o == [] for o in per_pkg)
    # over 300 ms: 4 distinct tracks from the 2nd package on; supported sightings from
    # 20 ms, persistence 30 ms and 3 supported hits -> first report at 50 ms (5th package)
    acc = _person_run(dataclasses.replace(base, support_window_us=300_000), 10)
    assert [len(o) for o in acc] == [0, 0, 0, 0, 1, 1, 1, 1, 1, 1]
    assert acc[4][0].n_corner_tracks == 10  # 5 packages x 2 distinct ids


def test_support_window_forgets_old_tracks() -> None:
    # the same 2 ids every package: never more than 2 distinct tracks, however long
    cfg = dataclasses.replace(CFG, min_corner_tracks=3, min_persistence_us=0, min_hits=1,
                              support_window_us=300_000)
    gate = DetectionGate(cfg, SENSOR)
    for k in range(30):
        t = 10_000 * (k + 1)
        out = gate.process([det(100, 100, 110, 110, t, 1)],
                           track_array([7, 8], [102, 106], [102, 106], t), t)
        assert out == []
    assert gate.stats.dropped["gate_few_corner_tracks"] == 30


def _held_walker(hold_us: int, box_at: Callable[[int], tuple[float, float, float, float]]
                 ) -> DetectionGate:
    """A gate that confirmed a walker over 11 packages of 10 ms, its box ``box_at(k)`` in
    package ``k``; it may hold the walker on its prediction for ``hold_us``."""
    cfg = dataclasses.replace(CFG, min_corner_tracks=0, min_persistence_us=0, min_hits=1,
                              support_window_us=100_000, hold_us=hold_us)
    gate = DetectionGate(cfg, SENSOR)
    for k in range(11):
        t = 10_000 * k
        assert len(gate.process([det(*box_at(k), t, 1)], None, t)) == 1
    return gate


def test_confirmed_object_is_held_on_its_predicted_box() -> None:
    # GIVEN a walker seen for 100 ms at 0.1 px/ms (1 px per package), box x 50..60
    gate = _held_walker(30_000, lambda k: (50 + k, 50, 60 + k, 70))
    # WHEN it drops out of the clusterer THEN it is reported on the predicted box for 30 ms
    held = [gate.process([], None, 100_000 + 10_000 * j) for j in range(1, 5)]
    assert [len(h) for h in held] == [1, 1, 1, 0]
    assert gate.stats.gauges["held"] == 0.0
    for j, h in enumerate(held[:3], start=1):
        x0 = h[0].box_px[0]
        assert abs(x0 - (60 + j)) < 1e-9 and h[0].t_us == 100_000 + 10_000 * j
        assert h[0].cluster_id == held[0][0].cluster_id
    # AND when it reappears near the prediction it keeps its id
    again = gate.process([det(64, 50, 74, 70, 140_000, 9)], None, 140_000)
    assert [d.cluster_id for d in again] == [held[0][0].cluster_id]


def test_hold_off_reports_nothing_without_a_group() -> None:
    cfg = dataclasses.replace(CFG, min_corner_tracks=0, min_persistence_us=0, min_hits=1)
    gate = DetectionGate(cfg, SENSOR)
    assert len(gate.process([det(10, 10, 20, 20, 10_000, 1)], None, 10_000)) == 1
    assert gate.process([], None, 20_000) == []


def test_unsupported_blobs_do_not_keep_an_object_alive() -> None:
    cfg = dataclasses.replace(CFG, min_corner_tracks=3, min_persistence_us=0, min_hits=1,
                              object_timeout_us=50_000)
    gate = DetectionGate(cfg, SENSOR)
    box = (10.0, 10.0, 30.0, 30.0)
    first = gate.process([det(*box, 10_000, 1)], corners_in(*box, 3, 10_000), 10_000)
    assert len(first) == 1
    # 100 ms of unsupported blobs at the same place: the object times out and a new one opens
    for k in range(1, 11):
        t = 10_000 + 10_000 * k
        assert gate.process([det(*box, t, 1)], None, t) == []
    t = 130_000
    later = gate.process([det(*box, t, 1)], corners_in(*box, 3, t), t)
    assert len(later) == 1 and later[0].cluster_id != first[0].cluster_id


def test_held_box_stays_on_the_sensor_and_ends_when_it_leaves() -> None:
    # GIVEN a walker moving right at 0.2 px/ms whose last box touches the sensor's right edge
    gate = _held_walker(60_000, lambda k: (316 + 2 * k, 50, 326 + 2 * k, 70))
    # WHEN it drops out of the clusterer and is held on its prediction
    held = [gate.process([], None, 100_000 + 10_000 * j) for j in range(1, 7)]
    # THEN the held boxes are cut at the edge (x1 exclusive: 346) with the centroid inside,
    # and once the prediction has left the sensor nothing is reported
    assert [len(h) for h in held] == [1, 1, 1, 1, 0, 0]
    for j, h in enumerate(held[:4], start=1):
        d = h[0]
        assert d.box_px == (336.0 + 2 * j, 50.0, 346.0, 70.0)
        assert d.box_px[0] <= d.centroid_px[0] <= d.box_px[2]
        assert d.box_px[1] <= d.centroid_px[1] <= d.box_px[3]


def test_held_box_moving_up_is_cut_at_row_zero() -> None:
    # GIVEN a walker moving up at 0.3 px/ms whose last box starts at row 1
    gate = _held_walker(30_000, lambda k: (100, 31 - 3 * k, 110, 41 - 3 * k))
    # WHEN held for one package THEN its box starts at row 0, not -2
    (d,) = gate.process([], None, 110_000)
    assert d.box_px == (100.0, 0.0, 110.0, 8.0)
    assert 0.0 <= d.centroid_px[1] <= 8.0
