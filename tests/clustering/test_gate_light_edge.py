"""The gate's light-edge rule on constructed events with known answers: a one-polarity sweep
over a large area (a light pool's rim) is held back at any size, a moving object with a
leading and a trailing edge is reported, sparse windows never count."""

from __future__ import annotations

import dataclasses

import numpy as np

from payload.clustering._gate_rules import LightEdgeMap
from payload.clustering.gate import DetectionGate
from payload.config import load_config
from payload.detection import Detection
from payload.events import Sensor, make_events

SENSOR = Sensor(346, 260)
CFG = dataclasses.replace(load_config().detection, min_corner_tracks=0, min_persistence_us=0,
                          min_hits=1, image_min_travel_m=0.0, max_light_edge_share=0.5)


def _block(x0: int, y0: int, w: int, h: int, on_share: float, n: int, t_us: int,
           seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    x = rng.integers(x0, x0 + w, n)
    y = rng.integers(y0, y0 + h, n)
    p = (rng.random(n) < on_share).astype(np.uint8)
    return make_events(np.full(n, t_us), x, y, p)


def test_map_marks_one_sided_areas_and_not_mixed_or_sparse_ones() -> None:
    m = LightEdgeMap(346, 260, 4, 5, 30_000, 0.8, 10.0)
    rim = _block(20, 20, 60, 60, 1.0, 3_000, 10_000, seed=1)  # all ON over 60 px
    body = _block(200, 100, 16, 16, 0.5, 600, 10_000, seed=2)  # both polarities
    sparse = _block(300, 200, 40, 40, 1.0, 5, 10_000, seed=3)  # 5 ON events
    ev = np.concatenate([rim, body, sparse])
    m.update(ev["x"], ev["y"], ev["p"], 10_000)
    edge_rim, n_rim = m.edge_counts((20, 20, 80, 80))
    assert n_rim == 3_000 and edge_rim == 3_000
    assert m.edge_counts((200, 100, 216, 116)) == (0, 600)
    assert m.edge_counts((300, 200, 340, 240)) == (0, 5)
    # the counts decay: 10 tau later the rim's cells hold too few events to be an edge
    empty = ev[:0]
    m.update(empty["x"], empty["y"], empty["p"], 310_000)
    assert m.edge_counts((20, 20, 80, 80)) == (0, 0)
    assert not m.edge_cells().any()


def _feed(gate: DetectionGate, box: tuple[int, int, int, int], on_share: float,
          packages: int) -> int:
    x0, y0, x1, y1 = box
    reported = 0
    for k in range(packages):
        t = 10_000 * (k + 1)
        ev = _block(x0, y0, x1 - x0, y1 - y0, on_share, 400, t - 5_000, seed=k)
        d = Detection(t - 5_000, (float(x0), float(y0), float(x1), float(y1)),
                      ((x0 + x1) / 2, (y0 + y1) / 2), len(ev), 3, 0.5, 1)
        reported += len(gate.process([d], None, t, ev))
    return reported


def test_gate_holds_back_a_one_sided_object_of_any_size() -> None:
    # GIVEN a person-sized blob that fires ON only over its whole neighbourhood (a small
    # light spot): the size-bound polarity rule would let it through
    gate = DetectionGate(CFG, SENSOR)
    assert _feed(gate, (100, 100, 116, 116), 1.0, 30) <= 2
    assert gate.stats.dropped["gate_light_edge"] >= 28
    # ... a mixed one is reported every package
    gate = DetectionGate(CFG, SENSOR)
    assert _feed(gate, (100, 100, 116, 116), 0.5, 30) == 30
    # ... and with the share at 1 the rule is off
    off = DetectionGate(dataclasses.replace(CFG, max_light_edge_share=1.0), SENSOR)
    assert _feed(off, (100, 100, 116, 116), 1.0, 30) == 30


def test_local_window_sums_match_a_brute_force_count() -> None:
    # GIVEN random decayed ON / OFF cell counts with one-sided patches
    rng = np.random.default_rng(5)
    m = LightEdgeMap(120, 80, 4, 2, 30_000, 0.6, 3.0)
    m._on[:] = rng.poisson(1.0, m._on.shape) * (rng.random(m._on.shape) < 0.7)
    m._off[:] = rng.poisson(1.0, m._off.shape) * (rng.random(m._off.shape) < 0.3)
    # THEN every cell's verdict is that of its clipped (2r + 1)^2 window counted cell by cell
    want = np.zeros_like(m._on, dtype=bool)
    for i in range(m.rows):
        for j in range(m.cols):
            sl = (slice(max(i - 2, 0), i + 3), slice(max(j - 2, 0), j + 3))
            on, off = m._on[sl].sum(), m._off[sl].sum()
            want[i, j] = on + off >= 3.0 and abs(on - off) > 0.6 * (on + off)
    assert 0 < want.sum() < want.size
    np.testing.assert_array_equal(m.edge_cells(), want)
    np.testing.assert_array_equal(m._edges_in(3, 9, 5, 17), want[3:9, 5:17])
