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


def radius_for_probability(cov_m2: F64, probability: float = 0.95) -> float:
    """Radius (m) of the circle centred on the mean holding ``probability`` of a 2D Gaussian.

    Exact for any 2x2 covariance: with eigen-stds ``s1, s2`` and the radius ``r`` of a
    standard 2D normal at angle ``phi``, ``P(|X| < R) = mean_phi(1 - exp(-R^2 / (2 (s1^2
    cos^2 phi + s2^2 sin^2 phi))))``; solved for ``R`` by bisection. A circular Gaussian gives
    ``2.4477 sigma`` at 95 %.
    """
    lam = np.clip(np.linalg.eigvalsh(cov_m2), 0.0, None)
    if lam.max() <= 0.0:
        return 0.0
    phi = (np.arange(256) + 0.5) * (math.pi / 2 / 256)  # symmetric: a quarter turn suffices
    var_phi = lam[0] * np.cos(phi) ** 2 + lam[1] * np.sin(phi) ** 2
    var_phi = np.maximum(var_phi, 1e-30)
    lo, hi = 0.0, 4.0 * math.sqrt(float(lam.max()))
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        p = float(np.mean(1.0 - np.exp(-mid * mid / (2.0 * var_phi))))
        if p < probability:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)
