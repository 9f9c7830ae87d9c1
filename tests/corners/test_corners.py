"""eFAST and Arc* on an L-shaped edge sweeping diagonally: corners at its corner only."""

from __future__ import annotations

import numpy as np
import pytest

from payload.config import load_config
from payload.config.schema import CornerConfig, CornerMethod
from payload.corners import ArcStarDetector, EFastDetector, make_detector
from payload.corners.base import CIRCLE3, CIRCLE4, SAE_EMPTY_US
from payload.errors import ConfigError
from payload.events import EventBatch, Sensor, make_events
from tests.kernels import ref_detection as ref

N = 100
STEP_US = 1000


def l_edge_events(seed: int = 0):
    """Region x <= 20+s, y <= 20+s growing one px per ms: its front is an L whose corner
    runs along the diagonal; each newly covered pixel fires once (jitter < 100 µs)."""
    rng = np.random.default_rng(seed)
    a, b = np.meshgrid(np.arange(N), np.arange(N), indexing="xy")
    a, b = a.ravel(), b.ravel()
    step = np.maximum(a - 20, b - 20)
    sel = (a <= 80) & (b <= 80) & (step > 0)
    t = step[sel] * STEP_US + rng.integers(0, 100, sel.sum())
    o = np.argsort(t, kind="stable")
    return make_events(t[o], a[sel][o], b[sel][o], np.ones(o.size))


@pytest.mark.parametrize("det_cls", [EFastDetector, ArcStarDetector])
def test_l_edge_gives_corners_at_its_corner_only(det_cls):
    ev = l_edge_events()
    det = det_cls(Sensor(N, N))
    out = det.process(EventBatch(ev, Sensor(N, N), 0, int(ev["t"][-1]) + 1))
    # the corner pixel is (20+s, 20+s) at step s; from step 8 the SAE behind the front is full
    s = ev["t"] // STEP_US
    near = (np.abs(ev["x"] - (20 + s)) <= 2) & (np.abs(ev["y"] - (20 + s)) <= 2)
    late = s >= 8
    is_c = np.isin(ev["t"], out.events["t"]) & np.isin(ev["x"], out.events["x"])
    mask = det_cls(Sensor(N, N)).mask(EventBatch(ev, Sensor(N, N), 0, int(ev["t"][-1]) + 1))
    assert mask.sum() == len(out)
    assert is_c[mask].all()
    assert mask[near & late].mean() > 0.6
    assert mask[~near & late].mean() < 0.01
    assert det.stats.events_in == len(ev) and det.stats.events_out == len(out)


def test_efast_kernel_matches_definition_on_l_edge():
    ev = l_edge_events(3)
    sae = np.full((2, N, N), SAE_EMPTY_US, np.int64)
    got = EFastDetector(Sensor(N, N)).mask(EventBatch(ev, Sensor(N, N), 0, int(ev["t"][-1]) + 1))
    want = ref.efast(ev["t"], ev["x"], ev["y"], ev["p"], sae, CIRCLE3, CIRCLE4)
    assert want.sum() > 100
    np.testing.assert_array_equal(got, want)


def test_arc_star_refractory_blocks_repeats_within_50ms():
    # GIVEN the same pixel firing ON at 0, 10 ms and 60 ms, WHEN Arc* filters, THEN only the
    # 10 ms spike is blocked from the SAE (range is µs: 50 ms = 50_000)
    det = ArcStarDetector(Sensor(20, 20), refractory_us=50_000)
    ev = make_events([0, 10_000, 70_000], [10, 10, 10], [10, 10, 10], [1, 1, 1])
    det.mask(EventBatch(ev, Sensor(20, 20), 0, 70_001))
    assert det._sae[1, 10, 10] == 70_000
    det2 = ArcStarDetector(Sensor(20, 20), refractory_us=50_000)
    det2.mask(EventBatch(ev[:2], Sensor(20, 20), 0, 10_001))
    assert det2._sae[1, 10, 10] == 0


def test_make_detector_selects_method():
    s = Sensor(64, 48)
    assert isinstance(make_detector(CornerConfig(), s), EFastDetector)
    assert isinstance(make_detector(CornerConfig(method=CornerMethod.ARC_STAR), s), ArcStarDetector)


@pytest.mark.parametrize("override", ["corners.method=harris", "corners.refractory_us=-1",
                                      "corners.accept_majority_arcs=1", "corners.radius=3"])
def test_params(override):
    with pytest.raises(ConfigError) as err:
        load_config(overrides=[override])
    assert err.value.key == override.split("=")[0]
