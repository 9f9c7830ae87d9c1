"""The detection gate's polarity check: an illumination edge (one polarity) is held back,
a solid object (both polarities) and a small one-sided walker at night are reported."""

from __future__ import annotations

import dataclasses

import numpy as np

from payload.clustering.gate import DetectionGate
from payload.config import load_config
from payload.detection import Detection
from payload.events import Sensor, make_events

SENSOR = Sensor(346, 260)
# image space, no corner support, confirm at once: only the polarity rule is under test
# (its local twin, the light-edge rule, has its own tests: off here)
CFG = dataclasses.replace(load_config().detection, image_min_travel_m=0.0,
                          max_light_edge_share=1.0, min_corner_tracks=0,
                          min_persistence_us=0, min_hits=1, min_travel_px=0.0,
                          min_support_events=0)


def _events_in(box: tuple[float, float, float, float], n_on: int, n_off: int, t_us: int,
               rng: np.random.Generator) -> np.ndarray:
    x0, y0, x1, y1 = box
    n = n_on + n_off
    return make_events(np.full(n, t_us), rng.integers(int(x0), int(x1), n),
                       rng.integers(int(y0), int(y1), n), np.r_[np.ones(n_on), np.zeros(n_off)])


def _run(gate: DetectionGate, size_px: float, on: int, off: int, packages: int = 20
         ) -> list[int]:
    """A box of ``size_px`` moving 1 px per 10 ms package with ``on``/``off`` events in it;
    the number reported per package."""
    rng = np.random.default_rng(3)
    out = []
    for k in range(packages):
        t = 10_000 * (k + 1)
        box = (50.0 + k, 50.0, 50.0 + k + size_px, 50.0 + size_px)
        d = Detection(t, box, ((box[0] + box[2]) / 2, (box[1] + box[3]) / 2), on + off, 0,
                      0.5, 1)
        out.append(len(gate.process([d], None, t, _events_in(box, on, off, t, rng))))
    return out


def test_large_one_polarity_object_is_held_back_and_counted() -> None:
    # GIVEN a 60 px (3.7 m at 20 m) box whose events are 95 % ON: a light pool's rim
    gate = DetectionGate(CFG, SENSOR)
    out = _run(gate, 60, 190, 10)
    # THEN it is never reported, and every package's drop is counted
    assert sum(out) == 0
    assert gate.stats.dropped["gate_one_polarity"] == 20


def test_large_object_with_both_polarities_is_reported() -> None:
    gate = DetectionGate(CFG, SENSOR)
    assert _run(gate, 60, 110, 90) == [1] * 20
    assert gate.stats.dropped.get("gate_one_polarity", 0) == 0


def test_person_sized_one_sided_object_is_reported() -> None:
    # a lit walker at night: mostly ON, but person-sized (16 px ~ 1 m)
    gate = DetectionGate(CFG, SENSOR)
    assert _run(gate, 16, 17, 3) == [1] * 20


def test_few_one_sided_events_are_not_significant() -> None:
    # 5 ON, 0 OFF: imbalance 1 but |ON - OFF| / sqrt(n) = 2.2 < polarity_min_z (5)
    gate = DetectionGate(CFG, SENSOR)
    assert _run(gate, 60, 5, 0, packages=1) == [1]


def test_imbalance_one_turns_the_check_off_and_no_events_skip_it() -> None:
    gate = DetectionGate(dataclasses.replace(CFG, max_polarity_imbalance=1.0), SENSOR)
    assert _run(gate, 60, 200, 0) == [1] * 20
    gate = DetectionGate(CFG, SENSOR)
    d = Detection(10_000, (50.0, 50.0, 110.0, 110.0), (80.0, 80.0), 200, 0, 0.5, 1)
    assert len(gate.process([d], None, 10_000)) == 1  # no events given: no polarity check


def test_counts_decay_so_an_object_can_recover() -> None:
    # an object one-sided for 0.2 s, then balanced: reported again once the decayed ON
    # excess no longer dominates (a 100 ms time constant here)
    cfg = dataclasses.replace(CFG, polarity_window_us=100_000)
    gate = DetectionGate(cfg, SENSOR)
    rng = np.random.default_rng(5)
    reported = []
    for k in range(80):
        t = 10_000 * (k + 1)
        box = (50.0 + k, 50.0, 110.0 + k, 110.0)
        on, off = (190, 10) if k < 20 else (100, 100)
        d = Detection(t, box, (80.0 + k, 80.0), on + off, 0, 0.5, 1)
        reported.append(len(gate.process([d], None, t, _events_in(box, on, off, t, rng))))
    assert sum(reported[:20]) == 0
    assert reported[-20:] == [1] * 20
