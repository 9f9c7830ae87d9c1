"""The APM's ground-cell kernels against plain-Python twins."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from payload.apm import _kernels as K
from payload.config.schema import GeolocationConfig
from payload.geolocation import Geolocator, TelemetryHistory
from payload.records import CameraModel, TelemetrySample

CAM = CameraModel(346, 260, 324.0, 324.0, 173.0, 130.0, (-0.1, 0.02, 0.0, 0.0, 0.0),
                  (0.0, 0.0, 0.0))


@settings(max_examples=25, deadline=None)
@given(roll=st.floats(-0.3, 0.3), pitch=st.floats(-0.3, 0.3), yaw=st.floats(-3.1, 3.1),
       alt=st.floats(5.0, 80.0), cell_m=st.floats(0.1, 1.0))
def test_ground_cells_match_the_geolocator(roll, pitch, yaw, alt, cell_m):
    # GIVEN a camera at some pose and a grid of image points
    geo = Geolocator(GeolocationConfig(max_off_nadir_deg=60.0), CAM, (37.0, -6.0))
    tel = TelemetrySample(0, 37.0001, -6.0002, alt, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), roll,
                          pitch, yaw)
    pose = TelemetryHistory([tel]).pose_at(0)
    assert pose is not None
    uu, vv = np.meshgrid(np.linspace(0.5, 345.5, 12), np.linspace(0.5, 259.5, 9))
    n_xy = geo.normalised(np.stack([uu.ravel(), vv.ravel()], axis=1))
    R, east, north = geo.camera_in_world(pose)
    slot = np.empty(len(n_xy), np.int64)
    key = np.empty(len(n_xy), np.int64)
    # WHEN the kernel puts them in ground cells of a 2^5 x 2^6 toroidal grid
    n = K.ground_cells(n_xy, np.ascontiguousarray(R), east, north, alt,
                       geo.cos_max_off_nadir, cell_m, 5, 6, slot, key)
    # THEN each is the cell of the geolocator's ground point, or no cell where it has none
    pts = np.stack([uu.ravel(), vv.ravel()], axis=1)
    g = np.array([geo.ground_point(u, v, pose, 0.0) or (np.nan, np.nan) for u, v in pts])
    ok = np.isfinite(g[:, 0])
    assert n == int(ok.sum())
    gx = np.floor(g[ok, 0] / cell_m).astype(np.int64)
    gy = np.floor(g[ok, 1] / cell_m).astype(np.int64)
    # a point exactly on a cell border may round either way: compare off the borders
    on = (np.abs(g[ok, 0] / cell_m - np.round(g[ok, 0] / cell_m)) > 1e-9) & \
         (np.abs(g[ok, 1] / cell_m - np.round(g[ok, 1] / cell_m)) > 1e-9)
    assert np.array_equal(key[ok][on], (gx * 4294967296 + gy)[on])
    assert np.array_equal(slot[ok][on], ((gy % 32) * 64 + gx % 64)[on])
    assert np.all(slot[~ok] == -1) and np.all(key[~ok] == K.NO_CELL)


def _ref_update(slot, key, windowed, scale, prior, now, tau_us, min_tau_us, s_g, tag, t_first,
                t_last, bar, scene, gain, ratio, fraction):
    for k in range(len(slot)):
        j = slot[k]
        if j < 0:
            continue
        w = windowed[k] * scale
        if tag[j] != key[k]:
            tag[j], s_g[j], t_first[j], t_last[j] = key[k], prior[k], now, now
            continue
        span = now - t_last[j]
        if span <= 0:
            continue
        tau = min(tau_us, max(now - t_first[j], min_tau_us, span))
        a = 1.0 - math.exp(-span / tau)
        if fraction < 1.0 and w > ratio * max(scene, gain * bar[k]):
            a *= fraction  # selective update: a cell above the filter's bar learns slowly
        s_g[j] += a * (w - s_g[j])
        t_last[j] = now


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**31 - 1))
def test_ground_average_update_and_gather_match_reference(seed):
    # GIVEN image cells mapped (some to one shared cell, some to none) over several samples,
    # the camera moving so that cells enter, repeat and take over slots
    rng = np.random.default_rng(seed)
    n_img, n_slots = 40, 16
    state = [np.zeros(n_slots), np.full(n_slots, K.NO_CELL, np.int64),
             np.zeros(n_slots, np.int64), np.zeros(n_slots, np.int64)]
    ref = [a.copy() for a in state]
    for step in range(6):
        cells = rng.integers(0, 30, n_img) + step  # cell ids drift with the camera
        key = cells.astype(np.int64) * 4294967296 + 7
        slot = (cells % n_slots).astype(np.int64)
        slot[rng.random(n_img) < 0.1] = -1
        key[slot < 0] = K.NO_CELL
        windowed = rng.random(n_img) * 10
        prior = rng.random(n_img) * 3
        now = 10_000 * (step + 1) + int(rng.integers(0, 5_000))
        bar = rng.random(n_img) * 3
        sel = (bar, 1.0, 2.0, 1.0, 0.25 if step % 2 else 1.0)  # selective on odd steps
        K.update_ground(slot, key, windowed, 0.5, prior, now, 2_000_000, 20_000, *state, *sel)
        _ref_update(slot, key, windowed, 0.5, prior, now, 2_000_000, 20_000, *ref, *sel)
        for a, b in zip(state, ref, strict=True):
            np.testing.assert_allclose(a, b, rtol=1e-12)
        # WHEN gathered back for the image cells, THEN known cells give the larger of their
        # average and the fallback, the rest the fallback
        fallback = rng.random(n_img)
        out = np.empty(n_img)
        n = K.gather_ground(slot, key, state[0], state[1], fallback, out)
        known = (slot >= 0) & (state[1][np.maximum(slot, 0)] == key)
        assert n == int(known.sum())
        np.testing.assert_array_equal(out[known], np.maximum(state[0][slot[known]],
                                                             fallback[known]))
        np.testing.assert_array_equal(out[~known], fallback[~known])
