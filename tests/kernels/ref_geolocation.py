"""Plain-Python twin of ``payload.geolocation._kernels``: the per-row numpy version."""

from __future__ import annotations

import numpy as np

from payload.geolocation.frames import rot_world_cam


def intersect_rows(n, rpy, R_bc, east0_m, north0_m, alt_m, h_m, cos_max, out) -> None:
    for k in range(n.shape[0]):
        R = rot_world_cam(rpy[k, 0], rpy[k, 1], rpy[k, 2], R_bc)
        d = R @ np.array([n[k, 0], n[k, 1], 1.0])
        out[k] = np.nan
        if -d[2] < cos_max * float(np.linalg.norm(d)):
            continue
        s = (h_m[k] - alt_m[k]) / d[2]
        if s <= 0.0:
            continue
        out[k, 0] = east0_m + s * d[0]
        out[k, 1] = north0_m + s * d[1]
