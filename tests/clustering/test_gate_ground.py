"""Ground-frame motion check of the detection gate, on constructed sightings with known answers.

A nadir camera at 20 m over a drone that drifts 1 m/s east: a point fixed on the ground slides
across the image (~16 px/s) and must not be reported; a walker crossing the ground at 1.5 m/s
under a hovering drone must be; without telemetry the same travel test runs in the image.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from payload.clustering import CornerTracks
from payload.clustering._gate_motion import MotionFrame
from payload.clustering.gate import DetectionGate
from payload.clustering.ground import GroundFrame, ground_travel_m
from payload.config import load_config
from payload.detection import Detection
from payload.events import Sensor
from payload.geodesy import enu_to_latlon
from payload.geolocation import Geolocator, TelemetryHistory
from payload.records import CameraModel, TelemetrySample

SENSOR = Sensor(346, 260)
ORIGIN = (37.4, -6.0)
CAM = CameraModel(346, 260, 324.0, 324.0, 173.0, 130.0)
CFG = dataclasses.replace(load_config().detection, min_persistence_us=0, min_hits=1,
                          min_corner_tracks=0, min_ground_travel_m=0.25,
                          image_min_travel_m=0.25, ground_window_us=500_000,
                          min_travel_snr=4.0)
GEO = Geolocator(load_config().geolocation, CAM, ORIGIN)
H = GEO.cfg.target_height_m


def telemetry(t_end_us: int, drift_east_mps: float) -> TelemetryHistory:
    return TelemetryHistory(telemetry_samples(t_end_us, drift_east_mps))


def telemetry_samples(t_end_us: int, drift_east_mps: float) -> list[TelemetrySample]:
    out = []
    for t in range(0, t_end_us + 20_000, 20_000):
        e = drift_east_mps * t * 1e-6
        lat, lon = enu_to_latlon(e, 0.0, *ORIGIN)
        out.append(TelemetrySample(t, lat, lon, 20.0, (e, 0.0, 20.0), (drift_east_mps, 0.0, 0.0),
                                   0.0, 0.0, 0.0))
    return out


def pixel_of(hist: TelemetryHistory, t_us: int, east_m: float, north_m: float
             ) -> tuple[float, float]:
    """Pixel seeing ground point (E, N) at t: invert the (exactly affine) nadir mapping."""
    pose = hist.pose_at(t_us)
    assert pose is not None
    g0 = np.array(GEO.ground_point(173.0, 130.0, pose, H))
    J = np.column_stack([np.array(GEO.ground_point(174.0, 130.0, pose, H)) - g0,
                         np.array(GEO.ground_point(173.0, 131.0, pose, H)) - g0])
    du, dv = np.linalg.solve(J, np.array([east_m, north_m]) - g0)
    return 173.0 + float(du), 130.0 + float(dv)


def run(gate: DetectionGate, hist: TelemetryHistory, ground_path: list[tuple[float, float]]
        ) -> tuple[int, float]:
    """Feed one sighting per 10 ms package; (packages reported, image travel px)."""
    reported, first = 0, None
    for k, (e, n) in enumerate(ground_path):
        t = 10_000 * k + 5_000
        u, v = pixel_of(hist, t, e, n)
        first = first or (u, v)
        d = Detection(t, (u - 4, v - 5, u + 4, v + 5), (u, v), 50, 3, 0.5, 1)
        reported += len(gate.process([d], CornerTracks.of([u], [v], [t]), t + 5_000))
    return reported, float(np.hypot(u - first[0], v - first[1]))


def test_ground_travel_is_lsq_velocity_times_span() -> None:
    rng = np.random.default_rng(3)
    t = np.arange(0, 500_000, 10_000)
    walk = [(int(ti), 1.0 * ti * 1e-6 + rng.normal(0, 0.05), rng.normal(0, 0.05)) for ti in t]
    travel, se = ground_travel_m(walk)
    # 50 sightings, 5 cm noise per axis: se = 0.05 x sqrt(12 / 50) = 0.024 m
    assert abs(travel - 0.49) < 0.05 and 0.015 < se < 0.035
    sway = [(int(ti), 0.2 * np.sin(2 * np.pi * ti * 1e-6 / 0.5), 0.0) for ti in t]
    assert ground_travel_m(sway)[0] < 2 * 0.2  # an oscillation nets less than its peak to peak
    assert ground_travel_m(walk[:4]) == (0.0, 0.0)


def test_point_fixed_on_ground_is_rejected_while_the_drone_drifts() -> None:
    hist = telemetry(1_000_000, drift_east_mps=1.0)
    gate = DetectionGate(CFG, SENSOR, GroundFrame(GEO, hist))
    reported, image_px = run(gate, hist, [(3.0, 2.0)] * 100)
    assert image_px > 14.0  # it moves in the image like a slow walker...
    assert reported == 0  # ...but not on the ground
    assert gate.stats.dropped["gate_static_ground"] == 100
    # no camera model: the image check sees it slide 16 px/s (1 m/s at 20 m) and passes it
    # once it has covered 0.25 m (4 px, ~25 packages); what telemetry is for
    image_only = DetectionGate(CFG, SENSOR)
    assert 73 <= run(image_only, hist, [(3.0, 2.0)] * 100)[0] <= 79
    no_check = DetectionGate(dataclasses.replace(CFG, image_min_travel_m=0.0), SENSOR)
    assert run(no_check, hist, [(3.0, 2.0)] * 100)[0] == 100


def test_walker_translating_on_ground_is_reported_once_it_travelled() -> None:
    hist = telemetry(1_000_000, drift_east_mps=0.0)
    gate = DetectionGate(CFG, SENSOR, GroundFrame(GEO, hist))
    path = [(1.5 * 0.01 * k, 0.0) for k in range(100)]  # 1.5 m/s east
    reported, _ = run(gate, hist, path)
    # 0.25 m at 1.5 m/s takes ~17 packages (LSQ over >= 5 sightings): reported after that
    assert 80 <= reported <= 85


def test_group_jumping_about_a_fixed_point_is_mostly_rejected_by_its_scatter() -> None:
    # a vegetation group: its centroid jumps by dm as clusters split and merge over the crown
    hist = telemetry(1_000_000, drift_east_mps=0.0)
    rng = np.random.default_rng(7)
    path = [(3.0 + float(rng.normal(0, 0.4)), 2.0 + float(rng.normal(0, 0.4)))
            for _ in range(100)]
    loose = DetectionGate(dataclasses.replace(CFG, min_travel_snr=0.0), SENSOR,
                          GroundFrame(GEO, hist))
    n_loose = run(loose, hist, path)[0]
    assert n_loose > 20  # its LSQ travel alone passes 0.25 m often
    gate = DetectionGate(CFG, SENSOR, GroundFrame(GEO, hist))
    assert run(gate, hist, path)[0] <= n_loose // 4  # 4 standard errors: a few chance runs


def test_without_telemetry_the_gate_checks_travel_in_the_image() -> None:
    # GIVEN no telemetry (a fixed camera, a replayed file): 0.25 m at 20 m / 324 px = 4 px
    empty = TelemetryHistory()
    still = [(5_000 + 10_000 * k, 100.0, 100.0) for k in range(60)]
    walker = [(5_000 + 10_000 * k, 100.0 + 0.16 * k, 100.0) for k in range(60)]  # 16 px/s

    def feed(gate: DetectionGate, path: list[tuple[int, float, float]]) -> int:
        n = 0
        for t, u, v in path:
            d = Detection(t, (u - 4, v - 5, u + 4, v + 5), (u, v), 50, 3, 0.5, 1)
            n += len(gate.process([d], None, t + 5_000))
        return n

    # THEN what stays in place (a twinkling light, a flickering lamp) is never reported ...
    gate = DetectionGate(CFG, SENSOR, GroundFrame(GEO, empty))
    assert feed(gate, still) == 0
    assert gate.stats.dropped["gate_static_image"] == 60
    assert gate.stats.dropped.get("gate_static_ground", 0) == 0
    # ... a walker crossing the view is, once 0.25 m / 4 px of travel stand out of its scatter
    gate = DetectionGate(CFG, SENSOR, GroundFrame(GEO, empty))
    assert 30 <= feed(gate, walker) <= 35
    # ... and with the image check off the gate reports the still blob as before
    off = DetectionGate(dataclasses.replace(CFG, image_min_travel_m=0.0), SENSOR,
                        GroundFrame(GEO, empty))
    assert feed(off, still) == 60
    # ground_validation=false drops the ground frame; the image check still runs
    no_ground = DetectionGate(dataclasses.replace(CFG, ground_validation=False), SENSOR,
                              GroundFrame(GEO, telemetry(100_000, 1.0)))
    assert no_ground.ground is None and feed(no_ground, still) == 0


def test_image_sightings_are_dropped_when_telemetry_comes_up() -> None:
    # GIVEN a walker seen 0.3 s without telemetry (image check), then the link comes up
    hist = TelemetryHistory()
    gate = DetectionGate(CFG, SENSOR, GroundFrame(GEO, hist))

    def sight(t_us: int) -> None:
        d = Detection(t_us, (96, 95, 104, 105), (100.0, 100.0), 50, 3, 0.5, 1)
        gate.process([d], None, t_us + 5_000)

    for k in range(30):
        sight(10_000 * k + 5_000)
    (o,) = gate._objects
    assert o.motion.frame is MotionFrame.IMAGE and len(o.motion.samples) == 30
    hist.extend(telemetry_samples(1_000_000, 0.0))
    sight(305_000)
    # THEN its travel restarts from ground points only (image px do not mix with metres)
    assert o.motion.frame is MotionFrame.GROUND and len(o.motion.samples) == 1


def test_corner_support_bar_is_the_ground_one_while_the_ground_check_runs() -> None:
    # GIVEN a walker whose groups carry one corner track (a 7-16 px person), and a gate that
    # asks for 3 tracks in image space but none while the ground check runs
    cfg = dataclasses.replace(CFG, min_corner_tracks=3, min_corner_tracks_ground=0)
    hist = telemetry(1_000_000, drift_east_mps=0.0)
    path = [(1.5 * 0.01 * k, 0.0) for k in range(100)]  # 1.5 m/s east
    # THEN with telemetry it is reported once it has travelled (as with no corner bar) ...
    on_ground = DetectionGate(cfg, SENSOR, GroundFrame(GEO, hist))
    assert 80 <= run(on_ground, hist, path)[0] <= 85
    # ... and without any telemetry (image check) the 3-track bar rejects every sighting
    image = DetectionGate(cfg, SENSOR, GroundFrame(GEO, TelemetryHistory()))
    assert run(image, hist, path)[0] == 0
    assert image.stats.dropped["gate_few_corner_tracks"] == 100


def test_ground_clutter_map_holds_back_objects_born_where_static_ones_died() -> None:
    # GIVEN a gate with the clutter map on, and two short-lived static blobs at (3, 2) m
    # (vegetation: each lives 100 ms, never moves on the ground, then dies)
    cfg = dataclasses.replace(CFG, clutter_min_deaths=2, clutter_memory_us=10_000_000,
                              clutter_escape_m=3.0, object_timeout_us=50_000)
    hist = telemetry(4_000_000, drift_east_mps=0.0)
    gate = DetectionGate(cfg, SENSOR, GroundFrame(GEO, hist))
    t = 0

    def feed(path: list[tuple[float, float]]) -> int:
        nonlocal t
        n = 0
        for e, nn in path:
            u, v = pixel_of(hist, t + 5_000, e, nn)
            d = Detection(t + 5_000, (u - 4, v - 5, u + 4, v + 5), (u, v), 50, 3, 0.5, 1)
            n += len(gate.process([d], CornerTracks.of([u], [v], [t + 5_000]), t + 10_000))
            t += 10_000
        return n

    for _ in range(2):
        assert feed([(3.0, 2.0)] * 10) == 0
        t += 200_000  # silence: the blob times out and marks its cell
    # WHEN a walker-like object starts there (1.5 m/s east, it passes the travel check early)
    walk = [(3.0 + 0.015 * k, 2.0) for k in range(300)]
    reported = feed(walk)
    # THEN it is held back until it is 3 m from where it was born (2 s at 1.5 m/s), then
    # reported; the same walk far from the clutter is reported after ~0.3 s
    assert gate.stats.dropped["gate_ground_clutter"] > 150
    assert 80 <= reported <= 105
    fresh = DetectionGate(cfg, SENSOR, GroundFrame(GEO, hist))
    t_fresh = run(fresh, hist, [(-5.0 + 0.015 * k, -3.0) for k in range(100)])[0]
    assert 80 <= t_fresh <= 85


def test_group_pinned_at_the_edge_under_ego_motion_is_not_an_intruder() -> None:
    # GIVEN a patrol at 3 m/s east and a group cut by the right edge of the sensor: texture
    # streams through it, its box and centroid stay at the edge, so on the ground it travels
    # with the camera
    hist = telemetry(1_000_000, drift_east_mps=3.0)

    def feed(gate: DetectionGate) -> int:
        n = 0
        for k in range(100):
            t = 10_000 * k + 5_000
            d = Detection(t, (337.0, 125.0, 344.0, 135.0), (340.5, 130.0), 50, 3, 0.5, 1)
            n += len(gate.process([d], None, t + 5_000))
        return n

    gate = DetectionGate(CFG, SENSOR, GroundFrame(GEO, hist))
    assert feed(gate) == 0
    # (the first 100 ms give no camera speed yet: a fifth of its 0.5 s window)
    assert gate.stats.dropped["gate_at_border"] >= 90
    # THEN without the border rule its 'travel' passes the ground check
    off = DetectionGate(dataclasses.replace(CFG, border_margin_px=0.0), SENSOR,
                        GroundFrame(GEO, hist))
    assert feed(off) > 50
    # ... and with the camera still the rule does not run (a walker entering the view)
    still = DetectionGate(CFG, SENSOR, GroundFrame(GEO, telemetry(1_000_000, 0.0)))
    feed(still)
    assert still.stats.dropped.get("gate_at_border", 0) == 0


def test_walker_leaving_the_view_under_ego_motion_stays_reported() -> None:
    # GIVEN a patrol at 3 m/s east and a walker going north at 1.5 m/s: the camera overtakes
    # it, so it drifts to the image's edge and out
    hist = telemetry(4_000_000, drift_east_mps=3.0)
    gate = DetectionGate(CFG, SENSOR, GroundFrame(GEO, hist))
    reported_at_edge = 0
    for k in range(400):
        t = 10_000 * k + 5_000
        u, v = pixel_of(hist, t, 0.0, 0.015 * k)
        box = (u - 4, v - 5, u + 4, v + 5)
        if box[0] < 0 or box[2] > 346 or box[1] < 0 or box[3] > 260:
            break
        d = Detection(t, box, (u, v), 50, 3, 0.5, 1)
        out = gate.process([d], None, t + 5_000)
        if gate._at_border(box):
            reported_at_edge += len(out)
    # THEN it reached the edge after it had passed the ground check inside: still reported
    assert reported_at_edge >= 5
    assert gate.stats.dropped.get("gate_at_border", 0) == 0


def test_ground_travel_faster_than_any_intruder_is_rejected() -> None:
    # GIVEN a hovering drone and two 'objects' crossing the ground east: one at 40 m/s (a
    # background group hopping between texture patches), one at 10 m/s (a fast car)
    hist = telemetry(1_000_000, drift_east_mps=0.0)
    fast = DetectionGate(CFG, SENSOR, GroundFrame(GEO, hist))
    n_fast, _ = run(fast, hist, [(-6.0 + 0.4 * k, 0.0) for k in range(30)])
    car = DetectionGate(CFG, SENSOR, GroundFrame(GEO, hist))
    n_car, _ = run(car, hist, [(-6.0 + 0.1 * k, 0.0) for k in range(30)])
    # THEN the first is never reported (max_ground_speed_mps 25), the car is
    assert n_fast == 0 and fast.stats.dropped["gate_too_fast"] > 20
    assert n_car > 20


def test_slow_walker_passes_the_default_travel_bar_and_verdicts_say_why() -> None:
    # GIVEN the default travel bar and snr (only persistence and corner support relaxed) and
    # a walker creeping at 0.65 m/s along a clean line (centroid scatter 1 cm)
    cfg = dataclasses.replace(load_config().detection, min_persistence_us=0, min_hits=1,
                              min_corner_tracks=0)
    hist = telemetry(1_000_000, drift_east_mps=0.0)
    rng = np.random.default_rng(2)
    path = [(0.65 * 0.01 * k + float(rng.normal(0, 0.01)), float(rng.normal(0, 0.01)))
            for k in range(100)]
    gate = DetectionGate(cfg, SENSOR, GroundFrame(GEO, hist))
    reported, _ = run(gate, hist, path)
    # THEN it is reported once its 500 ms window nets 0.3 m (~46 packages), not before, and
    # the gate's per-group verdicts name the reason of the last package
    assert 45 <= reported <= 58
    assert [r for _, r, _ in gate.last_verdicts] == ["reported"]
    early = DetectionGate(cfg, SENSOR, GroundFrame(GEO, hist))
    run(early, hist, path[:30])
    assert [r for _, r, _ in early.last_verdicts] == ["gate_static_ground"]
    assert early.last_verdicts[0][2].travel_m < cfg.min_ground_travel_m


def test_clutter_map_forgets_the_deaths_it_no_longer_counts() -> None:
    # GIVEN the clutter map on, and 10,000 static objects dying 0.1 s apart, each in a new
    # 1 m cell along a survey line (a drone flying on: no cell is ever asked about again)
    from payload.clustering._gate_motion import MotionCheck, MotionState

    cfg = dataclasses.replace(CFG, clutter_min_deaths=2, clutter_memory_us=5_000_000,
                              clutter_cell_m=1.0)
    check = MotionCheck(cfg, None, 0.1)
    for k in range(10_000):
        check.note_death(MotionState(birth_m=(k * 1.0 + 0.5, 0.5)), k * 100_000)
    # THEN it holds the cells of the last memory (plus what a late count may still need
    # and one sweep period): 50 deaths a memory, not one per death of the flight
    keep_us = cfg.clutter_memory_us + max(cfg.object_timeout_us, cfg.hold_us)
    assert len(check._clutter) <= (keep_us + cfg.clutter_memory_us) // 100_000 + 1
    # and counts as before: the newest cell and its two neighbours along the line
    now = 9_999 * 100_000
    assert check._clutter_count((9_999.5, 0.5), now) == 2
    assert check._clutter_count((9_999.5 - 60, 0.5), now) == 0  # older than the memory
