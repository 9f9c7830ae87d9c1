"""``SimSource``: a simulated flight as an event stream with ground truth.

Each coarse step (image motion of the ground <= ``max_step_px``) is cut into sub-steps for
what moves faster (``planner.StepPlanner``). The ground's albedo is gathered from the texture
once per coarse step, at its end (its start is the previous step's end). The region of
interest (image boxes of every part and light pool over the step) is rendered at each
sub-step's end (albedo interpolated in time, illumination and parts at that instant; linear
intensity per pixel) and its pixels run the DVS model from render to render (events
interpolated in between); the rest of the frame is shaded once, at the coarse step's end,
and stepped once. Shot noise and hot pixels are added over the coarse step, its events sorted by time
and cut at the sub-step boundaries: one sub-step is one batch, so batches tile stream time
without gaps, with a natural span of ``min_step_us..max_step_us``. Each batch carries the
truth, telemetry and camera IMU samples (``imu.SimImu``) of its interval.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass
from typing import cast

import numpy as np
import numpy.typing as npt

from payload.config.schema import SimConfig
from payload.events import EVENT_DTYPE, EventBatch, Sensor
from payload.geodesy import enu_to_latlon
from payload.records import RecordingInfo, TelemetrySample, TruthSample
from payload.sources.base import SourceBase
from payload.sources.sim import _kernels as K
from payload.sources.sim.camera import PinholeCamera
from payload.sources.sim.imu import SimImu
from payload.sources.sim.planner import StepPlanner, light_rects
from payload.sources.sim.scene import Scene, truth_boxes
from payload.sources.sim.texture import make_ground, mip_level
from payload.sources.sim.texwin import GroundWindow
from payload.sources.sim.trajectory import Pose, Trajectory

LABEL_NOISE = -1
LABEL_BACKGROUND = 0
_ILLUM_REF = 0.3  # mid-grey ground in daylight: the reference of cutoff_day_hz
_PREROLL_US = 40_000  # simulated before t = 0 and discarded


class SimSource(SourceBase):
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
        # the camera's IMU model (samples at any time); its own generators, not rng
        self.imu = SimImu(cfg, self.trajectory, self.camera)
        self._info = RecordingInfo(
            source_kind="sim", sensor_name=self._sensor.name, width_px=cfg.width_px,
            height_px=cfg.height_px, lighting=cfg.lighting, motion=cfg.motion, has_truth=True,
            camera=self.camera.model, origin_lat_deg=cfg.origin_lat_deg,
            origin_lon_deg=cfg.origin_lon_deg,
            extra={"seed": cfg.seed, "altitude_m": cfg.altitude_m,
                   "vibration_hz": cfg.vibration_hz, "vibration_amp_deg": cfg.vibration_amp_deg,
                   "n_people": cfg.n_people, "n_vehicles": cfg.n_vehicles,
                   "n_distractors": cfg.n_distractors,
                   "labels": "-1 noise, 0 background, k>0 target id, -(1000+j) distractor j",
                   # the IMU is aligned with the camera (``imu.SimImu``)
                   **({"imu_to_camera": "x,y,z"} if cfg.imu_rate_hz > 0 else {})})
        self.steps = 0  # batches (sub-steps) of the last run
        self.frames = 0  # coarse steps (whole-frame renders) of the last run
        self._poses: dict[int, Pose] = {}
        self._cams: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self.planner = StepPlanner(cfg, self.camera, self.scene, self)
        self._ground_window = GroundWindow(cfg.width_px, cfg.height_px)

    def __iter__(self) -> Iterator[EventBatch]:
        for batch, _ in self._run():
            yield batch

    def iter_labelled(self) -> Iterator[tuple[EventBatch, npt.NDArray[np.int32]]]:
        """Same stream as ``iter(self)``, with a label per event (see ``info.extra``)."""
        return self._run()

    def close(self) -> None:
        pass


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

    def _camera_t(self, t_us: int) -> tuple[np.ndarray, np.ndarray]:
        """``(R_wc, C)`` at ``t_us``, memoised like :meth:`_pose` (the planner, the render
        and the truth ask for the same instants); callers must not modify them."""
        cam = self._cams.get(t_us)
        if cam is None:
            if len(self._cams) > 8:
                self._cams.clear()
            cam = self._cams[t_us] = self._camera_at(self._pose(t_us))
        return cam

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
        cam = self.camera
        K.part_boxes(tab, n, R_wc, C, cam.focal_px, cam.cx_px, cam.cy_px, cam.width_px,
                     cam.height_px)
        return tab

    def _frame(self, t_us: int, levels: list) -> _Frame:
        """Everything a render at ``t_us`` needs (pose, maps, lights, parts, their boxes)."""
        cfg = self.cfg
        t_s = t_us * 1e-6
        R_wc, C = self._camera_t(t_us)
        tex, texel = mip_level(levels, cfg.ground_texel_m, C[2] / cfg.focal_px)
        lights = np.ascontiguousarray(self.scene.lights(t_s))
        parts = self._part_table(t_s, R_wc, C)
        lboxes = light_rects(self.camera, R_wc, C, lights, cfg.width_px, cfg.height_px)
        boxes = np.concatenate([parts[:, K.P_X0:K.P_Y1 + 1].astype(np.int64), lboxes])
        M = self.camera.ray_map(R_wc)
        win, u0, v0 = self._ground_window.get(M, C, tex, texel)
        return _Frame(M, C, tex, texel, lights, lboxes, parts, boxes, win, u0, v0)

    def _albedo(self, fr: _Frame, alb: np.ndarray) -> None:
        """Ground albedo of the whole frame seen from ``fr``'s pose (0 where rays miss)."""
        n_pix = alb.shape[0]
        K.render_albedo_spans(fr.M, fr.C, fr.win, fr.tex.shape[0], fr.u0, fr.v0, fr.texel,
                              self.cfg.width_px, np.array([[0, n_pix]], np.int64), 1, alb)

    def _draw(self, fr: _Frame, spans: np.ndarray, n_spans: int, parts: bool, alb0: np.ndarray,
              alb1: np.ndarray, frac: float, inten: np.ndarray, illum: np.ndarray,
              lab_cur: np.ndarray, lab_prev: np.ndarray) -> None:
        """Render the pixels of ``spans`` at ``fr``'s time, the ground albedo interpolated
        ``frac`` of the way from ``alb0`` to ``alb1`` (previous labels kept in ``lab_prev``)."""
        sc = self.scene
        K.shade_spans(fr.M, fr.C, alb0, alb1, frac, fr.lights, fr.lights.shape[0], fr.lboxes,
                      sc.base_illum, sc.sun_level, self.cfg.width_px, spans, n_spans, inten,
                      illum, lab_cur, lab_prev)
        if parts:
            K.render_parts(fr.M, fr.C, fr.parts, fr.parts.shape[0], fr.tex, fr.texel,
                           sc.sun_level, self.cfg.width_px, inten, illum, lab_cur)

    # -- side records ------------------------------------------------------------------------
    def truth_at(self, t_us: int) -> TruthSample:
        """Ground truth at any stream time (the stream carries it every truth period)."""
        t_s = t_us * 1e-6
        R_wc, C = self._camera_t(t_us)
        items = self.scene.boxes_3d(t_s)
        rows, owner = self.scene.drawn_rows(t_s, [it[0] for it in items])
        bounds = np.empty((len(items), 5))
        cam = self.camera
        K.outline_bounds(rows, owner, len(items), R_wc, C, cam.focal_px, cam.cx_px, cam.cy_px,
                         bounds)
        targets = truth_boxes(items, bounds, self.cfg.width_px, self.cfg.height_px,
                              self.cfg.visible_fraction, C, self.scene.crowns(t_s),
                              self.cfg.occluded_fraction_max)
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
        # numpy's rounding (scale, rint, unscale) for the positions, as when they were
        # numpy scalars: Python's round() can differ in the last bit, and the roads are
        # drawn into the texture.
        roads = tuple((float(np.round(tg.p0[0], 6)), float(np.round(tg.p0[1], 6)),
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
        lab_cur = np.zeros(n_pix, np.int32)
        lab_prev = np.zeros(n_pix, np.int32)
        whole = np.array([[0, n_pix]], np.int64)
        # Ground albedo at the current time and at the end of the coarse step (swapped).
        alb0 = np.empty(n_pix, f32)
        alb1 = np.empty(n_pix, f32)
        fr = self._frame(-_PREROLL_US, levels)
        self._albedo(fr, alb0)
        self._draw(fr, whole, 1, True, alb0, alb0, 1.0, inten, illum, lab_cur, lab_prev)
        lp = np.log(inten + f32(cfg.dark_level))
        mem = (lp - phase * th_on).astype(f32)  # random reset phase: no synchronous burst
        ref = lp.copy()
        # Last reset consistent with the random phase, had leak made all of it (labels).
        last_t = np.full(n_pix, -(10**12), np.int64)
        has_leak = leak > 0
        last_t[has_leak] = -(phase * th_on / np.where(has_leak, leak, 1.0) * 1e6)[has_leak]

        cap = max(n_pix // 2, 1 << 16)  # grown on demand
        bufs = _Buffers(cap)
        # float32 scalars keep the DVS pass in single precision.
        w_per_inten = cast(float, f32(2 * math.pi * cfg.cutoff_day_hz / _ILLUM_REF))
        w_min = cast(float, f32(2 * math.pi * cfg.cutoff_min_hz))
        dark = cast(float, f32(cfg.dark_level))

        def dvs(spans: np.ndarray, n_spans: int, t0_us: int, dt_us: int, n: int) -> int:
            start = 0
            while True:
                start, n = K.dvs_spans(inten, lab_cur, lab_prev, lp, mem, ref, last_t, th_on,
                                       th_off, leak, dark, w_per_inten, w_min,
                                       cfg.refractory_us, t0_us, dt_us, w, spans, n_spans,
                                       start, bufs.t, bufs.x, bufs.y, bufs.p, bufs.lab, n)
                if start >= n_pix:
                    return n
                bufs.grow(2 * bufs.cap)

        night_ratio = cfg.night_illum_ratio
        log_span = math.log(1.0 / night_ratio)
        rate_max = max(cfg.night_shot_noise_hz, cfg.shot_noise_hz)
        t_end_us = round(cfg.duration_s * 1e6)
        sc = self.scene
        # The ground's light (as shade_spans stores it) at or above the day level: every
        # pixel's shot rate is the day rate unless a ray misses the ground.
        day_lit = float(f32(sc.base_illum + sc.sun_level)) >= 1.0
        corner_px = np.array([[0.0, 0.0, 1.0], [w, 0.0, 1.0], [0.0, h, 1.0], [w, h, 1.0]])
        counts = np.empty(cfg.max_step_us + 2, np.int64)
        cover = np.zeros(n_pix + 1, np.int32)
        mark = np.zeros(n_pix, np.int32)  # noise_events' scratch
        roi = np.empty((n_pix // 2 + 1, 2), np.int64)
        rest = np.empty((n_pix // 2 + 1, 2), np.int64)
        # Pre-roll (events discarded): the sensor was running before the recording starts,
        # so pixels enter the stream in their steady state, not all freshly reset.
        t_us = -_PREROLL_US
        while t_us < 0:
            dt = min(cfg.max_step_us, -t_us)  # coarse: only the settled state is kept
            fr = self._frame(t_us + dt, levels)
            self._albedo(fr, alb1)
            self._draw(fr, whole, 1, True, alb1, alb1, 1.0, inten, illum, lab_cur, lab_prev)
            dvs(whole, 1, t_us, dt, 0)
            alb0, alb1 = alb1, alb0
            t_us += dt
        next_truth = 0
        next_tel = 0
        imu = SimImu(cfg, self.trajectory, self.camera)  # per run: two iterations may overlap
        self.steps = self.frames = 0
        dt_guess = cfg.max_step_us
        while t_us < t_end_us:
            dt, n_sub = self.planner.plan(t_us, dt_guess)
            dt_guess = dt * 5 // 4
            dt = min(dt, t_end_us - t_us)
            n_sub = max(1, min(n_sub, dt // cfg.min_step_us))
            bounds = [t_us + (j * dt) // n_sub for j in range(n_sub + 1)]
            frames = [self._frame(b, levels) for b in bounds[1:]]
            fr_end = frames[-1]
            # Noise: shot candidates drawn at the night rate and thinned per pixel to its own
            # rate, or at the day rate when the whole frame is lit at least at day level (a
            # corner ray missing the ground may show the darker sky; light pools only add):
            # a day step then draws ~0.2 Hz of candidates per pixel instead of 3.5 and
            # thins none. Night and dynamic lighting make the same random draws as before.
            # Drawn before the DVS pass, which moves their pixels' last event times on: a
            # candidate must keep the refractory period from the events before the step too.
            sky = bool((corner_px @ fr_end.M.T)[:, 2].max() >= -1e-9)
            rate_cand = rate_max if sky or not day_lit else cfg.shot_noise_hz
            n_shot = int(rng.poisson(rate_cand * n_pix * dt * 1e-6))
            hot_n = rng.poisson(hot_rate * dt * 1e-6) if n_hot else np.zeros(0, np.int64)
            n_hot_ev = int(hot_n.sum())
            n_c = n_shot + n_hot_ev
            if n_c:
                c_pix = np.empty(n_c, np.int64)
                c_pix[:n_shot] = rng.integers(0, n_pix, n_shot)
                c_pix[n_shot:] = np.repeat(hot_pix, hot_n)
                c_t = t_us + rng.integers(0, dt, n_c)
                c_p = rng.integers(0, 2, n_c).astype(np.uint8)
                c_u = rng.random(n_c)
                c_last = last_t[c_pix]
            n = 0
            if n_sub == 1:
                fr = fr_end
                self._albedo(fr, alb1)
                self._draw(fr, whole, 1, True, alb1, alb1, 1.0, inten, illum, lab_cur, lab_prev)
                n = dvs(whole, 1, t_us, dt, 0)
            else:
                # The ground moves < max_step_px over the coarse step: its albedo is gathered
                # at the end and interpolated from the start for the sub-steps.
                self._albedo(fr_end, alb1)
                # Region of interest: every part / light box at the step's start and sub-steps.
                boxes = np.concatenate([fr.boxes] + [f.boxes for f in frames])
                n_roi, n_rest = K.rect_spans(boxes, boxes.shape[0], w, cover, roi, rest)
                for j, fj in enumerate(frames):
                    frac = (bounds[j + 1] - t_us) / dt
                    self._draw(fj, roi, n_roi, True, alb0, alb1, frac, inten, illum, lab_cur,
                               lab_prev)
                    n = dvs(roi, n_roi, bounds[j], bounds[j + 1] - bounds[j], n)
                fr = fr_end
                self._draw(fr, rest, n_rest, False, alb1, alb1, 1.0, inten, illum, lab_cur,
                           lab_prev)
                n = dvs(rest, n_rest, t_us, dt, n)
            alb0, alb1 = alb1, alb0
            self.frames += 1
            if n + n_c > bufs.cap:
                bufs.grow(2 * (n + n_c))
            if n_c:
                # this step's DVS events are bufs[:n]: no candidate within the refractory
                # period of any of them either
                n = K.noise_events(c_pix, c_t, c_p, c_u, n_shot, c_last, illum,
                                   cfg.shot_noise_hz, rate_max, rate_cand, 1.0, log_span,
                                   last_t, cfg.refractory_us, w, bufs.t, bufs.x, bufs.y,
                                   bufs.p, bufs.lab, 0, n, mark)
            # Sorted straight into the batch's fields (strided views: no copies); zeros, so
            # the dtype's padding bytes are the same on every run.
            ev = np.zeros(n, EVENT_DTYPE)
            labels = np.empty(n, np.int32)
            if n:
                K.counting_sort(bufs.t, bufs.x, bufs.y, bufs.p, bufs.lab, n, t_us, dt, counts,
                                ev["t"], ev["x"], ev["y"], ev["p"], labels)
            cuts = np.searchsorted(ev["t"], bounds) if n_sub > 1 else [0, n]
            for j in range(n_sub):
                t0, t1 = bounds[j], bounds[j + 1]
                truth = []
                while next_truth < t1:
                    truth.append(self.truth_at(next_truth))
                    next_truth += cfg.truth_period_us
                tel = []
                while next_tel < t1:
                    tel.append(self.telemetry_at(next_tel))
                    next_tel += cfg.telemetry_period_us
                self.steps += 1
                a, b = int(cuts[j]), int(cuts[j + 1])
                yield (EventBatch(ev[a:b], self._sensor, t0, t1, tuple(truth), tuple(tel),
                                  imu.until(t1)), labels[a:b])
            t_us += dt


@dataclass(frozen=True, slots=True)
class _Frame:
    """Render inputs at one instant; ``boxes`` (n, 4) are the pixel boxes of its parts and
    light pools (x0, y0, x1, y1 exclusive): what can differ from the bare lit ground
    (``lboxes``: the light pools' alone, in ``lights`` order);
    ``win`` is the texture window under the camera, tile texel ``(v0, u0)`` at its origin."""

    M: np.ndarray
    C: np.ndarray
    tex: np.ndarray
    texel: float
    lights: np.ndarray
    lboxes: np.ndarray
    parts: np.ndarray
    boxes: np.ndarray
    win: np.ndarray
    u0: int
    v0: int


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
        self.cap = cap
