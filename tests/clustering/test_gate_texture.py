"""The gate's texture rule on constructed inputs with known answers: an object whose corner
tracks move with its box is reported, a box sliding over corners that stay in place (a light
pool over the ground's texture) is held back; track speeds agree with a plain-Python
reference."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from payload.clustering._gate_texture import TextureMotion, TrackOrigins
from payload.clustering.gate import DetectionGate
from payload.config import load_config
from payload.cornertracks import TRACK_DTYPE
from payload.detection import Detection
from payload.events import Sensor

SENSOR = Sensor(346, 260)
CFG = dataclasses.replace(load_config().detection, min_corner_tracks=0, min_persistence_us=0,
                          min_hits=1, image_min_travel_m=0.0, max_light_edge_share=1.0,
                          max_polarity_imbalance=1.0, min_texture_speed_ratio=0.5,
                          texture_min_samples=10)


def _tracks(ids: list[int], xy: list[tuple[float, float]], t_us: int) -> np.ndarray:
    a = np.zeros(len(ids), TRACK_DTYPE)
    a["id"] = ids
    a["x"] = [round(x) for x, _ in xy]
    a["y"] = [round(y) for _, y in xy]
    a["t_last_us"] = t_us
    a["n_updates"] = 5
    return a


def test_origins_give_each_track_its_mean_speed_and_forget_dead_ones() -> None:
    o = TrackOrigins()
    sp = o.speeds_px_s(np.array([7, 3]), np.array([10, 50]), np.array([10, 50]),
                       np.array([1_000, 1_000]), 20_000)
    assert np.isnan(sp).all()  # just born
    # 50 ms later: track 7 moved 5 px (100 px/s), 3 stayed, 9 is new, and out of order
    sp = o.speeds_px_s(np.array([9, 3, 7]), np.array([0, 50, 13]), np.array([0, 50, 14]),
                       np.array([51_000, 51_000, 51_000]), 20_000)
    assert np.isnan(sp[0]) and sp[1] == 0.0 and math.isclose(sp[2], 100.0)
    # track 3 died: it is forgotten, the table holds the snapshot's ids only
    o.speeds_px_s(np.array([7, 9]), np.array([13, 0]), np.array([14, 0]),
                  np.array([61_000, 61_000]), 20_000)
    assert o.ids.tolist() == [7, 9]


@settings(max_examples=60, deadline=None)
@given(st.lists(st.lists(st.tuples(st.integers(0, 30), st.integers(0, 99), st.integers(0, 99)),
                         max_size=12, unique_by=lambda r: r[0]),
                min_size=1, max_size=8))
def test_origins_agree_with_a_plain_python_reference(snapshots: list) -> None:
    o = TrackOrigins()
    ref: dict[int, tuple[int, int, int]] = {}
    for k, snap in enumerate(snapshots):
        t = 10_000 * (k + 1)
        ids = np.array([r[0] for r in snap], np.int64)
        got = o.speeds_px_s(ids, np.array([r[1] for r in snap]), np.array([r[2] for r in snap]),
                            np.full(len(snap), t), 15_000)
        ref = {i: ref.get(i, (t, x, y)) for i, x, y in snap}
        for (i, x, y), g in zip(snap, got.tolist(), strict=True):
            t0, x0, y0 = ref[i]
            if t - t0 >= 15_000:
                assert math.isclose(g, math.hypot(x - x0, y - y0) / (t - t0) * 1e6)
            else:
                assert math.isnan(g)


def test_decayed_sums_judge_only_after_enough_samples() -> None:
    tm = TextureMotion(1_000_000)
    for k in range(9):
        tm.add(5.0, 100.0, 10_000 * k)
    assert not tm.static_texture(0.5, 10)
    tm.add(5.0, 100.0, 100_000)
    assert tm.static_texture(0.5, 10)
    assert not tm.static_texture(0.04, 10)


def _fly(gate: DetectionGate, texture_moves: bool, packages: int = 40) -> int:
    """A 16 px box moving right at 200 px/s with four corner tracks inside it: carried along
    (an intruder) or fixed at the pixels where the box first was (the ground under a light
    pool, refreshed by the pool as it passes)."""
    reported = 0
    for k in range(packages):
        t = 10_000 * (k + 1)
        x0 = 100.0 + 2.0 * k
        box = (x0, 100.0, x0 + 16.0, 116.0)
        corners = [(4.0, 4.0), (12.0, 4.0), (4.0, 12.0), (12.0, 12.0)]
        if texture_moves:
            xy = [(x0 + a, 100.0 + b) for a, b in corners]
            ids = [1, 2, 3, 4]
        else:
            # static ground corners under the box: each lives while the box covers it
            xs = range(int(x0) // 8 * 8, int(x0) + 16, 8)
            xy = [(float(x) + 1.0, 100.0 + b) for x in xs for b in (4.0, 12.0)]
            ids = [x * 10 + int(b) for x in xs for b in (4, 12)]
        d = Detection(t - 5_000, box, (x0 + 8.0, 108.0), 200, 4, 0.5, 1)
        reported += len(gate.process([d], _tracks(ids, xy, t - 5_000), t, None))
    return reported


def test_gate_reports_an_object_whose_texture_moves_with_it() -> None:
    gate = DetectionGate(CFG, SENSOR)
    assert _fly(gate, texture_moves=True) == 40
    assert gate.stats.dropped.get("gate_static_texture", 0) == 0


def test_gate_holds_back_a_box_sliding_over_static_texture() -> None:
    gate = DetectionGate(CFG, SENSOR)
    n = _fly(gate, texture_moves=False)
    # judged once texture_min_samples sightings had both speeds (velocity needs 50 ms)
    assert n <= 20
    assert gate.stats.dropped["gate_static_texture"] >= 20
    # ... and with the ratio at 0 the rule is off
    off = DetectionGate(dataclasses.replace(CFG, min_texture_speed_ratio=0.0), SENSOR)
    assert _fly(off, texture_moves=False) == 40


def test_footprint_speed_is_the_vehicle_drift_and_the_rule_pauses_under_ego_motion() -> None:
    from payload.clustering.ground import GroundFrame
    from tests.clustering.test_gate_ground import GEO, telemetry

    # GIVEN a nadir camera drifting east at 3 m/s (a patrol) and one hovering (0.2 m/s)
    fast = GroundFrame(GEO, telemetry(1_000_000, 3.0))
    still = GroundFrame(GEO, telemetry(1_000_000, 0.2))
    # THEN the ground under the image centre moves at the vehicle's speed
    v = fast.footprint_speed_mps(800_000, 500_000, 173.0, 130.0)
    assert v is not None and math.isclose(v, 3.0, rel_tol=1e-6)
    # ... over the telemetry there is, and none below a fifth of the window (no failure)
    v = fast.footprint_speed_mps(200_000, 500_000, 173.0, 130.0)
    assert v is not None and math.isclose(v, 3.0, rel_tol=1e-6)
    assert fast.footprint_speed_mps(50_000, 500_000, 173.0, 130.0) is None
    assert fast.failures == 0
    # AND the static-texture box is held back under the still camera, not under the fast one
    # (its ground already moves in the image: the rule cannot tell)
    cfg = dataclasses.replace(CFG, min_ground_travel_m=0.0, min_travel_snr=0.0)
    held = DetectionGate(cfg, SENSOR, still)
    assert _fly(held, texture_moves=False, packages=80) < 60
    free = DetectionGate(cfg, SENSOR, fast)
    assert _fly(free, texture_moves=False, packages=80) == 80
    assert free.stats.dropped.get("gate_static_texture", 0) == 0
