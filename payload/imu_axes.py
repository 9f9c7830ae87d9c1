"""Which way a camera's IMU is mounted, from a recording (contrast maximisation).

While a camera turns in front of a static scene, its events, each turned back by the gyro to
one orientation, pile up on the scene's edges when the IMU's axes are mapped to the camera's
correctly, and smear when they are not (Gallego & Scaramuzza 2017's rotational contrast
maximisation, used here only to pick among the 24 signed axis permutations that are
rotations). The image variance of the accumulated events is the contrast: the mapping with
the largest one is what ``detection.imu_to_camera`` should be for that camera
(``scripts/imu_axes.py``; the jAER DAVIS mapping ``x,-y,-z`` was measured so).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from payload._imu_kernels import integrate_gyro
from payload.events import EventArray, Sensor
from payload.imu import ImuArray, axes_matrix

_NAMES = "xyz"
MIN_RATE_DPS = 15.0
"""slowest turn that tells the axes: well above an uncalibrated MPU-6x50's zero-rate offset
(+-5 deg/s per axis; the real DAVIS346 bench recording reads 6.5 deg/s at rest)"""


def rotation_mappings() -> list[str]:
    """The 24 signed axis permutations that are rotations, as ``imu_to_camera`` specs."""
    out = []
    for perm in itertools.permutations(range(3)):
        for signs in itertools.product((1, -1), repeat=3):
            spec = ",".join(("-" if s < 0 else "") + _NAMES[p] for p, s in zip(perm, signs,
                                                                               strict=True))
            m = np.zeros((3, 3))
            for i, (p, s) in enumerate(zip(perm, signs, strict=True)):
                m[i, p] = s
            if np.linalg.det(m) > 0:
                out.append(spec)
    return out


def event_image_variance(x_px: np.ndarray, y_px: np.ndarray, sensor: Sensor) -> float:
    """Variance of the image of event counts (pixels outside the sensor dropped)."""
    ok = (x_px >= 0) & (x_px < sensor.width_px) & (y_px >= 0) & (y_px < sensor.height_px)
    img = np.zeros((sensor.height_px, sensor.width_px))
    np.add.at(img, (y_px[ok].astype(np.int64), x_px[ok].astype(np.int64)), 1.0)
    return float(img.var())


def derotated_variance(events: EventArray, imu: ImuArray, sensor: Sensor, focal_px: float,
                       spec: str) -> float:
    """Contrast of ``events`` turned back to the first event's orientation by ``imu`` (which
    must cover their span) with the IMU-to-camera mapping ``spec``."""
    w = np.stack([imu["gx"], imu["gy"], imu["gz"]], 1).astype(np.float64) @ axes_matrix(spec).T
    r = np.empty((len(imu), 3, 3))
    integrate_gyro(imu["t"].astype(np.int64), w, np.eye(3), int(imu["t"][0]), r)
    t = imu["t"]
    rr = r[np.clip(np.searchsorted(t, events["t"]), 0, len(imu) - 1)]
    ref = r[int(np.clip(np.searchsorted(t, events["t"][0]), 0, len(imu) - 1))]
    cx, cy = sensor.width_px / 2.0, sensor.height_px / 2.0
    ray = np.stack([(events["x"] - cx) / focal_px, (events["y"] - cy) / focal_px,
                    np.ones(len(events))], 1)
    p = np.einsum("nij,nj->ni", rr, ray) @ ref  # ref^T (R(t) ray), row-wise
    front = p[:, 2] > 0.2
    p = p[front]
    return event_image_variance(cx + focal_px * p[:, 0] / p[:, 2],
                                cy + focal_px * p[:, 1] / p[:, 2], sensor)


@dataclass(frozen=True)
class AxesEstimate:
    """``ranked``: (mapping, contrast) best first; ``raw``: the contrast without derotation;
    ``window_us``: the events' interval used; ``rate_dps``: the camera's mean angular rate
    over it."""

    ranked: list[tuple[str, float]]
    raw: float
    window_us: tuple[int, int]
    rate_dps: float

    @property
    def best(self) -> str:
        return self.ranked[0][0]

    def settled_axes(self, within: float = 0.1) -> list[str | None]:
        """Per camera axis (x, y, z): the signed IMU axis every mapping within ``within``
        (relative) of the best contrast agrees on, or None when they differ (the camera did
        not turn enough about the other axes to tell them apart)."""
        top = self.ranked[0][1]
        close = [spec.split(",") for spec, v in self.ranked if v >= (1.0 - within) * top]
        return [c[0] if all(m[i] == c[0] for m in close) else None
                for i, c in enumerate(zip(*close, strict=True))]


def estimate_axes(events: EventArray, imu: ImuArray, sensor: Sensor, focal_px: float,
                  window_us: int = 300_000) -> AxesEstimate:
    """Rank every mapping on the ``window_us`` of the recording where the camera turns
    fastest (``ValueError`` naming what is missing when it cannot be told)."""
    # a sample without a rate (NaN: a ROS Imu whose covariance says "no estimate") would
    # poison the windows' sums after it and every orientation integrated past it
    imu = imu[np.isfinite(imu["gx"]) & np.isfinite(imu["gy"]) & np.isfinite(imu["gz"])]
    if len(imu) < 10 or len(events) < 1000:
        raise ValueError(f"need IMU samples and events: got {len(imu)} IMU samples, "
                         f"{len(events)} events")
    rate = np.sqrt(imu["gx"].astype(np.float64) ** 2 + imu["gy"] ** 2 + imu["gz"] ** 2)
    t = imu["t"]
    # the window (starting at an IMU sample) with the largest mean angular rate
    c = np.concatenate(([0.0], np.cumsum(rate)))
    ends = np.searchsorted(t, t + window_us)
    mean = (c[ends] - c[:-1]) / np.maximum(ends - np.arange(len(t)), 1)
    valid = t + window_us <= t[-1]
    if not valid.any():
        raise ValueError(f"the IMU covers {(t[-1] - t[0]) / 1e6:.3f} s, less than the "
                         f"{window_us / 1e6:.3f} s window")
    k = int(np.argmax(np.where(valid, mean, -1.0)))
    t0, t1 = int(t[k]), int(t[k]) + window_us
    rate_dps = float(np.degrees(mean[k]))
    if rate_dps < MIN_RATE_DPS:
        raise ValueError(f"the camera barely turns in this recording (at most {rate_dps:.1f} "
                         f"deg/s over a window, below {MIN_RATE_DPS:.0f}): its IMU axes "
                         "cannot be told from it")
    ev = events[(events["t"] >= t0) & (events["t"] < t1)]
    im = imu[(t >= t0 - 5_000) & (t < t1 + 5_000)]
    ranked = sorted(((s, derotated_variance(ev, im, sensor, focal_px, s))
                     for s in rotation_mappings()), key=lambda r: -r[1])
    raw = event_image_variance(ev["x"].astype(np.float64), ev["y"].astype(np.float64), sensor)
    return AxesEstimate(ranked, raw, (t0, t1), rate_dps)
