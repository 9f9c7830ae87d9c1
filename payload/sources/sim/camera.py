"""Pinhole camera on the vehicle: frames, projection, ray/plane maps, ENU <-> WGS84.

Frames: world is local ENU metres (z up, ground at z = 0); the body is FRD (forward, right,
down) with MAVLink/NED attitude (yaw from North, clockwise positive); the camera is OpenCV
(x right, y down, z along the optical axis). With mount tilt 0 the optical axis points
straight down, image x to the body's right and image "up" (-y) forward; ``tilt`` turns the
optical axis forward (``CameraModel.mount_rpy_rad = (0, tilt, 0)``).
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from payload.geodesy import ENU_FROM_NED, rot_zyx
from payload.records import CameraModel

F64 = npt.NDArray[np.float64]


def rot_zyx_many(rpy_rad: F64) -> F64:
    """``payload.geodesy.rot_zyx`` for every (roll, pitch, yaw) row of ``rpy_rad`` (n, 3)."""
    rpy = np.asarray(rpy_rad, dtype=np.float64)
    cr, cp, cy = np.cos(rpy).T
    sr, sp, sy = np.sin(rpy).T
    R = np.empty((rpy.shape[0], 3, 3))
    R[:, 0, 0] = cp * cy
    R[:, 0, 1] = sr * sp * cy - cr * sy
    R[:, 0, 2] = cr * sp * cy + sr * sy
    R[:, 1, 0] = cp * sy
    R[:, 1, 1] = sr * sp * sy + cr * cy
    R[:, 1, 2] = cr * sp * sy - sr * cy
    R[:, 2, 0] = -sp
    R[:, 2, 1] = sr * cp
    R[:, 2, 2] = cr * cp
    return R


def rot_body_cam(tilt_rad: float) -> F64:
    """Camera (OpenCV) to body (FRD): columns are the camera axes in the body frame."""
    st, ct = math.sin(tilt_rad), math.cos(tilt_rad)
    x_c = [0.0, 1.0, 0.0]
    y_c = [-ct, 0.0, st]
    z_c = [st, 0.0, ct]
    return np.array([x_c, y_c, z_c]).T


class PinholeCamera:
    """Intrinsics + mounting; builds the per-pose maps the render kernels use."""

    def __init__(self, width_px: int, height_px: int, focal_px: float, tilt_deg: float) -> None:
        self.width_px = width_px
        self.height_px = height_px
        self.focal_px = focal_px
        self.cx_px = width_px / 2.0
        self.cy_px = height_px / 2.0
        self.tilt_rad = math.radians(tilt_deg)
        self.K = np.array([[focal_px, 0.0, self.cx_px], [0.0, focal_px, self.cy_px],
                           [0.0, 0.0, 1.0]])
        self.K_inv = np.linalg.inv(self.K)
        self._R_bc = rot_body_cam(self.tilt_rad)

    @property
    def model(self) -> CameraModel:
        return CameraModel(self.width_px, self.height_px, self.focal_px, self.focal_px,
                           self.cx_px, self.cy_px, mount_rpy_rad=(0.0, self.tilt_rad, 0.0))

    def rot_world_cam(self, roll_rad: float, pitch_rad: float, yaw_rad: float) -> F64:
        """Camera-to-world (ENU) rotation for a body attitude."""
        return ENU_FROM_NED @ rot_zyx(roll_rad, pitch_rad, yaw_rad) @ self._R_bc

    def rot_world_cam_many(self, rpy_rad: F64) -> F64:
        """:meth:`rot_world_cam` for every attitude of ``rpy_rad`` (n, 3): (n, 3, 3)."""
        return ENU_FROM_NED @ rot_zyx_many(rpy_rad) @ self._R_bc

    def ray_map(self, R_wc: F64) -> F64:
        """``M`` with ``d = M @ (u, v, 1)``: world-frame ray direction of pixel ``(u, v)``."""
        return np.ascontiguousarray(R_wc @ self.K_inv)

    def project(self, R_wc: F64, C_m: F64, pts_m: F64) -> tuple[F64, F64]:
        """World points ``(..., 3)`` -> pixel coordinates ``(..., 2)`` and depth ``(...)``."""
        pc = (pts_m - C_m) @ R_wc  # == R_cw @ (p - C) per point
        z = pc[..., 2]
        zs = np.where(z > 1e-6, z, 1e-6)
        u = self.focal_px * pc[..., 0] / zs + self.cx_px
        v = self.focal_px * pc[..., 1] / zs + self.cy_px
        return np.stack([u, v], axis=-1), z

    def ground_point(self, R_wc: F64, C_m: F64, u_px: float, v_px: float) -> F64:
        """Where pixel ``(u, v)`` looks on the ground plane (nan if above the horizon)."""
        d = self.ray_map(R_wc) @ np.array([u_px, v_px, 1.0])
        if d[2] >= -1e-9:
            return np.array([np.nan, np.nan, 0.0])
        s = -C_m[2] / d[2]
        return C_m + s * d


