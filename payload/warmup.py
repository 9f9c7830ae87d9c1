"""Compile (or load from numba's cache) every kernel of the pipeline before the payload arms.

A first call costs 0.5-0.9 s per kernel (DESIGN.md section 7). Done mid-flight it would stall
the first packages; worse, a SIGTERM that lands inside numba's compile/cache-load callbacks
is swallowed there. ``warm_up`` runs a throwaway pipeline and frame renderer, built from the
real config and sensor, on a short synthetic scene (a bright square crossing the sensor plus
background noise) that makes the stages produce output (corners, corner tracks, clusters,
frames), then compiles what the scene does not reach: the ground-frame APM, the gate's rules,
rate control's discard, and the tracking checker's and track mode's kernels (the detection
gate holds the scene's square back: it confirms no track).
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from payload.apm.ground import compile_kernels as compile_ground_kernels
from payload.clustering.gate import compile_kernels as compile_gate_kernels
from payload.config import PayloadConfig
from payload.events import EVENT_DTYPE, EventBatch, Sensor, concat_events
from payload.frames import EventFrameRenderer
from payload.pipeline import build_pipeline
from payload.rate.control import compile_kernels as compile_rate_kernels
from payload.tracking.stage import compile_kernels as compile_tracking_kernels

_STEP_US = 1_000  # one edge sweep per millisecond
_SLICE_US = 2_000


def synthetic_scene(sensor: Sensor, duration_us: int = 400_000, seed: int = 0
                    ) -> list[EventBatch]:
    """A 16 px square moving right at 100 px/s (ON at its leading edge, OFF at the trailing
    edge, 4 events per edge pixel per ms) over 0.05 % per-ms pixel noise, in 2 ms slices."""
    rng = np.random.default_rng(seed)
    side = max(4, min(16, sensor.width_px // 8, sensor.height_px // 8))
    y0 = sensor.height_px // 2 - side // 2
    ys = np.arange(y0, y0 + side)
    parts = []
    for k in range(duration_us // _STEP_US):
        t0 = k * _STEP_US
        x_lead = (int(sensor.width_px // 4 + k * 0.1) % max(1, sensor.width_px - side - 1)
                  + side)
        xs = np.concatenate([np.full(side, x_lead), np.full(side, x_lead - side),
                             np.arange(x_lead - side, x_lead), np.arange(x_lead - side, x_lead)])
        yy = np.concatenate([ys, ys, np.full(side, y0), np.full(side, y0 + side - 1)])
        # a sensor under ~6 px (a file stating a crop's size) has no room for the square:
        # on it, not beside it (per-pixel kernels index unchecked; 5 px wide divided by 0)
        xs, yy = np.clip(xs, 0, sensor.width_px - 1), np.clip(yy, 0, sensor.height_px - 1)
        pol = np.concatenate([np.ones(side), np.zeros(side), np.ones(2 * side)]).astype(np.uint8)
        xs, yy, pol = np.tile(xs, 4), np.tile(yy, 4), np.tile(pol, 4)
        n_noise = max(1, sensor.width_px * sensor.height_px // 2000)
        xs = np.concatenate([xs, rng.integers(0, sensor.width_px, n_noise)])
        yy = np.concatenate([yy, rng.integers(0, sensor.height_px, n_noise)])
        pol = np.concatenate([pol, rng.integers(0, 2, n_noise).astype(np.uint8)])
        ev = np.zeros(len(xs), EVENT_DTYPE)
        ev["t"] = t0 + np.sort(rng.integers(0, _STEP_US, len(xs)))
        ev["x"], ev["y"], ev["p"] = xs, yy, pol
        parts.append(ev)
    ev = concat_events(parts)
    edges = np.arange(0, duration_us + _SLICE_US, _SLICE_US)
    idx = np.searchsorted(ev["t"], edges)
    return [EventBatch(ev[idx[i]:idx[i + 1]], sensor, int(edges[i]), int(edges[i + 1]))
            for i in range(len(edges) - 1)]


def warm_up(cfg: PayloadConfig, sensor: Sensor) -> dict[str, float]:
    """Run every kernel once at ``sensor``'s size; returns ``{"warmup_s", "tracks",
    "frames"}`` (what the scene produced, so a caller can see the stages really ran)."""
    t0 = time.perf_counter()
    # no rate control: the scene is fed faster than real time and must not be thinned
    pipe = build_pipeline(dataclasses.replace(cfg, rate=dataclasses.replace(cfg.rate,
                                                                            control=False)),
                          sensor)
    frames = EventFrameRenderer(cfg.frames, sensor)
    n_tracks = n_frames = 0
    for batch in synthetic_scene(sensor):
        for r in pipe.feed(batch):
            n_tracks = max(n_tracks, len(r.tracks))
            n_frames += len(frames.process(r.package, r.tracks))
    pipe.flush()
    compile_ground_kernels()  # the scene has no camera model: the APM's ground path
    compile_gate_kernels()  # the scene's square is smaller than the polarity rule's bar
    compile_rate_kernels()  # rate control is off here: discard runs only under overload
    compile_tracking_kernels()  # the scene confirms no track: checker and track mode
    return {"warmup_s": round(time.perf_counter() - t0, 3), "tracks": float(n_tracks),
            "frames": float(n_frames)}
