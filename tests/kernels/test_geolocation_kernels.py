"""The ray / ground-plane kernel agrees with its per-row numpy twin."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from payload.geolocation import _kernels as k
from payload.geolocation.frames import rot_body_cam
from tests.kernels import ref_geolocation as ref


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), rows=st.integers(0, 40),
       max_off_nadir_deg=st.floats(10.0, 89.0))
def test_intersect_rows_matches_reference(seed, rows, max_off_nadir_deg):
    # GIVEN random rays (image points across a wide lens, tilted mounts, attitudes up to
    # 60 deg so some rays are too flat or point up) and planes above and below the camera
    rng = np.random.default_rng(seed)
    n = rng.uniform(-1.5, 1.5, (rows, 2))
    rpy = rng.uniform(-1.0, 1.0, (rows, 3)) * np.array([1.0, 1.0, math.pi])
    R_bc = rot_body_cam(tuple(rng.uniform(-0.5, 0.5, 3)))
    alt = rng.uniform(-5.0, 120.0, rows)
    h = rng.uniform(0.0, 3.0, rows)
    cos_max = math.cos(math.radians(max_off_nadir_deg))
    e0, n0 = rng.uniform(-500, 500, 2)
    got, want = np.full((rows, 2), 7.0), np.full((rows, 2), 7.0)
    # WHEN both compute the ground points
    k.intersect_rows(n, rpy, R_bc, e0, n0, alt, h, cos_max, got)
    ref.intersect_rows(n, rpy, R_bc, e0, n0, alt, h, cos_max, want)
    # THEN they agree to rounding, misses (nan) included
    np.testing.assert_array_equal(np.isnan(got), np.isnan(want))
    np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-9)


def test_nadir_ray_from_30_m_lands_below_the_camera():
    out = np.empty((2, 2))
    k.intersect_rows(np.zeros((2, 2)), np.zeros((2, 3)), rot_body_cam((0.0, 0.0, 0.0)),
                     10.0, -4.0, np.array([30.0, 30.0]), np.array([1.7, 31.0]), 0.1, out)
    np.testing.assert_allclose(out[0], [10.0, -4.0])
    assert np.isnan(out[1]).all()  # the plane above the camera is never reached
