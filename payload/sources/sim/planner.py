"""Render-step planning: a coarse step for the whole frame, a fine one for what moves.

The frame's background (textured ground under ego-motion and vibration) only needs a step
whose image motion stays below ``max_step_px``; targets, swaying crowns and moving or
flickering lights need a finer one. So each coarse step is cut into ``k`` equal sub-steps:
the region of interest (image boxes of every part and light pool at every sub-step) is
rendered and stepped ``k`` times, the rest of the frame once. One sub-step is one batch.
"""

from __future__ import annotations

import math
from typing import Protocol

import numpy as np

from payload._numba import njit
from payload.config.schema import SimConfig
from payload.sources.sim.camera import PinholeCamera
from payload.sources.sim.scene import Scene
from payload.sources.sim.trajectory import Pose

_FLICKER_SAMPLES = 8  # render steps per flicker (and vibration) period


class _Poses(Protocol):
    def _pose(self, t_us: int) -> Pose: ...

    def _camera_t(self, t_us: int) -> tuple[np.ndarray, np.ndarray]: ...


class StepPlanner:
    """Chooses ``(coarse_us, n_sub)`` from ``t_us``; deterministic (a function of time)."""

    def __init__(self, cfg: SimConfig, camera: PinholeCamera, scene: Scene, poses: _Poses) -> None:
        self.cfg = cfg
        self.camera = camera
        self.scene = scene
        self.poses = poses
        w, h = cfg.width_px, cfg.height_px
        self._probe_px = np.array([[0.0, 0.0, 1.0], [w, 0.0, 1.0], [0.0, h, 1.0], [w, h, 1.0],
                                   [w / 2, h / 2, 1.0]])

    def _camera_at(self, t_us: int) -> tuple[np.ndarray, np.ndarray]:
        return self.poses._camera_t(t_us)

    def plan(self, t_us: int, guess_us: int) -> tuple[int, int]:
        """Coarse step (ego-motion incl. vibration <= ``max_step_px``, vibration waveform
        resolved) and the number of sub-steps that keeps object motion (visible targets,
        legs at 2x body speed, swaying crowns, light spots) <= ``max_step_px`` and resolves
        lamp flicker, each sub-step at least ``min_step_us``."""
        cfg = self.cfg
        dt = int(min(max(guess_us, cfg.min_step_us), cfg.max_step_us))
        d_px = self.ego_px(t_us, dt)
        if d_px > cfg.max_step_px:
            dt = int(dt * cfg.max_step_px / d_px)
        if cfg.vibration_amp_deg > 0 and cfg.vibration_hz > 0:
            dt = min(dt, int(1e6 / (cfg.vibration_hz * _FLICKER_SAMPLES)))
        dt = int(min(max(dt, cfg.min_step_us), cfg.max_step_us))
        fine = dt
        speed = self.object_px_per_s(t_us)
        if speed > 0:
            fine = min(fine, int(cfg.max_step_px / speed * 1e6))
        if self.scene.lamps:
            fine = min(fine, int(1e6 / (cfg.flicker_hz * _FLICKER_SAMPLES)))
        fine = max(fine, cfg.min_step_us)
        n_sub = max(1, min(-(-dt // fine), dt // cfg.min_step_us))
        return dt, n_sub

    def ego_px(self, t_us: int, dt_us: int) -> float:
        """Largest image displacement (px) of the ground over ``[t, t + dt]``."""
        R0, C0 = self._camera_at(t_us)
        R1, C1 = self._camera_at(t_us + dt_us)
        d = self.camera.ray_map(R0) @ self._probe_px.T  # (3, n) rays
        s = -C0[2] / np.minimum(d[2], -1e-9)
        g = C0[:, None] + s * d
        uv1, _ = self.camera.project(R1, C1, g.T)
        return float(np.max(np.hypot(*(uv1 - self._probe_px[:, :2]).T)))

    def object_px_per_s(self, t_us: int) -> float:
        """Fastest image speed (px/s) of a moving object or light spot near the view."""
        cfg = self.cfg
        R0, C0 = self._camera_at(t_us)
        ppm = cfg.focal_px / max(float(C0[2]) - 1.8, 1.0)  # scale at head/roof height
        w, h = cfg.width_px, cfg.height_px
        speed = max(self.scene.max_light_speed_mps, self.scene.max_sway_mps)
        tg_list = self.scene.targets
        if tg_list:
            t_s = t_us * 1e-6
            pos = np.array([(*tg.state(t_s)[:2], 0.0) for tg in tg_list])
            uv, _ = self.camera.project(R0, C0, pos)
            near = ((uv[:, 0] > -150) & (uv[:, 0] < w + 150)
                    & (uv[:, 1] > -150) & (uv[:, 1] < h + 150))
            for tg, in_view in zip(tg_list, near, strict=True):
                if in_view:
                    legs = 2.0 if tg.kind.value == "person" else 1.0  # a swinging leg: 2x body
                    speed = max(speed, (tg.speed + 2 * math.pi * tg.wobble_hz * tg.wobble_m)
                                * legs)
        return speed * ppm


def light_rects(camera: PinholeCamera, R_wc: np.ndarray, C: np.ndarray, lights: np.ndarray,
                width: int, height: int) -> np.ndarray:
    """Pixel boxes ``(x0, y0, x1, y1)`` (clipped, exclusive) of the light pools' squares."""
    n = lights.shape[0]
    if n == 0:
        return np.zeros((0, 4), np.int64)
    corners = np.empty((n, 4, 3))
    pool_corners(lights, corners)
    uv, depth = camera.project(R_wc, C, corners)
    out = np.empty((n, 4), np.int64)
    clip_boxes(uv, depth, width, height, out)  # _clip_boxes in one call (~50 -> 2 us)
    return out


def _clip_boxes(uv: np.ndarray, ok: np.ndarray, width: int, height: int) -> np.ndarray:
    """Numpy reference of :func:`clip_boxes` (the tests compare the two)."""
    out = np.empty((uv.shape[0], 4), np.int64)
    out[:, 0] = np.clip(np.floor(uv[..., 0].min(axis=1)) - 1, 0, width)
    out[:, 1] = np.clip(np.floor(uv[..., 1].min(axis=1)) - 1, 0, height)
    out[:, 2] = np.clip(np.ceil(uv[..., 0].max(axis=1)) + 2, 0, width)
    out[:, 3] = np.clip(np.ceil(uv[..., 1].max(axis=1)) + 2, 0, height)
    # a pool partly behind the camera (steep tilt): take the whole frame, never too little
    out[~ok] = (0, 0, width, height)
    return out


@njit
def pool_corners(lights: np.ndarray, out: np.ndarray) -> None:
    """Corners ``(cx +- r, cy +- r, 0)`` of each light pool's square into ``out`` (n, 4, 3),
    in the order ``(+, +), (+, -), (-, -), (-, +)`` (``cx + (-r)`` is ``cx - r`` exactly)."""
    for k in range(lights.shape[0]):
        cx = lights[k, 0]
        cy = lights[k, 1]
        r = lights[k, 2]
        out[k, 0, 0] = cx + r
        out[k, 0, 1] = cy + r
        out[k, 1, 0] = cx + r
        out[k, 1, 1] = cy - r
        out[k, 2, 0] = cx - r
        out[k, 2, 1] = cy - r
        out[k, 3, 0] = cx - r
        out[k, 3, 1] = cy + r
        for c in range(4):
            out[k, c, 2] = 0.0


@njit
def clip_boxes(uv: np.ndarray, depth: np.ndarray, width: int, height: int,
               out: np.ndarray) -> None:
    """:func:`_clip_boxes` of ``uv`` (n, m, 2) with ``ok = all(depth > 1e-3)`` per row,
    into ``out`` (n, 4) int64: the same floor / min / max / clip, so the same boxes."""
    for k in range(uv.shape[0]):
        u_lo = uv[k, 0, 0]
        u_hi = uv[k, 0, 0]
        v_lo = uv[k, 0, 1]
        v_hi = uv[k, 0, 1]
        ok = True
        for c in range(uv.shape[1]):
            u_lo = min(u_lo, uv[k, c, 0])
            u_hi = max(u_hi, uv[k, c, 0])
            v_lo = min(v_lo, uv[k, c, 1])
            v_hi = max(v_hi, uv[k, c, 1])
            ok = ok and depth[k, c] > 1e-3
        if ok:
            out[k, 0] = int(min(max(np.floor(u_lo) - 1.0, 0.0), width))
            out[k, 1] = int(min(max(np.floor(v_lo) - 1.0, 0.0), height))
            out[k, 2] = int(min(max(np.ceil(u_hi) + 2.0, 0.0), width))
            out[k, 3] = int(min(max(np.ceil(v_hi) + 2.0, 0.0), height))
        else:
            out[k, 0] = 0
            out[k, 1] = 0
            out[k, 2] = width
            out[k, 3] = height
