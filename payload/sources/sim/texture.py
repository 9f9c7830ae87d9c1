"""Procedural ground albedo: a square tile of texels (wrapping), with a mip pyramid.

Layers, each from the seed: a low-frequency land-cover map chooses grass, bare soil or
gravel (each with its own albedo and grain); power-law (1/f) multi-scale variation on top;
winding dirt paths with soft edges; asphalt roads (under the vehicles' routes) with bright
kerbs (hard straight edges) and dashed centre lines; a paved patio of concrete slabs with
dark joints and corners; scattered concrete pads. Albedo stays in [0.04, 0.65]. The spectral
layers wrap seamlessly; the drawn structures are laid out in the tile's own coordinates.
"""

from __future__ import annotations

import math
from collections import OrderedDict

import numpy as np
import numpy.typing as npt

F32 = npt.NDArray[np.float32]
F64 = npt.NDArray[np.float64]

_CACHE: OrderedDict[tuple, list[F32]] = OrderedDict()
_CACHE_MAX = 3


def _radial_freq(n: int, texel_m: float) -> F32:
    """|f| (cycles/m) on the rfft2 grid of an ``n x n`` tile."""
    f = np.fft.fftfreq(n, d=texel_m).astype(np.float32)
    fr = np.fft.rfftfreq(n, d=texel_m).astype(np.float32)
    rad = np.sqrt(f[:, None] ** 2 + fr[None, :] ** 2)
    rad[0, 0] = 1.0
    return rad


def _spectral(rng: np.random.Generator, rad: F32, beta: float, lo_m: float,
              hi_m: float) -> F32:
    """Unit-variance Gaussian field with amplitude ~ f^-beta between wavelengths hi..lo m."""
    n = rad.shape[0]
    amp = rad ** np.float32(-beta)
    amp *= np.exp(-((rad * np.float32(lo_m)) ** 2))  # fade out below lo_m (no pixel aliasing)
    amp *= 1.0 - np.exp(-((rad * np.float32(hi_m)) ** 2))  # and above hi_m
    amp[0, 0] = 0.0
    spec = np.empty(amp.shape, np.complex64)
    spec.real = rng.standard_normal(amp.shape, dtype=np.float32) * amp
    spec.imag = rng.standard_normal(amp.shape, dtype=np.float32) * amp
    field = np.fft.irfft2(spec, s=(n, n)).astype(np.float32)
    return field / (field.std() + 1e-12)


def _smoothstep(d: np.ndarray, width: float) -> np.ndarray:
    """0 -> 1 across ``[-width/2, width/2]`` of a signed distance (soft, antialiased edge)."""
    return np.clip(0.5 + d / width, 0.0, 1.0)


def _rect_sd(X: np.ndarray, Y: np.ndarray, cx: float, cy: float, ang: float, ha: float,
             hb: float) -> np.ndarray:
    """Signed distance (m, negative inside) to an oriented rectangle."""
    c, s = math.cos(ang), math.sin(ang)
    a = (X - cx) * c + (Y - cy) * s
    b = -(X - cx) * s + (Y - cy) * c
    return np.maximum(np.abs(a) - ha, np.abs(b) - hb)


def _window(n: int, texel_m: float, cx: float, cy: float, r_m: float) -> tuple[slice, slice]:
    """Rows/cols of the tile within ``r_m`` of a point (structures are drawn locally)."""
    def rng1(c: float) -> slice:
        lo = int(max(0, math.floor((c - r_m) / texel_m + n / 2)))
        hi = int(min(n, math.ceil((c + r_m) / texel_m + n / 2) + 1))
        return slice(lo, max(lo, hi))
    return rng1(cy), rng1(cx)


def make_ground(seed: int, n: int, texel_m: float,
                roads: tuple[tuple[float, float, float], ...]) -> list[F32]:
    """Return the mip pyramid (level 0 = ``n x n`` texels of ``texel_m``) of the ground.

    ``roads`` are lines ``(x_m, y_m, heading_rad)`` the vehicles drive along.
    """
    key = (seed, n, texel_m, roads)
    if key in _CACHE:
        _CACHE.move_to_end(key)
        return _CACHE[key]
    rng = np.random.default_rng([seed, 0x7E47])
    half = n * texel_m / 2
    ax = ((np.arange(n) + 0.5) * texel_m - half).astype(np.float32)
    X, Y = np.meshgrid(ax, ax)  # Y varies along rows, as tex[row=y, col=x]

    rad = _radial_freq(n, texel_m)
    cover = _spectral(rng, rad, 1.0, 4.0, 60.0)
    broad = _spectral(rng, rad, 1.1, 0.08, 20.0)
    white = rng.standard_normal((n, n), dtype=np.float32)
    # 2x2 box-summed white noise: texel-scale grain (grass blades, gravel), unit variance.
    grain = (white + np.roll(white, 1, 0) + np.roll(white, 1, 1)
             + np.roll(white, (1, 1), (0, 1))) * np.float32(0.5)
    del white  # each layer is dropped once used: a 2048^2 tile is 16 MB per array

    # Land cover: grass (dark, fine grain), soil (mid), gravel (bright, speckled).
    grass = 0.13 * np.exp(0.25 * broad + 0.08 * grain)
    soil = 0.24 * np.exp(0.22 * broad + 0.06 * grain)
    gravel = 0.36 * np.exp(0.12 * broad + 0.15 * grain)
    w_soil = _smoothstep(cover - 0.6, 0.3)
    w_gravel = _smoothstep(cover - 1.4, 0.2)
    del cover
    alb = grass * (1 - w_soil) + soil * w_soil
    del grass, soil, w_soil
    alb = alb * (1 - w_gravel) + gravel * w_gravel
    del gravel, w_gravel

    # Winding dirt paths: level sets of a slow field, soft 15 cm edges.
    path_field = _spectral(rng, rad, 2.0, 15.0, 80.0)
    gy, gx = np.gradient(path_field, texel_m)
    grad = np.hypot(gx, gy) + 1e-6
    del gx, gy
    for level in rng.uniform(-0.5, 0.5, 1):
        d = np.abs(path_field - level) / grad
        width = float(rng.uniform(0.6, 1.2))
        w = _smoothstep(width - d, 0.15)
        alb = alb * (1 - w) + 0.38 * np.exp(0.1 * broad + 0.08 * grain) * w
        del d, w
    del path_field, grad, rad

    # Paved patio near the origin: 60 cm slabs, per-slab shade, dark joints, hard border.
    pcx, pcy = rng.uniform(-8, 8, 2)
    ang = float(rng.uniform(0, math.pi))
    pha, phb = float(rng.uniform(3, 6)), float(rng.uniform(2.5, 4))
    win = _window(n, texel_m, pcx, pcy, math.hypot(pha, phb) + 0.2)
    Xw, Yw = X[win], Y[win]
    inside = _smoothstep(-_rect_sd(Xw, Yw, pcx, pcy, ang, pha, phb), 0.04)
    c, s = math.cos(ang), math.sin(ang)
    a = ((Xw - pcx) * c + (Yw - pcy) * s) / 0.6
    b = (-(Xw - pcx) * s + (Yw - pcy) * c) / 0.6
    ia, ib = np.floor(a), np.floor(b)
    shade = 0.42 + 0.06 * np.sin(ia * 12.9898 + ib * 78.233) * np.cos(ia * 4.1 - ib * 2.7)
    joint = np.minimum(np.abs(a - np.round(a)), np.abs(b - np.round(b))) * 0.6
    slab = np.where(joint < 0.015, 0.12, shade) * np.exp(0.05 * grain[win])
    alb[win] = alb[win] * (1 - inside) + slab * inside

    # Concrete pads and dark tarps: isolated hard corners anywhere in the tile.
    for _ in range(14):
        cx, cy = rng.uniform(-0.45, 0.45, 2) * 2 * half
        val = 0.55 if rng.random() < 0.7 else 0.06
        ha, hb = float(rng.uniform(0.5, 2.0)), float(rng.uniform(0.4, 1.5))
        win = _window(n, texel_m, cx, cy, math.hypot(ha, hb) + 0.2)
        sd = _rect_sd(X[win], Y[win], cx, cy, float(rng.uniform(0, math.pi)), ha, hb)
        w = _smoothstep(-sd, 0.04)
        alb[win] = alb[win] * (1 - w) + val * np.exp(0.04 * grain[win]) * w

    # Roads: asphalt, kerbs with hard edges, dashed centre line.
    for (rx, ry, hd) in roads:
        c, s = math.sin(hd), math.cos(hd)  # heading from North -> direction (east, north)
        along = (X - rx) * c + (Y - ry) * s
        across = -(X - rx) * s + (Y - ry) * c
        asphalt = 0.09 * np.exp(0.08 * broad + 0.1 * grain)
        w = _smoothstep(3.2 - np.abs(across), 0.04)
        alb = alb * (1 - w) + asphalt * w
        del asphalt, w
        kerb = _smoothstep(0.15 - np.abs(np.abs(across) - 3.35), 0.04)
        alb = alb * (1 - kerb) + 0.5 * kerb
        dash = _smoothstep(0.06 - np.abs(across), 0.04) * (np.mod(along, 9.0) < 3.0)
        alb = alb * (1 - dash) + 0.6 * dash
        del along, across, kerb, dash
    del X, Y, broad, grain

    tex = np.clip(alb, 0.04, 0.65).astype(np.float32)
    levels = [tex]
    while levels[-1].shape[0] > 64:
        t = levels[-1]
        levels.append(np.ascontiguousarray(
            0.25 * (t[0::2, 0::2] + t[1::2, 0::2] + t[0::2, 1::2] + t[1::2, 1::2])))
    _CACHE[key] = levels
    while len(_CACHE) > _CACHE_MAX:
        _CACHE.popitem(last=False)
    return levels


def mip_level(levels: list[F32], texel_m: float, m_per_px: float) -> tuple[F32, float]:
    """The finest level whose texel is at least half a pixel's footprint (limits aliasing)."""
    k = 0
    while k + 1 < len(levels) and texel_m * 2 ** (k + 1) <= m_per_px * 0.75:
        k += 1
    return levels[k], texel_m * 2**k
