"""Vehicle pose over time: hover drift, patrol loop, aggressive surging loop, vibration.

A multirotor tilts its thrust vector to accelerate and to hold speed against drag, so roll
and pitch follow from the path's acceleration: the specific force ``a + c_d v + g`` must lie
along the body's up axis. Airframe vibration (props, frame flapping) is added on attitude
as a fundamental plus a weaker second harmonic, which is what makes the event count grow with
vibration amplitude (seed paper, Table II).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from payload.records import MotionLevel

F64 = npt.NDArray[np.float64]

G_MPS2 = 9.81
DRAG_PER_S = 0.35  # linear drag of a small quadrotor: ~6 deg of pitch at 3 m/s
_FD_STEP_S = 0.05  # finite-difference step: the path is smooth on this scale


@dataclass(frozen=True, slots=True)
class Pose:
    """Vehicle state at one instant: ENU position/velocity (m, m/s), NED attitude (rad)."""

    t_s: float
    pos_m: tuple[float, float, float]
    vel_mps: tuple[float, float, float]
    roll_rad: float
    pitch_rad: float
    yaw_rad: float


class Trajectory:
    """Deterministic flight path for a motion level (all terms drawn from ``rng`` once)."""

    def __init__(self, motion: MotionLevel, altitude_m: float, hover_drift_m: float,
                 patrol_speed_mps: float, aggressive_speed_mps: float, vibration_hz: float,
                 vibration_amp_deg: float, rng: np.random.Generator) -> None:
        self.motion = motion
        self.altitude_m = altitude_m
        self.vib_hz = vibration_hz
        self.vib_amp_rad = math.radians(vibration_amp_deg)
        self.vib_phase = rng.uniform(0, 2 * math.pi, 5)
        # Hover wander: 3 incommensurate low frequencies per axis, amplitudes summing to drift.
        self.drift_f = rng.uniform(0.03, 0.25, (3, 3))
        self.drift_ph = rng.uniform(0, 2 * math.pi, (3, 3))
        w = rng.uniform(0.5, 1.0, (3, 3))
        self.drift_a = hover_drift_m * w / w.sum(axis=1, keepdims=True)
        self.drift_a[2] *= 0.3  # altitude hold is tighter than horizontal GPS hold
        self.yaw0 = float(rng.uniform(-math.pi, math.pi))
        if motion is MotionLevel.AGGRESSIVE:
            self.speed = aggressive_speed_mps
            # 8 m/s on 16 m turns with +-2.5 m/s surges: up to ~35 deg of bank, ~20 of pitch
            self.leg_m, self.turn_r_m = 24.0, 16.0
            self.surge_m, self.surge_hz = 2.0, 0.2
            self.alt_swing_m = 1.5
        else:
            self.speed = patrol_speed_mps if motion is MotionLevel.PATROL else 0.0
            self.leg_m, self.turn_r_m = 30.0, 12.0
            self.surge_m, self.surge_hz = 0.0, 0.0
            self.alt_swing_m = 0.0
        self.loop_m = 2 * self.leg_m + 2 * math.pi * self.turn_r_m
        # Per k: (amplitude, angular frequency, phase) of x, y, z as plain floats (numpy
        # scalars cost ~10x a float per operation); 2 pi f is the same double as before.
        self._drift_terms = tuple(
            tuple((float(self.drift_a[i, k]), 2 * math.pi * float(self.drift_f[i, k]),
                   float(self.drift_ph[i, k])) for i in range(3))
            for k in range(3))
        self._drift_arr = np.array(self._drift_terms)  # (term k, axis, amp / omega / phase)
        self._vib_ph = tuple(float(p) for p in self.vib_phase)
        self.s0 = float(rng.uniform(0, self.loop_m)) if self.speed > 0 else 0.0

    def _loop_point(self, s: float) -> tuple[float, float, float, float]:
        """Stadium loop of two straight legs and two half-turns, centred on the origin.

        Returns the point and the unit tangent at arc length ``s``.
        """
        L, R = self.leg_m, self.turn_r_m
        s = s % self.loop_m
        if s < L:
            return -L / 2 + s, -R, 1.0, 0.0
        s -= L
        if s < math.pi * R:
            a = -math.pi / 2 + s / R
            return L / 2 + R * math.cos(a), R * math.sin(a), -math.sin(a), math.cos(a)
        s -= math.pi * R
        if s < L:
            return L / 2 - s, R, -1.0, 0.0
        s -= L
        a = math.pi / 2 + s / R
        return -L / 2 + R * math.cos(a), R * math.sin(a), -math.sin(a), math.cos(a)

    def position(self, t_s: float) -> tuple[float, float, float]:
        """ENU metres; altitude is above the ground plane."""
        x = y = 0.0
        z = self.altitude_m
        for (ax, wx, px), (ay, wy, py), (az, wz, pz) in self._drift_terms:
            x += ax * math.sin(wx * t_s + px)
            y += ay * math.sin(wy * t_s + py)
            z += az * math.sin(wz * t_s + pz)
        if self.speed > 0:
            # Aggressive flight surges: arc length gets a sinusoidal term (speed +- surge).
            s = (self.s0 + self.speed * t_s
                 + self.surge_m * math.sin(2 * math.pi * self.surge_hz * t_s))
            px_, py_, _, _ = self._loop_point(s)
            x += px_
            y += py_
            z += self.alt_swing_m * math.sin(2 * math.pi * 0.1 * t_s)
        return x, y, z

    def _yaw(self, t_s: float, vel: tuple[float, float, float]) -> float:
        """NED yaw: along the ground track when moving, a slow wander in hover."""
        if self.speed > 0:
            return math.atan2(vel[0], vel[1])  # east, north -> heading from North
        return self.yaw0 + 0.03 * math.sin(2 * math.pi * 0.02 * t_s + self._vib_ph[4])

    def pose(self, t_s: float) -> Pose:
        # Plain floats, not 3-vectors: numpy's per-call overhead made this ~20 us a pose,
        # and the step loop takes ~6 poses per coarse step.
        h = _FD_STEP_S
        x0, y0, z0 = self.position(t_s - h)
        x1, y1, z1 = self.position(t_s)
        x2, y2, z2 = self.position(t_s + h)
        vel = ((x2 - x0) / (2 * h), (y2 - y0) / (2 * h), (z2 - z0) / (2 * h))
        hh = h * h
        acc = ((x2 - 2 * x1 + x0) / hh, (y2 - 2 * y1 + y0) / hh, (z2 - 2 * z1 + z0) / hh)
        yaw = self._yaw(t_s, vel)
        # Specific force in ENU; body up must point along it.
        fx = acc[0] + DRAG_PER_S * vel[0]
        fy = acc[1] + DRAG_PER_S * vel[1]
        fz = acc[2] + DRAG_PER_S * vel[2] + G_MPS2
        # The projections on forward / right stay numpy dot products: the same rounding as
        # before, so the same seed renders the same stream bit for bit.
        f = np.array((fx, fy, fz))
        a_f = float(f @ np.array((math.sin(yaw), math.cos(yaw), 0.0)))
        a_r = float(f @ np.array((math.cos(yaw), -math.sin(yaw), 0.0)))
        pitch = -math.atan2(a_f, fz)
        roll = math.atan2(a_r, math.hypot(a_f, fz))
        roll_v, pitch_v, yaw_v = self.vibration(t_s)
        return Pose(t_s, (x1, y1, z1), vel, roll + roll_v, pitch + pitch_v, yaw + yaw_v)

    # -- vectorised (the simulated IMU samples many instants at once) ---------------------
    def positions(self, t_s: F64) -> F64:
        """:meth:`position` at every time of ``t_s`` (n,): ENU metres (n, 3)."""
        t = np.asarray(t_s, dtype=np.float64)
        amp, w, ph = self._drift_arr[..., 0], self._drift_arr[..., 1], self._drift_arr[..., 2]
        out = np.einsum("ki,kin->ni", amp, np.sin(w[..., None] * t + ph[..., None]))
        out[:, 2] += self.altitude_m
        if self.speed > 0:
            s = (self.s0 + self.speed * t
                 + self.surge_m * np.sin(2 * math.pi * self.surge_hz * t))
            lx, ly = self._loop_points(s)
            out[:, 0] += lx
            out[:, 1] += ly
            out[:, 2] += self.alt_swing_m * np.sin(2 * math.pi * 0.1 * t)
        return out

    def _loop_points(self, s: F64) -> tuple[F64, F64]:
        """:meth:`_loop_point`'s point (not its tangent) at every arc length of ``s``."""
        L, R = self.leg_m, self.turn_r_m
        s = np.mod(s, self.loop_m)
        turn1 = (s >= L) & (s < L + math.pi * R)
        leg2 = (s >= L + math.pi * R) & (s < 2 * L + math.pi * R)
        turn2 = s >= 2 * L + math.pi * R
        a = np.where(turn1, -math.pi / 2 + (s - L) / R, math.pi / 2 + (s - 2 * L - math.pi * R) / R)
        x = np.where(turn1, L / 2 + R * np.cos(a), -L / 2 + R * np.cos(a))
        y = R * np.sin(a)
        turn = turn1 | turn2
        x = np.where(turn, x, np.where(leg2, L / 2 - (s - L - math.pi * R), -L / 2 + s))
        y = np.where(turn, y, np.where(leg2, R, -R))
        return x, y

    def attitudes(self, t_s: F64) -> F64:
        """:meth:`pose`'s roll, pitch, yaw (rad, vibration included) at every time of
        ``t_s`` (n,), as (n, 3); the same formulas, vectorised."""
        t = np.asarray(t_s, dtype=np.float64)
        n = t.shape[0]
        h = _FD_STEP_S
        p = self.positions(np.concatenate([t - h, t, t + h]))
        p0, p1, p2 = p[:n], p[n:2 * n], p[2 * n:]
        vel = (p2 - p0) / (2 * h)
        acc = (p2 - 2 * p1 + p0) / (h * h)
        if self.speed > 0:
            yaw = np.arctan2(vel[:, 0], vel[:, 1])
        else:
            yaw = self.yaw0 + 0.03 * np.sin(2 * math.pi * 0.02 * t + self._vib_ph[4])
        f = acc + DRAG_PER_S * vel
        f[:, 2] += G_MPS2
        sy, cy = np.sin(yaw), np.cos(yaw)
        a_f = f[:, 0] * sy + f[:, 1] * cy
        a_r = f[:, 0] * cy - f[:, 1] * sy
        out = np.empty((n, 3))
        out[:, 1] = -np.arctan2(a_f, f[:, 2])
        out[:, 0] = np.arctan2(a_r, np.hypot(a_f, f[:, 2]))
        out[:, 2] = yaw
        out += self.vibrations(t)
        return out

    def vibrations(self, t_s: F64) -> F64:
        """:meth:`vibration` at every time of ``t_s`` (n,), as (n, 3) roll, pitch, yaw."""
        t = np.asarray(t_s, dtype=np.float64)
        out = np.zeros((t.shape[0], 3))
        if self.vib_amp_rad == 0.0 or self.vib_hz == 0.0:
            return out
        w = 2 * math.pi * self.vib_hz * t
        a = self.vib_amp_rad
        ph = self._vib_ph
        out[:, 0] = a * np.sin(w + ph[0]) + 0.3 * a * np.sin(2 * w + ph[2])
        out[:, 1] = 0.8 * a * np.sin(w + ph[1]) + 0.3 * a * np.sin(2 * w + ph[3])
        out[:, 2] = 0.2 * a * np.sin(w + ph[3])
        return out

    def vibration(self, t_s: float) -> tuple[float, float, float]:
        """Attitude vibration (rad): fundamental on roll/pitch, harmonic, weak on yaw."""
        if self.vib_amp_rad == 0.0 or self.vib_hz == 0.0:
            return 0.0, 0.0, 0.0
        w = 2 * math.pi * self.vib_hz * t_s
        a = self.vib_amp_rad
        ph = self._vib_ph
        roll = a * math.sin(w + ph[0]) + 0.3 * a * math.sin(2 * w + ph[2])
        pitch = 0.8 * a * math.sin(w + ph[1]) + 0.3 * a * math.sin(2 * w + ph[3])
        yaw = 0.2 * a * math.sin(w + ph[3])
        return roll, pitch, yaw

    def max_rate_rad_s(self) -> float:
        """Upper bound of the attitude rate (vibration + turns), for the render step."""
        vib = 2 * math.pi * self.vib_hz * self.vib_amp_rad * (1.0 + 0.6)
        turn = self.speed / self.turn_r_m if self.speed > 0 else 0.0
        surge = 0.5 if self.surge_m > 0 else 0.0  # pitch changes while surging
        return vib + turn + surge

    def max_ground_speed_mps(self) -> float:
        return self.speed + 2 * math.pi * self.surge_hz * self.surge_m + 0.5
