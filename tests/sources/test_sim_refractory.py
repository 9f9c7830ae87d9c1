"""The simulator's refractory period holds for every event of a pixel, noise included."""

from __future__ import annotations

import math

import numpy as np
import pytest

from payload.config.schema import SimConfig
from payload.records import Lighting
from payload.sources.sim import SimSource
from payload.sources.sim import _kernels as K

SMALL = dict(width_px=128, height_px=96, focal_px=120.0, ground_tile_px=1024)


def ref_noise_events(cand_pix, cand_t, cand_u, n_shot, last0, illum, rate_day, rate_night,
                     rate_cand, log_span, refr, dvs_pix, dvs_t):
    """Plain-Python ``noise_events``: indices of the kept candidates, in candidate order."""
    thinned = []
    for k in range(len(cand_pix)):
        if k < n_shot:
            e = float(illum[cand_pix[k]])
            f = 1.0 if e <= 0 else min(max(math.log(1.0 / e) / log_span, 0.0), 1.0)
            if cand_u[k] * rate_cand >= rate_day + (rate_night - rate_day) * f:
                continue
        thinned.append(k)
    kept: list[int] = []
    for k in sorted(thinned, key=lambda k: (int(cand_t[k]), k)):
        i, t = int(cand_pix[k]), int(cand_t[k])
        others = [int(last0[k])]
        others += [int(d) for p, d in zip(dvs_pix, dvs_t, strict=True) if p == i]
        others += [int(cand_t[j]) for j in kept if cand_pix[j] == i]
        if all(abs(t - o) >= refr for o in others):
            kept.append(k)
    return sorted(kept)


@pytest.mark.parametrize("seed", range(6))
def test_noise_events_matches_reference(seed: int) -> None:
    rng = np.random.default_rng(seed)
    w, h = 7, 5
    n_pix = w * h
    t0, dt, refr = 10_000, 5000, 500
    illum = rng.choice([1.0, 1.0 / 300, 0.05], n_pix).astype(np.float32)
    last_t = np.where(rng.random(n_pix) < 0.5, t0 - rng.integers(1, 2000, n_pix),
                      -(10**12)).astype(np.int64)
    # this step's DVS events (per pixel in time order), already in the output buffers
    n_dvs = 25
    d_pix = rng.integers(0, n_pix, n_dvs)
    d_t = np.sort(t0 + rng.integers(0, dt, n_dvs))
    cap = n_dvs + 200
    out = [np.empty(cap, np.int64), np.empty(cap, np.int16), np.empty(cap, np.int16),
           np.empty(cap, np.uint8), np.empty(cap, np.int32)]
    out[0][:n_dvs] = d_t
    out[1][:n_dvs] = d_pix % w
    out[2][:n_dvs] = d_pix // w
    last0 = last_t.copy()
    for p, t in zip(d_pix, d_t, strict=True):
        last_t[p] = max(last_t[p], t)  # as the DVS pass leaves it
    n_c, n_shot = 120, 90
    cand_pix = rng.integers(0, 12, n_c).astype(np.int64)  # few pixels: many conflicts
    cand_t = t0 + rng.integers(0, dt, n_c)
    cand_p = rng.integers(0, 2, n_c).astype(np.uint8)
    cand_u = rng.random(n_c)
    mark = np.zeros(n_pix, np.int32)
    expect = ref_noise_events(cand_pix, cand_t, cand_u, n_shot, last0[cand_pix], illum, 0.2,
                              4.0, 4.0, math.log(300), refr, d_pix, d_t)
    last_before = last_t.copy()
    n = K.noise_events(cand_pix, cand_t, cand_p, cand_u, n_shot, last0[cand_pix], illum, 0.2,
                       4.0, 4.0, 1.0, math.log(300), last_t, refr, w, *out, 0, n_dvs, mark)
    assert n == n_dvs + len(expect)
    assert 0 < len(expect) < n_c
    np.testing.assert_array_equal(out[0][n_dvs:n], cand_t[expect])
    np.testing.assert_array_equal(out[1][n_dvs:n], cand_pix[expect] % w)
    np.testing.assert_array_equal(out[2][n_dvs:n], cand_pix[expect] // w)
    np.testing.assert_array_equal(out[3][n_dvs:n], cand_p[expect])
    assert (out[4][n_dvs:n] == -1).all()
    assert not mark.any()  # the scratch is left zero
    want_last = last_before.copy()
    for k in expect:
        want_last[cand_pix[k]] = max(want_last[cand_pix[k]], cand_t[k])
    np.testing.assert_array_equal(last_t, want_last)


def min_interval_per_pixel(cfg: SimConfig) -> int:
    ev = np.concatenate([b.events for b in SimSource(cfg)])
    pix = ev["y"].astype(np.int64) * cfg.width_px + ev["x"]
    o = np.lexsort((ev["t"], pix))
    same = pix[o][1:] == pix[o][:-1]
    return int(np.diff(ev["t"][o])[same].min())


def test_no_pixel_fires_twice_within_the_refractory_period() -> None:
    # Hot pixels (200 Hz: about one candidate per 5 ms step, drawn in random order) and
    # night shot noise next to the DVS events of the same step. The old noise step compared
    # a candidate with its pixel's latest event only: two events in the same µs here.
    cfg = SimConfig(duration_s=0.3, lighting=Lighting.NIGHT, hot_pixel_fraction=0.01, **SMALL)
    assert min_interval_per_pixel(cfg) >= cfg.refractory_us
    day = SimConfig(duration_s=0.3, hot_pixel_fraction=0.01, refractory_us=2000, **SMALL)
    assert min_interval_per_pixel(day) >= day.refractory_us
