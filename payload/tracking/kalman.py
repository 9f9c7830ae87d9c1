"""Constant-velocity Kalman filter in image coordinates (textbook letters x, P, F, Q, R, H).

State ``x = (x, y, vx, vy)`` in px and px/s; measurement ``z = (x, y)`` px, the centroid of a
detection. Noise model:

- Process noise is white acceleration: between two updates ``dt`` s apart the target's image
  acceleration is a constant drawn from ``N(0, q^2)`` per axis, ``q`` in px/s^2
  (``Q = q^2 [[dt^4/4, dt^3/2], [dt^3/2, dt^2]]`` per axis, filterpy's
  ``Q_discrete_white_noise``). It covers both the target's own manoeuvres and the camera's
  ego-motion (turns, vibration), which a CV model in the image cannot separate.
- Measurement noise is per detection: a cluster centroid wanders inside its box as parts of
  the target fire, so its 1-sigma is a fraction of the box size plus a floor, inflated for
  weak detections: ``sigma = (floor_px + box_fraction * size_px) / sqrt(max(score, 0.1))``
  per axis (``size`` = box width for x, height for y).

Pure helpers (:func:`predict`, :func:`update`) and a factory that makes a filterpy
``KalmanFilter`` per track (norfair's filter-factory pattern).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from filterpy.common import Q_discrete_white_noise
from filterpy.kalman import KalmanFilter

from payload.detection import Detection

F64 = npt.NDArray[np.float64]

H = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0]])
_SCORE_FLOOR = 0.1  # a 0-score detection would get infinite noise


def transition(dt_s: float) -> F64:
    """``F`` of the constant-velocity model over ``dt_s`` seconds."""
    F = np.eye(4)
    F[0, 2] = F[1, 3] = dt_s
    return F


def process_noise(dt_s: float, q_px_s2: float) -> F64:
    """White-acceleration ``Q`` over ``dt_s`` s for acceleration std ``q_px_s2`` (px/s^2)."""
    Q: F64 = Q_discrete_white_noise(dim=2, dt=dt_s, var=q_px_s2 * q_px_s2, block_size=2,
                                    order_by_dim=False)
    return Q


@dataclass(frozen=True, slots=True)
class NoiseModel:
    """Parameters of the noise model (see the module docstring); units in the names."""

    q_px_s2: float
    r_floor_px: float
    r_box_fraction: float
    init_speed_sigma_px_s: float

    def __post_init__(self) -> None:
        for name in ("q_px_s2", "r_floor_px", "init_speed_sigma_px_s"):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")
        if self.r_box_fraction < 0.0:
            raise ValueError(f"r_box_fraction must be >= 0, got {self.r_box_fraction}")

    def measurement_noise(self, det: Detection) -> F64:
        """``R`` (px^2) of one detection."""
        # math.sqrt and a literal 2x2: the same IEEE values as np.sqrt / np.diag, without
        # numpy's per-call overhead (this runs per detection and per match every package)
        inflate = 1.0 / math.sqrt(max(det.score, _SCORE_FLOOR))
        sx = (self.r_floor_px + self.r_box_fraction * det.width_px) * inflate
        sy = (self.r_floor_px + self.r_box_fraction * det.height_px) * inflate
        return np.array([[sx * sx, 0.0], [0.0, sy * sy]])


def predict(x: F64, P: F64, dt_s: float, q_px_s2: float) -> tuple[F64, F64]:
    """Prior ``(x, P)`` after ``dt_s`` seconds (pure: inputs are not modified)."""
    F = transition(dt_s)
    return F @ x, F @ P @ F.T + process_noise(dt_s, q_px_s2)


def innovation(x: F64, P: F64, z: F64, R: F64) -> tuple[F64, F64]:
    """Residual ``y = z - H x`` (px) and its covariance ``S = H P H^T + R`` (px^2)."""
    return z - H @ x, H @ P @ H.T + R


def update(x: F64, P: F64, z: F64, R: F64) -> tuple[F64, F64]:
    """Posterior ``(x, P)`` after measuring ``z`` (px) with noise ``R`` (Joseph form, pure)."""
    y, S = innovation(x, P, z, R)
    K = P @ H.T @ np.linalg.inv(S)
    I_KH = np.eye(4) - K @ H
    return x + K @ y, I_KH @ P @ I_KH.T + K @ R @ K.T


def mahalanobis2(x: F64, P: F64, z: F64, R: F64) -> float:
    """Squared Mahalanobis distance of ``z`` from the predicted measurement."""
    y, S = innovation(x, P, z, R)
    return float(y @ np.linalg.solve(S, y))


class KalmanFilterFactory:
    """Makes one filterpy ``KalmanFilter`` per track, initialised from its first detection."""

    def __init__(self, noise: NoiseModel) -> None:
        self.noise = noise
        # every track of one tracker call predicts by the same dt: build F and Q once
        self._dt_s = -1.0
        self._F = np.eye(4)
        self._Q = np.zeros((4, 4))

    def create_filter(self, det: Detection) -> KalmanFilter:
        kf = KalmanFilter(dim_x=4, dim_z=2)
        kf.H = H.copy()
        kf.x = np.array([det.centroid_px[0], det.centroid_px[1], 0.0, 0.0])
        R = self.noise.measurement_noise(det)
        v2 = self.noise.init_speed_sigma_px_s ** 2
        kf.P = np.diag([R[0, 0], R[1, 1], v2, v2])
        kf.R = R
        return kf

    def predict(self, kf: KalmanFilter, dt_s: float) -> None:
        """Advance ``kf`` by ``dt_s`` seconds (no-op for ``dt_s <= 0``)."""
        if dt_s <= 0.0:
            return
        if dt_s != self._dt_s:
            self._dt_s = dt_s
            self._F = transition(dt_s)
            self._Q = process_noise(dt_s, self.noise.q_px_s2)
        # filterpy itself does the step (the issue asks for filterpy; its extra prior copies
        # cost a few µs per track and package, measured, not worth a private re-implementation)
        kf.predict(F=self._F, Q=self._Q)

    def update(self, kf: KalmanFilter, det: Detection, R: F64 | None = None) -> None:
        """Correct ``kf`` with the detection's centroid (filterpy's ``update``, Joseph form).
        ``R``: the detection's ``measurement_noise`` when the caller has it already."""
        if R is None:
            R = self.noise.measurement_noise(det)
        kf.update(np.array(det.centroid_px, dtype=np.float64), R=R)
