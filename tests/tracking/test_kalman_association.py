"""Kalman helpers and Mahalanobis association against hand-computed answers."""

from __future__ import annotations

import numpy as np
import pytest

from payload.tracking import kalman as kf
from payload.tracking.association import assign, mahalanobis_cost
from tests.tracking.helpers import det


def test_white_acceleration_q_known_values() -> None:
    Q = kf.process_noise(0.1, 10.0)  # q^2 = 100
    assert Q[0, 0] == pytest.approx(100 * 0.1**4 / 4)
    assert Q[0, 2] == pytest.approx(100 * 0.1**3 / 2)
    assert Q[2, 2] == pytest.approx(100 * 0.1**2)
    assert Q[0, 1] == 0.0 and Q[0, 3] == 0.0


def test_measurement_noise_from_box_and_score() -> None:
    nm = kf.NoiseModel(q_px_s2=10.0, r_floor_px=1.0, r_box_fraction=0.1,
                       init_speed_sigma_px_s=50.0)
    R = nm.measurement_noise(det(0, 50, 50, size=20.0, score=1.0))
    assert np.allclose(R, np.diag([9.0, 9.0]))  # (1 + 0.1*20)^2
    R = nm.measurement_noise(det(0, 50, 50, size=20.0, score=0.25))
    assert np.allclose(R, np.diag([36.0, 36.0]))  # sigma doubled by 1/sqrt(0.25)


def test_pure_helpers_agree_with_filterpy_object() -> None:
    rng = np.random.default_rng(0)
    nm = kf.NoiseModel(50.0, 1.0, 0.1, 80.0)
    fac = kf.KalmanFilterFactory(nm)
    d0 = det(0, 100, 100)
    obj = fac.create_filter(d0)
    x, P = obj.x.copy(), obj.P.copy()
    for k in range(1, 30):
        d = det(k * 10_000, 100 + k + rng.normal(), 100 - 2 * k + rng.normal())
        fac.predict(obj, 0.01)
        x, P = kf.predict(x, P, 0.01, 50.0)
        fac.update(obj, d)
        x, P = kf.update(x, P, np.array(d.centroid_px), nm.measurement_noise(d))
        assert np.allclose(obj.x, x) and np.allclose(obj.P, P)


def test_static_target_posterior_variance_is_the_textbook_value() -> None:
    # n equal measurements of a static point with q -> 0: variance R/n
    x = np.zeros(4)
    P = np.diag([1e6, 1e6, 1e-12, 1e-12])
    R = np.diag([4.0, 4.0])
    for _ in range(10):
        x, P = kf.predict(x, P, 0.01, 1e-6)
        x, P = kf.update(x, P, np.array([3.0, -1.0]), R)
    assert P[0, 0] == pytest.approx(0.4, rel=1e-3)
    assert x[:2] == pytest.approx([3.0, -1.0], rel=1e-4)


def test_mahalanobis_cost_matches_direct_formula() -> None:
    rng = np.random.default_rng(1)
    pz = rng.normal(0, 10, (3, 2))
    A = rng.normal(0, 1, (3, 2, 2))
    pS = A @ A.transpose(0, 2, 1) + np.eye(2)
    dz = rng.normal(0, 10, (4, 2))
    dR = np.stack([np.eye(2) * (j + 1) for j in range(4)])
    c = mahalanobis_cost(pz, pS, dz, dR)
    for i in range(3):
        for j in range(4):
            y = dz[j] - pz[i]
            assert c[i, j] == pytest.approx(y @ np.linalg.inv(pS[i] + dR[j]) @ y)


def test_assign_is_optimal_and_respects_the_gate() -> None:
    # greedy would pair (0, 0) at cost 1 and leave track 1 with 50; optimal is 2 + 3
    cost = np.array([[1.0, 2.0], [3.0, 50.0], [100.0, 100.0]])
    a = assign(cost, gate=10.0)
    assert sorted(a.pairs) == [(0, 1), (1, 0)]
    assert a.unmatched_tracks == (2,)
    assert a.unmatched_detections == ()
    b = assign(np.array([[20.0, 5.0]]), gate=10.0)
    assert b.pairs == ((0, 1),) and b.unmatched_detections == (0,)
    assert list(b.in_some_gate) == [False, True]
