"""Frames and rotations for geolocation (MAVLink conventions), and local ENU <-> WGS84.

- World: local East-North-Up metres, origin at the recording origin on the ground plane.
- Body: FRD (forward, right, down); attitude as MAVLink ATTITUDE reports it: roll, pitch, yaw
  (yaw from North, clockwise positive), aerospace z-y-x order, body -> NED.
- Camera: OpenCV (x right, y down, z along the optical axis).
- Mount: ``CameraModel.mount_rpy_rad`` rotates the camera away from the nadir mount (optical
  axis along body down, image x along body right, image -y along body forward) by the same
  z-y-x roll/pitch/yaw in the body frame: ``R_body_cam = R(mount) @ R_nadir``. A positive mount
  pitch turns the optical axis forward (the simulator's ``tilt_deg``).
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from payload.geodesy import ENU_FROM_NED, rot_zyx

F64 = npt.NDArray[np.float64]


# columns: camera x, y, z in body FRD for the nadir mount
BODY_FROM_CAM_NADIR = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])


def rot_body_cam(mount_rpy_rad: tuple[float, float, float]) -> F64:
    """Camera (OpenCV) -> body (FRD) rotation for a mount."""
    return rot_zyx(*mount_rpy_rad) @ BODY_FROM_CAM_NADIR


def rot_world_cam(roll_rad: float, pitch_rad: float, yaw_rad: float, R_bc: F64) -> F64:
    """Camera -> world (ENU) rotation for a vehicle attitude and a mount ``R_bc``."""
    return ENU_FROM_NED @ rot_zyx(roll_rad, pitch_rad, yaw_rad) @ R_bc


# the angles of the quarter turn the radius integral runs over (the ellipse is symmetric)
_PHI = (np.arange(256) + 0.5) * (math.pi / 2 / 256)
_COS2, _SIN2 = np.cos(_PHI) ** 2, np.sin(_PHI) ** 2


def radius_for_probability(cov_m2: F64, probability: float = 0.95) -> float:
    """Radius (m) of the circle centred on the mean holding ``probability`` of a 2D Gaussian.

    Exact for any 2x2 covariance: with eigen-stds ``s1, s2`` and the radius ``r`` of a
    standard 2D normal at angle ``phi``, ``P(|X| < R) = mean_phi(1 - exp(-R^2 / (2 (s1^2
    cos^2 phi + s2^2 sin^2 phi))))``; solved for ``R`` by Newton steps inside a bisection
    bracket (5-8 evaluations; plain bisection took 60 and was a fifth of the pipeline's time
    with one track per package). A circular Gaussian gives ``2.4477 sigma`` at 95 %; a
    covariance with a nan or inf gives nan (LAPACK's eigenvalues of a nan diagonal came back
    as zeros: a 0 m, "exact" fix).
    """
    if not np.all(np.isfinite(cov_m2)):
        return math.nan
    lam = np.clip(np.linalg.eigvalsh(cov_m2), 0.0, None)
    s_max = math.sqrt(float(lam.max()))
    if s_max <= 0.0:
        return 0.0
    half_inv_var = 0.5 / np.maximum(lam[0] * _COS2 + lam[1] * _SIN2, 1e-30)
    lo, hi = 0.0, 4.0 * s_max
    # start at the circular answer for the larger std: at or above the root
    r = min(hi, math.sqrt(-2.0 * math.log(max(1.0 - probability, 1e-300))) * s_max)
    for _ in range(100):
        e = np.exp(-r * r * half_inv_var)
        g = 1.0 - float(e.mean()) - probability
        if g < 0.0:
            lo = r
        else:
            hi = r
        d = 2.0 * r * float((e * half_inv_var).mean())  # dP/dR
        nxt = r - g / d if d > 0.0 else 0.5 * (lo + hi)
        if not lo < nxt < hi:
            nxt = 0.5 * (lo + hi)
        if abs(nxt - r) <= 1e-12 * s_max:
            return nxt
        r = nxt
    return r
