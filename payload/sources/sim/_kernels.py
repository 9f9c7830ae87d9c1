"""Per-pixel kernels of the simulator: scene rendering, regions of interest; DVS and the
factored ground render (``_ground_kernels``: albedo x illumination) re-exported.

Every function takes contiguous arrays and scalars, mutates the state arrays handed in and
never allocates per pixel or per event. Pure-Python twins live in
``tests/kernels/test_sim_kernels.py``.

Conventions: images are flat ``h*w`` arrays in raster order. ``M`` (3x3, row-major) maps a
homogeneous pixel ``(u, v, 1)`` (pixel centres at integer + 0.5) to a world-frame ray
direction, ``C`` is the camera centre in world ENU metres; a ray meets the plane ``z = h``
at ``C + s d`` with ``s = (h - C_z) / d_z``.

Part table (``parts``, float64, one row per primitive, columns ``P_*``): ellipses and
rectangles lying in a horizontal plane, painted with an albedo (lit by the pixel's
illumination), a texture (vegetation), or as a shadow (removes the sun's share).
"""

from __future__ import annotations

import math

import numpy as np

from payload._numba import njit
from payload.sources.sim._dvs_kernels import counting_sort, dvs_spans, dvs_step, noise_step
from payload.sources.sim._ground_kernels import rect_spans, render_albedo_spans, shade_spans

__all__ = ["copy_spans", "counting_sort", "dvs_spans", "dvs_step", "ground_window", "mark_rects",
           "mask_spans", "noise_step", "rect_spans", "render_albedo_spans", "render_ground",
           "render_ground_spans", "render_parts", "sample_texture", "shade_spans"]

# Columns of the part table.
P_SHAPE = 0  # 0 ellipse, 1 rectangle
P_MODE = 1  # 0 albedo, 1 shadow, 2 textured (albedo scales the ground texture)
P_Z = 2  # plane height above ground, m
P_CX = 3
P_CY = 4  # centre, world m
P_COS = 5
P_SIN = 6  # heading of the part's "a" axis (ENU)
P_HA = 7
P_HB = 8  # half extents along a and b, m
P_ALBEDO = 9
P_LABEL = 10
P_PX_PER_M = 11  # image scale at the part's plane (antialiasing width)
P_TEX_DX = 12
P_TEX_DY = 13  # texture offset, m (leaves move with the crown)
P_X0 = 14
P_Y0 = 15
P_X1 = 16
P_Y1 = 17  # pixel bounding box to scan (x1, y1 exclusive)
N_PART_COLS = 18

# Columns of the light table.
L_CX = 0
L_CY = 1
L_R = 2  # radius of the pool, m (smooth compact falloff)
L_LEVEL = 3  # illumination at the centre (day sun+sky = 1), flicker already applied
N_LIGHT_COLS = 4


@njit
def sample_texture(tex: np.ndarray, texel_m: float, x_m: float, y_m: float) -> float:
    """Bilinear sample of a square power-of-two tile that wraps, centred on the origin."""
    n = tex.shape[0]
    mask = n - 1
    u = x_m / texel_m + 0.5 * n - 0.5
    v = y_m / texel_m + 0.5 * n - 0.5
    fu = math.floor(u)
    fv = math.floor(v)
    au = u - fu
    av = v - fv
    iu = int(fu) & mask
    iv = int(fv) & mask
    iu1 = (iu + 1) & mask
    iv1 = (iv + 1) & mask
    top = tex[iv, iu] * (1.0 - au) + tex[iv, iu1] * au
    bot = tex[iv1, iu] * (1.0 - au) + tex[iv1, iu1] * au
    return top * (1.0 - av) + bot * av


@njit
def render_ground_spans(M: np.ndarray, C: np.ndarray, win: np.ndarray, tile_n: int, u0: int,
                        v0: int, texel_m: float, lights: np.ndarray, n_lights: int,
                        base_illum: float, sun_level: float, width: int, spans: np.ndarray,
                        n_spans: int, inten: np.ndarray, illum: np.ndarray,
                        label: np.ndarray) -> None:
    """Render the lit ground on the pixels of ``spans[:n_spans]`` (flat ``[i0, i1)``).

    ``inten = albedo * illum`` (linear), label 0. ``illum`` is sky/base light + sun + light
    pools (no shadows yet): objects use it too. Per row: ray/ground intersection, then each
    light pool, then the bilinear texture lookup (:func:`sample_texture` of the
    ``tile_n``-texel tile), each a branch-free loop (LLVM vectorises the first two).

    The texels come from ``win``, a window of the tile whose texel ``(0, 0)`` is the tile's
    ``(v0, u0)`` (wrapping) and which holds every texel the spans need plus one row and
    column (:func:`ground_window`): the camera footprint is a small part of the tile, and a
    contiguous copy of it stays in cache. Indices are clamped into the window (only pixels
    whose ray misses the ground, whose value is discarded, can reach the clamp).
    """
    n = tile_n
    mask = n - 1
    wh = win.shape[0]
    ww = win.shape[1]
    flat = win.ravel()
    inv = 1.0 / texel_m
    off = 0.5 * n - 0.5
    cx, cy, cz = C[0], C[1], C[2]
    m00, m10, m20 = M[0, 0], M[1, 0], M[2, 0]
    e0 = base_illum + sun_level
    gxs = np.empty(width)
    gys = np.empty(width)
    es = np.empty(width)
    for sp in range(n_spans):
        i0 = spans[sp, 0]
        i1 = spans[sp, 1]
        v = i0 // width
        while v * width < i1:
            base = v * width
            ua = max(i0 - base, 0)
            ub = min(i1 - base, width)
            vc = v + 0.5
            # Row-constant parts of the ray direction.
            r0 = M[0, 1] * vc + M[0, 2]
            r1 = M[1, 1] * vc + M[1, 2]
            r2 = M[2, 1] * vc + M[2, 2]
            for u in range(ua, ub):
                uc = u + 0.5
                dz = m20 * uc + r2
                # above the horizon the ray misses the ground: any finite point, masked below
                s = -cz * (dz if dz < -1e-9 else -1.0) ** -1.0  # 1 / x, vectorisable
                gxs[u] = cx + s * (m00 * uc + r0)
                gys[u] = cy + s * (m10 * uc + r1)
                es[u] = e0
            for j in range(n_lights):
                lx = lights[j, L_CX]
                ly = lights[j, L_CY]
                ir2 = 1.0 / (lights[j, L_R] * lights[j, L_R])
                lev = lights[j, L_LEVEL]
                for u in range(ua, ub):
                    ddx = gxs[u] - lx
                    ddy = gys[u] - ly
                    f = 1.0 - (ddx * ddx + ddy * ddy) * ir2
                    es[u] += lev * f * f if f > 0.0 else 0.0
            for u in range(ua, ub):
                gu = gxs[u] * inv + off
                gv = gys[u] * inv + off
                fu = math.floor(gu)
                fv = math.floor(gv)
                au = gu - fu
                av = gv - fv
                iu = min((int(fu) - u0) & mask, ww - 2)
                iv = min((int(fv) - v0) & mask, wh - 2)
                ra = iv * ww + iu
                rb = ra + ww
                ta = flat[ra]
                tb = flat[rb]
                top = ta + (flat[ra + 1] - ta) * au
                bot = tb + (flat[rb + 1] - tb) * au
                i = base + u
                ok = m20 * (u + 0.5) + r2 < -1e-9
                e = es[u]
                illum[i] = e if ok else base_illum
                inten[i] = (top + (bot - top) * av) * e if ok else 0.0
                label[i] = 0
            v += 1


@njit
def render_ground(M: np.ndarray, C: np.ndarray, tex: np.ndarray, texel_m: float,
                  lights: np.ndarray, n_lights: int, base_illum: float, sun_level: float,
                  width: int, height: int,
                  inten: np.ndarray, illum: np.ndarray, label: np.ndarray) -> None:
    """:func:`render_ground_spans` over the whole ``width x height`` image, whole tile."""
    spans = np.empty((1, 2), np.int64)
    spans[0, 0] = 0
    spans[0, 1] = width * height
    n = tex.shape[0]
    win = np.empty((n + 1, n + 1), tex.dtype)
    ground_window(tex, 0, 0, win)
    render_ground_spans(M, C, win, n, 0, 0, texel_m, lights, n_lights, base_illum, sun_level,
                        width, spans, 1, inten, illum, label)


@njit
def ground_window(tex: np.ndarray, v0: int, u0: int, win: np.ndarray) -> None:
    """``win[r, c] = tex[(v0 + r) % n, (u0 + c) % n]`` (the tile wraps; ``n`` a power of 2)."""
    mask = tex.shape[0] - 1
    for r in range(win.shape[0]):
        row = (v0 + r) & mask
        for c in range(win.shape[1]):
            win[r, c] = tex[row, (u0 + c) & mask]


@njit
def render_parts(M: np.ndarray, C: np.ndarray, parts: np.ndarray, n_parts: int,
                 tex: np.ndarray, texel_m: float, sun_level: float, width: int,
                 inten: np.ndarray, illum: np.ndarray, label: np.ndarray) -> None:
    """Paint parts in table order (shadows first, then bodies bottom-up), antialiased.

    Coverage is ``clip(0.5 - signed_distance_px, 0, 1)``, so a sub-pixel move of an edge
    changes intensity gradually, as the photodiode area integrates it. A pixel takes the
    part's label when the part covers at least half of it. Per part row: coverage (and the
    part-plane coordinates) in one branch-free loop, then the blend; zero coverage leaves a
    pixel exactly as it was.
    """
    cx, cy, cz = C[0], C[1], C[2]
    m00, m10, m20 = M[0, 0], M[1, 0], M[2, 0]
    covs = np.empty(width)
    as_ = np.empty(width)
    bs = np.empty(width)
    for k in range(n_parts):
        z = parts[k, P_Z]
        pcx = parts[k, P_CX]
        pcy = parts[k, P_CY]
        co = parts[k, P_COS]
        si = parts[k, P_SIN]
        ha = parts[k, P_HA]
        hb = parts[k, P_HB]
        iha = 1.0 / ha
        ihb = 1.0 / hb
        alb = parts[k, P_ALBEDO]
        lab = int(parts[k, P_LABEL])
        ppm = parts[k, P_PX_PER_M]
        mode = int(parts[k, P_MODE])
        ellipse = parts[k, P_SHAPE] == 0.0
        hmin = min(ha, hb)
        tdx = parts[k, P_TEX_DX]
        tdy = parts[k, P_TEX_DY]
        x0 = int(parts[k, P_X0])
        y0 = int(parts[k, P_Y0])
        x1 = int(parts[k, P_X1])
        y1 = int(parts[k, P_Y1])
        for v in range(y0, y1):
            vc = v + 0.5
            r0 = M[0, 1] * vc + M[0, 2]
            r1 = M[1, 1] * vc + M[1, 2]
            r2 = M[2, 1] * vc + M[2, 2]
            for u in range(x0, x1):
                uc = u + 0.5
                dz = m20 * uc + r2
                ok = dz < -1e-9
                s = (z - cz) * (dz if ok else -1.0) ** -1.0  # 1 / x, vectorisable
                wx = cx + s * (m00 * uc + r0) - pcx
                wy = cy + s * (m10 * uc + r1) - pcy
                a = wx * co + wy * si
                b = -wx * si + wy * co
                if ellipse:
                    sd = (math.sqrt((a * iha) ** 2 + (b * ihb) ** 2) - 1.0) * hmin
                else:
                    sd = max(abs(a) - ha, abs(b) - hb)
                cov = min(0.5 - sd * ppm, 1.0)
                covs[u] = cov if (ok and cov > 0.0) else 0.0
                as_[u] = a + tdx
                bs[u] = b + tdy
            # Blend only between the row's first and last covered pixel: zero coverage
            # leaves a pixel exactly as it was, and an ellipse or a turned rectangle covers
            # a fraction of its box (a textured crown sampled its whole box).
            ua = x0
            while ua < x1 and covs[ua] == 0.0:
                ua += 1
            ub = x1
            while ub > ua and covs[ub - 1] == 0.0:
                ub -= 1
            base = v * width
            if mode == 1:
                # Shadow: the sun's share of this pixel's light is blocked.
                for u in range(ua, ub):
                    i = base + u
                    e = illum[i]
                    cov = covs[u]
                    f = 1.0 - cov * sun_level * (e if e > 0.0 else 1.0) ** -1.0
                    inten[i] = inten[i] * f if e > 0.0 else inten[i]
                    label[i] = lab if cov >= 0.5 else label[i]
            elif mode == 2:
                for u in range(ua, ub):
                    i = base + u
                    cov = covs[u]
                    val = alb * sample_texture(tex, texel_m, as_[u], bs[u]) * illum[i]
                    inten[i] = inten[i] * (1.0 - cov) + val * cov
                    label[i] = lab if cov >= 0.5 else label[i]
            else:
                for u in range(ua, ub):
                    i = base + u
                    cov = covs[u]
                    inten[i] = inten[i] * (1.0 - cov) + alb * illum[i] * cov
                    label[i] = lab if cov >= 0.5 else label[i]


@njit
def mark_rects(mask: np.ndarray, rects: np.ndarray, n_rects: int, width: int) -> None:
    """``mask[y0:y1, x0:x1] = 1`` for each rect row ``(x0, y0, x1, y1)`` of a flat mask."""
    for k in range(n_rects):
        for v in range(rects[k, 1], rects[k, 3]):
            for u in range(rects[k, 0], rects[k, 2]):
                mask[v * width + u] = 1


@njit
def mask_spans(mask: np.ndarray, on: np.ndarray, off: np.ndarray) -> tuple[int, int]:
    """Runs of a flat 0/1 mask as spans ``[i0, i1)``: set runs into ``on``, clear into ``off``.

    Both need ``len(mask) // 2 + 1`` rows. Returns ``(n_on, n_off)``.
    """
    n = mask.shape[0]
    n_on = 0
    n_off = 0
    i = 0
    while i < n:
        j = i
        m = mask[i]
        while j < n and mask[j] == m:
            j += 1
        if m:
            on[n_on, 0] = i
            on[n_on, 1] = j
            n_on += 1
        else:
            off[n_off, 0] = i
            off[n_off, 1] = j
            n_off += 1
        i = j
    return n_on, n_off


@njit
def copy_spans(src: np.ndarray, dst: np.ndarray, spans: np.ndarray, n_spans: int) -> None:
    """``dst[i0:i1] = src[i0:i1]`` for each span (the previous render's labels)."""
    for sp in range(n_spans):
        for i in range(spans[sp, 0], spans[sp, 1]):
            dst[i] = src[i]
