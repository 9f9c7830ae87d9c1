"""The camera's orientation from its IMU's gyro, for the gate's image-frame motion check.

Without a pose (no camera model or telemetry: a replayed file, a camera on a vehicle whose
autopilot link is down) the gate measures an object's travel in the image. A turning camera
makes every static thing flow through the image at ``w x focal`` px/s (30 °/s at 324 px:
170 px/s, more than any walker), so the image travel test then passes the scenery. With the
camera's IMU, each sighting's centroid is turned into a ray, rotated by the camera's
integrated gyro into one fixed frame and projected back in the object's first orientation
(:meth:`GyroAttitude.derotate`): what stays still in the world stays still, an intruder
still moves. Translation is not compensated (the gyro does not see it; at 20 m a drifting
camera moves the scenery far less than it turns it).

The IMU's axes are turned into the camera's (OpenCV: x right, y down, z forward) by
``detection.imu_to_camera``: with 'auto' as the recording states them (the simulator's are
aligned; jAER's DAVIS files x,-y,-z, its y up and z out of the lens, as contrast
maximisation on the real davis240c-imu-rotdisk shows: the derotated events are 2.8x sharper
than the raw ones, and 0.6x with the axes taken as aligned), and not at all when it does
not (AEDAT4, ROS bags, the live camera: their mounting is the camera's own). The gyro's
bias is not estimated: 0.5 °/s integrates to 0.25° (1.4 px at 324 px) over the 0.5 s travel
window, below the 3.2 px image bar.
"""

from __future__ import annotations

import numpy as np

from payload._imu_kernels import integrate_gyro
from payload.imu import ImuArray

_MAX_GAP_US = 20_000  # a sighting this far from any IMU sample has no orientation
_MIN_Z = 0.2  # a ray this far from the reference orientation's axis (78°) is not projected


class GyroAttitude:
    """Orientations (camera -> fixed frame) at the IMU's sample times, kept for ``keep_us``.

    :param focal_px: focal length of the camera (px).
    :param cx_px, cy_px: principal point (px).
    :param keep_us: how much history to keep (the travel window plus margin).
    :param imu_to_camera: rotation from the IMU's axes to the camera's (``axes_matrix``);
        None: aligned.
    """

    def __init__(self, focal_px: float, cx_px: float, cy_px: float, keep_us: int,
                 imu_to_camera: np.ndarray | None = None) -> None:
        self.f, self.cx, self.cy = float(focal_px), float(cx_px), float(cy_px)
        self.axes = np.eye(3) if imu_to_camera is None else np.asarray(imu_to_camera, float)
        self.keep_us = int(keep_us)
        self._t = np.empty(0, np.int64)
        self._r = np.empty((0, 3, 3))
        self.samples = 0
        self.skipped = 0  # samples without a finite angular rate
        self.epoch = 0
        """incremented whenever the fixed frame restarts (first samples, or a gap)."""

    def add(self, imu: ImuArray) -> None:
        """Integrate the next samples (time-sorted, after the previous ones)."""
        t = imu["t"].astype(np.int64)
        w = np.stack([imu["gx"], imu["gy"], imu["gz"]], 1).astype(np.float64) @ self.axes.T
        # a repeated or older sample carries no new interval; a rate without an estimate
        # (NaN: a ROS Imu whose covariance says so) would poison every later orientation
        keep = np.isfinite(w).all(1)
        self.skipped += int(np.count_nonzero(~keep))
        if len(self._t):
            keep &= t > self._t[-1]
        t, w = t[keep], w[keep]
        # a gap inside these samples restarts the fixed frame as one between two calls
        # does (the rate after it is not the rate during it): the same samples give the
        # same orientations however they are cut into batches
        cuts = np.flatnonzero(np.diff(t) > _MAX_GAP_US) + 1
        for ts, ws in zip(np.split(t, cuts), np.split(w, cuts), strict=True):
            self._add(ts, ws)

    def _add(self, t: np.ndarray, w: np.ndarray) -> None:
        """Integrate time-sorted samples (camera axes, finite) without a gap among them."""
        if not len(t):
            return
        if len(self._t) and t[0] - self._t[-1] <= _MAX_GAP_US:
            r0, t0 = self._r[-1], int(self._t[-1])
        else:  # first samples, or after a gap: a new fixed frame (objects re-anchor)
            r0, t0 = np.eye(3), int(t[0])
            self._t, self._r = self._t[:0], self._r[:0]
            self.epoch += 1
        out = np.empty((len(t), 3, 3))
        integrate_gyro(t, w, r0, t0, out)
        self._t = np.concatenate((self._t, t))
        self._r = np.concatenate((self._r, out))
        self.samples += len(t)
        lo = int(np.searchsorted(self._t, self._t[-1] - self.keep_us))
        if lo > 0:
            self._t, self._r = self._t[lo:], self._r[lo:]

    def at(self, t_us: int) -> np.ndarray | None:
        """The orientation at the sample nearest ``t_us`` (None: no sample within 20 ms)."""
        n = len(self._t)
        if n == 0:
            return None
        i = int(np.searchsorted(self._t, t_us))
        best = None
        for j in (i - 1, i):
            if 0 <= j < n and (best is None or abs(self._t[j] - t_us) < abs(self._t[best] - t_us)):
                best = j
        assert best is not None
        return self._r[best] if abs(int(self._t[best]) - t_us) <= _MAX_GAP_US else None

    def ray(self, r: np.ndarray, u_px: float, v_px: float) -> np.ndarray:
        """The pixel's viewing ray in the fixed frame (camera orientation ``r``)."""
        return r @ np.array([(u_px - self.cx) / self.f, (v_px - self.cy) / self.f, 1.0])

    def derotate(self, ray: np.ndarray, ref: np.ndarray) -> tuple[float, float] | None:
        """The fixed-frame ``ray`` as a pixel of the camera in orientation ``ref`` (None when
        it points too far from that camera's axis to project)."""
        p = ref.T @ ray
        if p[2] < _MIN_Z * float(np.linalg.norm(p)):
            return None
        return self.cx + self.f * p[0] / p[2], self.cy + self.f * p[1] / p[2]
