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

from payload.records import MotionLevel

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
