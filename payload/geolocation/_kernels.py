"""Ray / ground-plane intersections for many (pixel, attitude, height) rows at once (numba).

Reference twin: ``tests/kernels/ref_geolocation.py`` (the per-row numpy version this
replaced: two 3x3 products and a few small arrays per row, ~15-20 µs a row here; a fix's
covariance takes 14 rows and every gate sighting one, 15 % of a day hover's pipeline time).
"""

from __future__ import annotations

import math

import numpy as np

from payload._numba import njit


@njit
def intersect_rows(n: np.ndarray, rpy: np.ndarray, R_bc: np.ndarray, east0_m: float,
                   north0_m: float, alt_m: np.ndarray, h_m: np.ndarray, cos_max: float,
                   out: np.ndarray) -> None:
    """Row k: normalised image point ``n[k]`` (xn, yn), attitude ``rpy[k]`` (roll, pitch,
    yaw rad, body FRD -> NED, z-y-x), camera at ``(east0, north0, alt_m[k])``; write to
    ``out[k]`` the (east, north) m where the ray meets the plane ``z = h_m[k]``, or nan when
    it is flatter than ``cos_max`` off nadir, points up, or the plane is not below."""
    for k in range(n.shape[0]):
        # camera ray in body FRD
        cx, cy = n[k, 0], n[k, 1]
        bx = R_bc[0, 0] * cx + R_bc[0, 1] * cy + R_bc[0, 2]
        by = R_bc[1, 0] * cx + R_bc[1, 1] * cy + R_bc[1, 2]
        bz = R_bc[2, 0] * cx + R_bc[2, 1] * cy + R_bc[2, 2]
        cr, sr = math.cos(rpy[k, 0]), math.sin(rpy[k, 0])
        cp, sp = math.cos(rpy[k, 1]), math.sin(rpy[k, 1])
        cyw, syw = math.cos(rpy[k, 2]), math.sin(rpy[k, 2])
        # body -> NED (geodesy.rot_zyx), then NED -> ENU (swap x/y, flip z)
        dn = cp * cyw * bx + (sr * sp * cyw - cr * syw) * by + (cr * sp * cyw + sr * syw) * bz
        de = cp * syw * bx + (sr * sp * syw + cr * cyw) * by + (cr * sp * syw - sr * cyw) * bz
        dz = -(-sp * bx + sr * cp * by + cr * cp * bz)
        out[k, 0] = np.nan
        out[k, 1] = np.nan
        if -dz < cos_max * math.sqrt(de * de + dn * dn + dz * dz):
            continue
        s = (h_m[k] - alt_m[k]) / dz
        if s <= 0.0:
            continue
        out[k, 0] = east0_m + s * de
        out[k, 1] = north0_m + s * dn
