"""Small constructed event scenes with known content, shared by the detection-stage tests.

A frame-based DVS model in numpy (vectorised per render step, never per event): log intensity
is rendered every ``step_us``; each pixel emits one event per contrast-threshold crossing, with
times spread uniformly inside the step. Labels: 1 target, 0 background, -1 noise.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from scipy import ndimage

from payload.events import EVENT_DTYPE, EventBatch, Sensor

LogImageFn = Callable[[float], tuple[np.ndarray, np.ndarray]]


def texture(width: int, height: int, seed: int, margin: int = 16) -> np.ndarray:
    """Multi-scale ground texture as log albedo in [log 0.05, log 0.6] (with a margin)."""
    rng = np.random.default_rng(seed)
    h, w = height + 2 * margin, width + 2 * margin
    tex = np.zeros((h, w))
    for sigma, amp in ((1.0, 0.5), (3.0, 1.0), (8.0, 1.0)):
        layer = ndimage.gaussian_filter(rng.standard_normal((h, w)), sigma)
        tex += amp * layer / (layer.std() + 1e-12)
    tex = (tex - tex.min()) / (tex.max() - tex.min())
    return np.log(0.05 + 0.55 * tex)


def sample_shifted(tex: np.ndarray, dx: float, dy: float, width: int, height: int,
                   margin: int = 16) -> np.ndarray:
    """Bilinear sample of ``tex`` shifted by (dx, dy) px."""
    yy, xx = np.mgrid[0:height, 0:width].astype(np.float64)
    return ndimage.map_coordinates(tex, [yy + margin + dy, xx + margin + dx], order=1)


def dvs_events(render: LogImageFn, width: int, height: int, duration_us: int,
               step_us: int = 500, contrast: float = 0.25, noise_hz_per_px: float = 0.3,
               seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Events and labels of the scene ``render(t_s) -> (log_image, target_mask)``."""
    rng = np.random.default_rng(seed)
    ref, _ = render(0.0)
    ref = ref.copy()
    ts, xs, ys, ps, labels = [], [], [], [], []
    for t_us in range(step_us, duration_us + 1, step_us):
        img, target = render(t_us * 1e-6)
        diff = img - ref
        n = np.floor(np.abs(diff) / contrast).astype(np.int64)
        yy, xx = np.nonzero(n)
        if yy.size:
            k = n[yy, xx]
            sign = np.sign(diff[yy, xx])
            ref[yy, xx] += sign * k * contrast
            rep = np.repeat(np.arange(yy.size), k)
            ts.append(t_us - rng.integers(0, step_us, rep.size))
            xs.append(xx[rep])
            ys.append(yy[rep])
            ps.append((sign[rep] > 0).astype(np.uint8))
            labels.append(target[yy, xx][rep].astype(np.int32))
    n_noise = rng.poisson(noise_hz_per_px * width * height * duration_us * 1e-6)
    ts.append(rng.integers(0, duration_us, n_noise))
    xs.append(rng.integers(0, width, n_noise))
    ys.append(rng.integers(0, height, n_noise))
    ps.append(rng.integers(0, 2, n_noise).astype(np.uint8))
    labels.append(np.full(n_noise, -1, dtype=np.int32))
    t = np.concatenate(ts)
    order = np.argsort(t, kind="stable")
    ev = np.empty(t.size, dtype=EVENT_DTYPE)
    ev["t"] = t[order]
    ev["x"] = np.concatenate(xs)[order]
    ev["y"] = np.concatenate(ys)[order]
    ev["p"] = np.concatenate(ps)[order]
    return ev, np.concatenate(labels)[order]


def vibrating_scene(width: int = 346, height: int = 260, amp_px: float = 1.0,
                    freq_hz: float = 25.0, blob: tuple[float, float, float] | None = None,
                    blob_radius_px: float = 6.0, blob_contrast: float = 1.0,
                    seed: int = 0) -> LogImageFn:
    """Textured ground vibrating by ``amp_px`` at ``freq_hz``; optional blob ``(x0, y0, vx_px_s)``
    moving along x (with the vibration, as a target on the ground would)."""
    tex = texture(width, height, seed)
    yy, xx = np.mgrid[0:height, 0:width]

    def render(t_s: float) -> tuple[np.ndarray, np.ndarray]:
        ph = 2 * np.pi * freq_hz * t_s
        dx, dy = amp_px * np.sin(ph), amp_px * np.sin(1.3 * ph + 0.5)
        img = sample_shifted(tex, dx, dy, width, height)
        mask = np.zeros((height, width), dtype=bool)
        if blob is not None:
            bx = blob[0] + blob[2] * t_s - dx
            by = blob[1] - dy
            mask = (xx - bx) ** 2 + (yy - by) ** 2 <= blob_radius_px**2
            img = np.where(mask, img - blob_contrast, img)
        return img, mask

    return render


def as_batches(ev: np.ndarray, sensor: Sensor, span_us: int) -> list[EventBatch]:
    """Cut ``ev`` into gap-free batches of ``span_us``."""
    t_end = int(ev["t"][-1]) + 1 if len(ev) else span_us
    out = []
    for t0 in range(0, t_end, span_us):
        i0, i1 = np.searchsorted(ev["t"], [t0, t0 + span_us])
        out.append(EventBatch(ev[i0:i1], sensor, t0, t0 + span_us))
    return out
