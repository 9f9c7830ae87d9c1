"""The detection gate reports the parts of one rigid moving body (a car split front and
rear by the clusterer, its headlight pool ahead of it) as one object."""

from __future__ import annotations

import dataclasses

from payload.clustering.gate import DetectionGate
from payload.config import load_config
from payload.detection import Detection
from payload.events import Sensor

SENSOR = Sensor(346, 260)
# image space, no corner support, confirm at once: only the lockstep rule is under test
CFG = dataclasses.replace(load_config().detection, image_min_travel_m=0.0, min_corner_tracks=0,
                          min_persistence_us=0,
                          min_hits=1, min_travel_px=0.0, min_support_events=0)


def _box(x: float, y: float, w: float, h: float) -> tuple[float, float, float, float]:
    return (x, y, x + w, y + h)


def _det(box: tuple[float, float, float, float], t_us: int, n: int) -> Detection:
    return Detection(t_us, box, ((box[0] + box[2]) / 2, (box[1] + box[3]) / 2), n, 0, 0.5, 7)


def _drive(gate: DetectionGate, parts: list[tuple[float, float, float, float, float, float, int]],
           packages: int = 30) -> list[list[Detection]]:
    """Each part ``(x, y, w, h, vx_px_s, vy_px_s, n_events)`` moves at its velocity; one
    10 ms package per step; the reports of each package."""
    out = []
    for k in range(packages):
        t = 10_000 * (k + 1)
        dets = [_det(_box(x + vx * t * 1e-6, y + vy * t * 1e-6, w, h), t, n)
                for x, y, w, h, vx, vy, n in parts]
        out.append(gate.process(dets, None, t))
    return out


def test_front_and_rear_of_a_car_become_one_report() -> None:
    # GIVEN a car at 10 m/s (160 px/s at 20 m) split into a front and a rear part 10 px apart
    gate = DetectionGate(CFG, SENSOR)
    out = _drive(gate, [(50, 100, 40, 30, 160, 0, 300), (50, 140, 40, 25, 160, 0, 200)])
    # THEN once 50 ms of motion are known, one report per package, under the older id,
    # whose box is the union of the parts
    assert all(len(o) == 1 for o in out[6:])
    last = out[-1][0]
    assert last.cluster_id == 0
    assert last.box_px[1] == 100.0 and last.box_px[3] == 165.0
    assert last.n_events == 500
    assert gate.stats.dropped["gate_lockstep_merged"] >= 20


def test_two_walkers_side_by_side_stay_two() -> None:
    # 1.2 m/s (20 px/s): below lockstep_min_speed_mps, so no merge however close
    gate = DetectionGate(CFG, SENSOR)
    out = _drive(gate, [(50, 100, 12, 18, 20, 0, 80), (50, 122, 12, 18, 20, 0, 80)])
    assert all(len(o) == 2 for o in out)
    assert gate.stats.dropped.get("gate_lockstep_merged", 0) == 0


def test_cars_passing_each_other_stay_two() -> None:
    gate = DetectionGate(CFG, SENSOR)
    out = _drive(gate, [(50, 100, 40, 25, 160, 0, 300), (200, 130, 40, 25, -160, 0, 300)])
    assert all(len(o) == 2 for o in out)


def test_parts_too_far_apart_stay_two() -> None:
    # gap 60 px ~ 3.7 m > lockstep_gap_m (2 m ~ 32 px)
    gate = DetectionGate(CFG, SENSOR)
    out = _drive(gate, [(50, 100, 40, 25, 160, 0, 300), (50, 185, 40, 25, 160, 0, 300)])
    assert all(len(o) == 2 for o in out)


def test_oversized_union_keeps_the_report_with_most_events() -> None:
    # car 80 px + a headlight pool 70 px ahead: the union (160 px) exceeds max_size_m
    gate = DetectionGate(CFG, SENSOR)
    out = _drive(gate, [(10, 100, 80, 60, 160, 0, 300), (100, 100, 70, 60, 160, 0, 600)])
    rep = out[-1]
    assert len(rep) == 1
    assert rep[0].n_events == 600 and rep[0].cluster_id == 0
    assert rep[0].box_px[2] - rep[0].box_px[0] == 70.0


def test_gap_zero_turns_it_off() -> None:
    gate = DetectionGate(dataclasses.replace(CFG, lockstep_gap_m=0.0), SENSOR)
    out = _drive(gate, [(50, 100, 40, 30, 160, 0, 300), (50, 140, 40, 25, 160, 0, 200)])
    assert all(len(o) == 2 for o in out)


def _drive_on_ground(parts: list[tuple[float, float, float, float, float]],
                     packages: int) -> tuple[DetectionGate, list[int]]:
    """A camera flying east at 5 m/s over parts ``(east0_m, north_m, v_east_mps, half_w_px,
    half_h_px)`` moving on the ground; the gate with the ground check, reports per package."""
    from payload.clustering.ground import GroundFrame
    from tests.clustering.test_gate_ground import GEO, pixel_of, telemetry

    hist = telemetry(2_000_000, 5.0)
    ground_cfg = dataclasses.replace(CFG, min_ground_travel_m=0.25, ground_window_us=500_000,
                                     min_travel_snr=4.0)
    gate = DetectionGate(ground_cfg, SENSOR, GroundFrame(GEO, hist))
    counts = []
    for k in range(packages):
        t = 10_000 * k + 5_000
        dets = []
        for east0, north, v, hw, hh in parts:
            u, vv = pixel_of(hist, t, east0 + v * t * 1e-6, north)
            dets.append(_det((u - hw, vv - hh, u + hw, vv + hh), t, 80))
        counts.append(len(gate.process(dets, None, t + 5_000)))
    return gate, counts


def test_on_the_ground_walkers_passing_under_ego_motion_stay_two() -> None:
    # GIVEN a camera flying east at 5 m/s, and two walkers 1.5 m apart walking east and
    # west at 1.3 m/s: in the image both move at 3.7-6.3 m/s, within 0.5 of each other
    gate, counts = _drive_on_ground([(-2.0, 0.0, 1.3, 5, 8), (2.0, 1.5, -1.3, 5, 8)], 100)
    # THEN, once both pass the ground check, both are reported in every package
    assert counts[-30:] == [2] * 30
    assert gate.stats.dropped.get("gate_lockstep_merged", 0) == 0


def test_on_the_ground_a_car_in_two_parts_under_ego_motion_is_one() -> None:
    # front and rear parts 2.4 m apart centre to centre, at 8 m/s on the ground
    _, counts = _drive_on_ground([(0.0, 0.0, 8.0, 20, 15), (0.0, 2.4, 8.0, 20, 15)], 60)
    assert counts[-20:] == [1] * 20
