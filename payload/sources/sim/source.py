"""``SimSource``: a simulated flight as an event stream with ground truth.

Each step renders the scene at the step's end time (linear intensity per pixel), runs the
DVS pixel model from the previous render to this one (events interpolated in between), adds
shot noise and hot pixels, and sorts the step's events by time. One step is one batch, so
batches tile stream time without gaps, with a natural span of ``min_step_us..max_step_us``
chosen so that image motion per step stays below ``max_step_px`` and flicker is resolved.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from typing import cast

import numpy as np
import numpy.typing as npt

from payload.config.schema import SimConfig
from payload.events import EVENT_DTYPE, EventBatch, Sensor
from payload.records import RecordingInfo, TelemetrySample, TruthSample
from payload.sources.sim import _kernels as K
from payload.sources.sim.camera import PinholeCamera, enu_to_latlon
from payload.sources.sim.scene import Scene, truth_boxes
from payload.sources.sim.texture import make_ground, mip_level
from payload.sources.sim.trajectory import Pose, Trajectory

LABEL_NOISE = -1
LABEL_BACKGROUND = 0
_ILLUM_REF = 0.3  # mid-grey ground in daylight: the reference of cutoff_day_hz
_FLICKER_SAMPLES = 8  # render steps per flicker (and vibration) period
_PREROLL_US = 40_000  # simulated before t = 0 and discarded


class SimSource:
    """Simulated DAVIS-like camera under a multirotor; deterministic for ``cfg.seed``.

    Construction is cheap (plans the flight and the scene); the ground texture is made on
    the first iteration. Iterating twice replays the same stream.
    """

    def __init__(self, cfg: SimConfig) -> None:
        self.cfg = cfg
        self._sensor = Sensor(cfg.width_px, cfg.height_px, "sim-davis346")
        self.camera = PinholeCamera(cfg.width_px, cfg.height_px, cfg.focal_px, cfg.tilt_deg)
        rng = np.random.default_rng([cfg.seed, 1])
        self.trajectory = Trajectory(cfg.motion, cfg.altitude_m, cfg.hover_drift_m,
                                     cfg.patrol_speed_mps, cfg.aggressive_speed_mps,
                                     cfg.vibration_hz, cfg.vibration_amp_deg, rng)
        m_per_px = cfg.altitude_m / cfg.focal_px
        footprint = (cfg.width_px * m_per_px, cfg.height_px * m_per_px)
        self.scene = Scene(cfg, self.trajectory, footprint, rng)
        self._info = RecordingInfo(
            source_kind="sim", sensor_name=self._sensor.name, width_px=cfg.width_px,
            height_px=cfg.height_px, lighting=cfg.lighting, motion=cfg.motion, has_truth=True,
            camera=self.camera.model, origin_lat_deg=cfg.origin_lat_deg,
            origin_lon_deg=cfg.origin_lon_deg,
            extra={"seed": cfg.seed, "altitude_m": cfg.altitude_m,
                   "vibration_hz": cfg.vibration_hz, "vibration_amp_deg": cfg.vibration_amp_deg,
                   "n_people": cfg.n_people, "n_vehicles": cfg.n_vehicles,
                   "n_distractors": cfg.n_distractors,
                   "labels": "-1 noise, 0 background, k>0 target id, -(1000+j) distractor j"})
        self.steps = 0
        self._poses: dict[int, Pose] = {}
        w, h = cfg.width_px, cfg.height_px
        self._probe_px = np.array([[0.0, 0.0, 1.0], [w, 0.0, 1.0], [0.0, h, 1.0], [w, h, 1.0],
                                   [w / 2, h / 2, 1.0]])

    @property
    def sensor(self) -> Sensor:
        return self._sensor

    @property
    def info(self) -> RecordingInfo:
        return self._info

    def __iter__(self) -> Iterator[EventBatch]:
        for batch, _ in self._run():
            yield batch

    def iter_labelled(self) -> Iterator[tuple[EventBatch, npt.NDArray[np.int32]]]:
        """Same stream as ``iter(self)``, with a label per event (see ``info.extra``)."""
        return self._run()

    def close(self) -> None:
        pass

    def __enter__(self) -> SimSource:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- geometry ---------------------------------------------------------------------------
    def _pose(self, t_us: int) -> Pose:
        """Vehicle pose, memoised: the step planner, renderer and side records share it."""
        pose = self._poses.get(t_us)
        if pose is None:
            if len(self._poses) > 8:
                self._poses.clear()
            pose = self._poses[t_us] = self.trajectory.pose(t_us * 1e-6)
        return pose

    def _camera_at(self, pose: Pose) -> tuple[np.ndarray, np.ndarray]:
        R_wc = self.camera.rot_world_cam(pose.roll_rad, pose.pitch_rad, pose.yaw_rad)
        return R_wc, np.array(pose.pos_m)

    def _step_us(self, t_us: int, guess_us: int) -> int:
        """Render step from ``t_us``: image motion of the ground (ego-motion incl. vibration,
        measured by projecting probe points between the two poses) and of visible targets
        stays <= ``max_step_px``; flicker and the vibration waveform are resolved."""
        cfg = self.cfg
        dt = int(min(max(guess_us, cfg.min_step_us), cfg.max_step_us))
        d_px = self._motion_px(t_us, dt)
        if d_px > cfg.max_step_px:
            dt = int(dt * cfg.max_step_px / d_px)
        if self.scene.lamps:
            dt = min(dt, int(1e6 / (cfg.flicker_hz * _FLICKER_SAMPLES)))
        if cfg.vibration_amp_deg > 0 and cfg.vibration_hz > 0:
            dt = min(dt, int(1e6 / (cfg.vibration_hz * _FLICKER_SAMPLES)))
        return int(min(max(dt, cfg.min_step_us), cfg.max_step_us))

    def _motion_px(self, t_us: int, dt_us: int) -> float:
        """Largest image displacement (px) of anything over ``[t, t + dt]``."""
        cfg = self.cfg
        t0, t1 = t_us * 1e-6, (t_us + dt_us) * 1e-6
        R0, C0 = self._camera_at(self._pose(t_us))
        R1, C1 = self._camera_at(self._pose(t_us + dt_us))
        M0 = self.camera.ray_map(R0)
        d = M0 @ self._probe_px.T  # (3, n) rays
        s = -C0[2] / np.minimum(d[2], -1e-9)
        g = C0[:, None] + s * d
        uv1, _ = self.camera.project(R1, C1, g.T)
        ego = float(np.max(np.hypot(*(uv1 - self._probe_px[:, :2]).T)))
        ppm = cfg.focal_px / max(float(C0[2]) - 1.8, 1.0)  # scale at head/roof height
        w, h = cfg.width_px, cfg.height_px
        obj = self.scene.max_light_speed_mps * ppm * (t1 - t0)
        tg_list = self.scene.targets
        if tg_list:
            pos = np.array([(*tg.state(t0)[:2], 0.0) for tg in tg_list])
            uv, _ = self.camera.project(R0, C0, pos)
            near = ((uv[:, 0] > -150) & (uv[:, 0] < w + 150)
                    & (uv[:, 1] > -150) & (uv[:, 1] < h + 150))
            for tg, in_view in zip(tg_list, near, strict=True):
                if in_view:
                    legs = 2.0 if tg.kind.value == "person" else 1.0  # a swinging leg: 2x body
                    obj = max(obj, (tg.speed + 2 * math.pi * tg.wobble_hz * tg.wobble_m)
                              * legs * ppm * (t1 - t0))
        obj = max(obj, self.scene.max_sway_mps * ppm * (t1 - t0))
        return max(ego, obj)

    def _part_table(self, t_s: float, R_wc: np.ndarray, C: np.ndarray) -> np.ndarray:
        rows = self.scene.parts(t_s)
        n = len(rows)
        tab = np.zeros((n, K.N_PART_COLS))
        if n == 0:
            return tab
        tab[:, :13] = rows
        # Re-order the generic columns: rows are (shape, mode, z, cx, cy, cos, sin, ha, hb,
        # albedo, label, tex_dx, tex_dy); PX_PER_M sits between label and tex offsets.
        tab[:, K.P_TEX_DY] = tab[:, 12]
        tab[:, K.P_TEX_DX] = tab[:, 11]
        z = tab[:, K.P_Z]
        cx, cy = tab[:, K.P_CX], tab[:, K.P_CY]
        co, si = tab[:, K.P_COS], tab[:, K.P_SIN]
        ha, hb = tab[:, K.P_HA], tab[:, K.P_HB]
        corners = np.empty((n, 4, 3))
        for k, (sa, sb) in enumerate(((1, 1), (1, -1), (-1, -1), (-1, 1))):
            corners[:, k, 0] = cx + sa * ha * co - sb * hb * si
            corners[:, k, 1] = cy + sa * ha * si + sb * hb * co
            corners[:, k, 2] = z
        uv, depth = self.camera.project(R_wc, C, corners)
        centre_depth = depth.mean(axis=1)
        tab[:, K.P_PX_PER_M] = self.cfg.focal_px / np.maximum(centre_depth, 1e-3)
        ok = np.all(depth > 1e-3, axis=1)
        w, h = self.cfg.width_px, self.cfg.height_px
        tab[:, K.P_X0] = np.clip(np.floor(uv[..., 0].min(axis=1)) - 1, 0, w)
        tab[:, K.P_Y0] = np.clip(np.floor(uv[..., 1].min(axis=1)) - 1, 0, h)
        tab[:, K.P_X1] = np.clip(np.ceil(uv[..., 0].max(axis=1)) + 2, 0, w)
        tab[:, K.P_Y1] = np.clip(np.ceil(uv[..., 1].max(axis=1)) + 2, 0, h)
        tab[~ok, K.P_X1] = tab[~ok, K.P_X0]  # behind the camera: nothing to scan
        return np.ascontiguousarray(tab)

    def _render(self, t_us: int, levels: list, inten: np.ndarray, illum: np.ndarray,
                label: np.ndarray) -> tuple[Pose, np.ndarray, np.ndarray]:
        cfg = self.cfg
        t_s = t_us * 1e-6
        pose = self._pose(t_us)
        R_wc, C = self._camera_at(pose)
        M = self.camera.ray_map(R_wc)
        tex, texel = mip_level(levels, cfg.ground_texel_m, C[2] / cfg.focal_px)
        lights = np.ascontiguousarray(self.scene.lights(t_s))
        sc = self.scene
        K.render_ground(M, C, tex, texel, lights, lights.shape[0], sc.base_illum, sc.sun_level,
                        cfg.width_px, cfg.height_px, inten, illum, label)
        parts = self._part_table(t_s, R_wc, C)
        K.render_parts(M, C, parts, parts.shape[0], tex, texel, sc.sun_level, cfg.width_px,
                       inten, illum, label)
        return pose, R_wc, C

    # -- side records ------------------------------------------------------------------------
    def truth_at(self, t_us: int) -> TruthSample:
        """Ground truth at any stream time (the stream carries it every truth period)."""
        t_s = t_us * 1e-6
        R_wc, C = self._camera_at(self._pose(t_us))
        items = self.scene.boxes_3d(t_s)
        targets = truth_boxes(items, lambda p: self.camera.project(R_wc, C, p),
                              self.cfg.width_px, self.cfg.height_px, self.cfg.visible_fraction)
        return TruthSample(t_us, targets)

    def telemetry_at(self, t_us: int) -> TelemetrySample:
        """Vehicle telemetry at any stream time (lat/lon by flat earth from the origin)."""
        p = self._pose(t_us)
        lat, lon = enu_to_latlon(p.pos_m[0], p.pos_m[1], self.cfg.origin_lat_deg,
                                 self.cfg.origin_lon_deg)
        return TelemetrySample(t_us, lat, lon, p.pos_m[2], p.pos_m, p.vel_mps,
                               p.roll_rad, p.pitch_rad, p.yaw_rad)

    # -- main loop ---------------------------------------------------------------------------
    def _run(self) -> Iterator[tuple[EventBatch, npt.NDArray[np.int32]]]:
        cfg = self.cfg
        w, h = cfg.width_px, cfg.height_px
        n_pix = w * h
        roads = tuple((round(tg.p0[0], 6), round(tg.p0[1], 6),
                       round(math.pi / 2 - tg.heading, 9))
                      for tg in self.scene.targets if tg.kind.value == "vehicle")
        levels = make_ground(cfg.seed, cfg.ground_tile_px, cfg.ground_texel_m, roads)
        rng_pix = np.random.default_rng([cfg.seed, 3])
        f32 = np.float32  # per-pixel state in single precision: half the memory traffic
        rng = np.random.default_rng([cfg.seed, 2])

        th_on = np.maximum(rng_pix.normal(cfg.contrast_on, cfg.contrast_sigma, n_pix),
                           0.02).astype(f32)
        th_off = np.maximum(rng_pix.normal(cfg.contrast_off, cfg.contrast_sigma, n_pix),
                            0.02).astype(f32)
        leak = (cfg.leak_rate_hz * th_on
                * np.clip(rng_pix.normal(1.0, 0.3, n_pix), 0.0, None)).astype(f32)
        n_hot = round(cfg.hot_pixel_fraction * n_pix)
        hot_pix = rng_pix.choice(n_pix, n_hot, replace=False).astype(np.int64)
        hot_rate = cfg.hot_pixel_rate_hz * rng_pix.uniform(0.5, 1.5, n_hot)
        phase = rng_pix.random(n_pix)

        inten = np.empty(n_pix, f32)
        illum = np.empty(n_pix, f32)
        lab_a = np.empty(n_pix, np.int32)
        lab_b = np.empty(n_pix, np.int32)
        self._render(-_PREROLL_US, levels, inten, illum, lab_a)
        lp = np.log(inten + f32(cfg.dark_level))
        mem = (lp - phase * th_on).astype(f32)  # random reset phase: no synchronous burst
        ref = lp.copy()
        # Last reset consistent with the random phase, had leak made all of it (labels).
        last_t = np.full(n_pix, -(10**12), np.int64)
        has_leak = leak > 0
        last_t[has_leak] = -(phase * th_on / np.where(has_leak, leak, 1.0) * 1e6)[has_leak]

        cap = max(n_pix // 2, 1 << 16)  # grown on demand
        bufs = _Buffers(cap)
        # float32 scalars keep the DVS pass in single precision (logf, not log).
        w_per_inten = cast(float, f32(2 * math.pi * cfg.cutoff_day_hz / _ILLUM_REF))
        w_min = cast(float, f32(2 * math.pi * cfg.cutoff_min_hz))
        dark = cast(float, f32(cfg.dark_level))
        night_ratio = cfg.night_illum_ratio
        log_span = math.log(1.0 / night_ratio)
        rate_max = max(cfg.night_shot_noise_hz, cfg.shot_noise_hz)
        t_end_us = round(cfg.duration_s * 1e6)
        counts = np.empty(cfg.max_step_us + 2, np.int64)
        # Pre-roll (events discarded): the sensor was running before the recording starts,
        # so pixels enter the stream in their steady state, not all freshly reset.
        t_us = -_PREROLL_US
        dt_guess = cfg.max_step_us
        while t_us < 0:
            dt = min(cfg.max_step_us, -t_us)  # coarse: only the settled state is kept
            lab_a, lab_b = lab_b, lab_a
            self._render(t_us + dt, levels, inten, illum, lab_a)
            start = 0
            while start < n_pix:
                start, _ = K.dvs_step(inten, lab_a, lab_b, lp, mem, ref, last_t, th_on, th_off,
                                      leak, dark, w_per_inten, w_min,
                                      cfg.refractory_us, t_us, dt, w, start, bufs.t, bufs.x,
                                      bufs.y, bufs.p, bufs.lab, 0)
            t_us += dt
        next_truth = 0
        next_tel = 0
        self.steps = 0
        while t_us < t_end_us:
            dt = min(self._step_us(t_us, dt_guess), t_end_us - t_us)
            dt_guess = dt * 5 // 4
            t1 = t_us + dt
            lab_a, lab_b = lab_b, lab_a  # lab_b: previous render
            self._render(t1, levels, inten, illum, lab_a)
            start, n = 0, 0
            while True:
                start, n = K.dvs_step(inten, lab_a, lab_b, lp, mem, ref, last_t, th_on, th_off,
                                      leak, dark, w_per_inten, w_min,
                                      cfg.refractory_us, t_us, dt, w, start, bufs.t, bufs.x,
                                      bufs.y, bufs.p, bufs.lab, n)
                if start >= n_pix:
                    break
                bufs.grow(2 * bufs.cap)
            # Noise: shot candidates at the night rate (thinned per pixel), hot pixels.
            n_shot = int(rng.poisson(rate_max * n_pix * dt * 1e-6))
            hot_n = rng.poisson(hot_rate * dt * 1e-6) if n_hot else np.zeros(0, np.int64)
            n_hot_ev = int(hot_n.sum())
            n_c = n_shot + n_hot_ev
            if n + n_c > bufs.cap:
                bufs.grow(2 * (n + n_c))
            if n_c:
                c_pix = np.empty(n_c, np.int64)
                c_pix[:n_shot] = rng.integers(0, n_pix, n_shot)
                c_pix[n_shot:] = np.repeat(hot_pix, hot_n)
                c_t = t_us + rng.integers(0, dt, n_c)
                c_p = rng.integers(0, 2, n_c).astype(np.uint8)
                c_u = rng.random(n_c)
                n = K.noise_step(c_pix, c_t, c_p, c_u, n_shot, illum, cfg.shot_noise_hz,
                                 rate_max, 1.0, log_span, last_t, cfg.refractory_us, w, bufs.t, bufs.x, bufs.y, bufs.p,
                                 bufs.lab, n)
            ev = np.empty(n, EVENT_DTYPE)
            labels = np.empty(n, np.int32)
            if n:
                K.counting_sort(bufs.t, bufs.x, bufs.y, bufs.p, bufs.lab, n, t_us, dt, counts,
                                bufs.st, bufs.sx, bufs.sy, bufs.sp, bufs.slab)
                ev["t"] = bufs.st[:n]
                ev["x"] = bufs.sx[:n]
                ev["y"] = bufs.sy[:n]
                ev["p"] = bufs.sp[:n]
                labels[:] = bufs.slab[:n]
            truth = []
            while next_truth < t1:
                truth.append(self.truth_at(next_truth))
                next_truth += cfg.truth_period_us
            tel = []
            while next_tel < t1:
                tel.append(self.telemetry_at(next_tel))
                next_tel += cfg.telemetry_period_us
            self.steps += 1
            yield EventBatch(ev, self._sensor, t_us, t1, tuple(truth), tuple(tel)), labels
            t_us = t1


class _Buffers:
    """Scratch event columns, grown (never shrunk) when a step produces more events."""

    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    p: np.ndarray
    lab: np.ndarray

    def __init__(self, cap: int) -> None:
        self.cap = 0
        self.grow(cap)

    def grow(self, cap: int) -> None:
        old = None if self.cap == 0 else (self.t, self.x, self.y, self.p, self.lab)
        self.t = np.empty(cap, np.int64)
        self.x = np.empty(cap, np.int16)
        self.y = np.empty(cap, np.int16)
        self.p = np.empty(cap, np.uint8)
        self.lab = np.empty(cap, np.int32)
        if old is not None:
            k = self.cap
            for dst, src in zip((self.t, self.x, self.y, self.p, self.lab), old, strict=True):
                dst[:k] = src[:k]
        self.st = np.empty(cap, np.int64)
        self.sx = np.empty(cap, np.int16)
        self.sy = np.empty(cap, np.int16)
        self.sp = np.empty(cap, np.uint8)
        self.slab = np.empty(cap, np.int32)
        self.cap = cap
