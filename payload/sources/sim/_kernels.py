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
from payload.sources.sim._dvs_kernels import (
    counting_sort,
    dvs_spans,
    dvs_step,
    noise_events,
    noise_step,
)
from payload.sources.sim._ground_kernels import (
    pool_chord,
    rect_spans,
    render_albedo_spans,
    shade_spans,
)

__all__ = ["counting_sort", "dvs_spans", "dvs_step", "ground_window", "noise_events", "noise_step",
           "outline_bounds", "part_boxes", "pool_chord", "rect_spans", "render_albedo_spans",
           "render_parts", "sample_texture", "shade_spans"]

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
def _project(d0, d1, d2, R_wc, focal_px, cx_px, cy_px):
    """Pixel ``(u, v)`` and depth of the world offset ``(d0, d1, d2)`` from the camera centre
    (``R_wc`` columns: camera axes in world); depth floored at 1 µm for the division."""
    p0 = d0 * R_wc[0, 0] + d1 * R_wc[1, 0] + d2 * R_wc[2, 0]
    p1 = d0 * R_wc[0, 1] + d1 * R_wc[1, 1] + d2 * R_wc[2, 1]
    depth = d0 * R_wc[0, 2] + d1 * R_wc[1, 2] + d2 * R_wc[2, 2]
    zs = depth if depth > 1e-6 else 1e-6
    return focal_px * p0 / zs + cx_px, focal_px * p1 / zs + cy_px, depth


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
    pixel exactly as it was. Each row is scanned only where the part's projected
    quadrilateral (its rectangle grown by the antialiasing width: outside it the coverage
    is exactly 0) crosses the row, plus a pixel: a turned car fills ~40 % of its box.
    """
    cx, cy, cz = C[0], C[1], C[2]
    m00, m10, m20 = M[0, 0], M[1, 0], M[2, 0]
    covs = np.empty(width)
    as_ = np.empty(width)
    bs = np.empty(width)
    quad = np.empty((4, 2))
    Mi = np.empty((3, 3))
    inverse_3x3(M, Mi)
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
        if x1 <= x0:
            continue
        # Where coverage can be > 0: |a| < ga, |b| < gb in the part's plane.
        if ellipse:
            grow = 1.0 + 0.5 / (ppm * hmin)
            ga = ha * grow
            gb = hb * grow
        else:
            ga = ha + 0.5 / ppm
            gb = hb + 0.5 / ppm
        in_front = project_rect(Mi, C, pcx, pcy, z, co, si, 1.0001 * ga, 1.0001 * gb, quad)
        for v in range(y0, y1):
            vc = v + 0.5
            ra = x0
            rb = x1
            if in_front:
                lo = math.inf
                hi = -math.inf
                for e in range(4):
                    pu, pv = quad[e, 0], quad[e, 1]
                    qu, qv = quad[(e + 1) & 3, 0], quad[(e + 1) & 3, 1]
                    if (pv - vc) * (qv - vc) <= 0.0 and pv != qv:
                        uu = pu + (vc - pv) * (qu - pu) / (qv - pv)
                        lo = min(lo, uu)
                        hi = max(hi, uu)
                if hi < lo:
                    continue  # the row misses the quad: no coverage
                ra = max(x0, math.floor(lo - 0.5) - 1)
                rb = min(x1, math.ceil(hi - 0.5) + 2)
                if rb <= ra:
                    continue
            r0 = M[0, 1] * vc + M[0, 2]
            r1 = M[1, 1] * vc + M[1, 2]
            r2 = M[2, 1] * vc + M[2, 2]
            for u in range(ra, rb):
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
            ua = ra
            while ua < rb and covs[ua] == 0.0:
                ua += 1
            ub = rb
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
def inverse_3x3(M: np.ndarray, out: np.ndarray) -> None:
    """``out = M^-1`` by the adjugate (a ray map is well conditioned)."""
    a, b, c = M[0, 0], M[0, 1], M[0, 2]
    d, e, f = M[1, 0], M[1, 1], M[1, 2]
    g, h, i = M[2, 0], M[2, 1], M[2, 2]
    A = e * i - f * h
    B = f * g - d * i
    Cc = d * h - e * g
    inv_det = 1.0 / (a * A + b * B + c * Cc)
    out[0, 0] = A * inv_det
    out[0, 1] = (c * h - b * i) * inv_det
    out[0, 2] = (b * f - c * e) * inv_det
    out[1, 0] = B * inv_det
    out[1, 1] = (a * i - c * g) * inv_det
    out[1, 2] = (c * d - a * f) * inv_det
    out[2, 0] = Cc * inv_det
    out[2, 1] = (b * g - a * h) * inv_det
    out[2, 2] = (a * e - b * d) * inv_det


@njit
def project_rect(Mi: np.ndarray, C: np.ndarray, pcx: float, pcy: float, z: float, co: float,
                 si: float, ha: float, hb: float, quad: np.ndarray) -> bool:
    """Pixel corners (u, v) of the rectangle ``|a| <= ha, |b| <= hb`` (axis ``a`` at
    ``(co, si)``) at height ``z`` into ``quad`` (4 x 2, in order round it), through the
    inverse ray map ``Mi``; False if a corner is not in front of the camera."""
    ok = True
    for c in range(4):
        sa = 1.0 if c < 2 else -1.0
        sb = 1.0 if (c == 0 or c == 3) else -1.0
        d0 = pcx + sa * ha * co - sb * hb * si - C[0]
        d1 = pcy + sa * ha * si + sb * hb * co - C[1]
        d2 = z - C[2]
        q0 = Mi[0, 0] * d0 + Mi[0, 1] * d1 + Mi[0, 2] * d2
        q1 = Mi[1, 0] * d0 + Mi[1, 1] * d1 + Mi[1, 2] * d2
        q2 = Mi[2, 0] * d0 + Mi[2, 1] * d1 + Mi[2, 2] * d2
        if q2 <= 1e-9:
            ok = False
            q2 = 1e-9
        quad[c, 0] = q0 / q2
        quad[c, 1] = q1 / q2
    return ok


@njit
def part_boxes(tab: np.ndarray, n: int, R_wc: np.ndarray, C: np.ndarray, focal_px: float,
               cx_px: float, cy_px: float, width: int, height: int) -> None:
    """Fill ``P_PX_PER_M`` and the scan box ``P_X0 .. P_Y1`` of part rows ``tab[:n]``.

    The part's rectangle (``P_HA`` x ``P_HB`` about its centre, turned by ``P_COS`` /
    ``P_SIN``, at height ``P_Z``) is projected through the pinhole (camera-to-world
    ``R_wc``, centre ``C``): scale = focal / mean corner depth; box = the corners' pixel
    bounds grown by 1 px before and 2 after (antialiasing, exclusive end), clipped to the
    image; a part with a corner behind the camera gets an empty box. ``PinholeCamera.project``
    per corner, in one call (numpy's per-call overhead was ~0.1 ms per part table).
    """
    for k in range(n):
        z = tab[k, P_Z]
        cx = tab[k, P_CX]
        cy = tab[k, P_CY]
        co = tab[k, P_COS]
        si = tab[k, P_SIN]
        ha = tab[k, P_HA]
        hb = tab[k, P_HB]
        u_lo = math.inf
        u_hi = -math.inf
        v_lo = math.inf
        v_hi = -math.inf
        depth_sum = 0.0
        ok = True
        for c in range(4):
            sa = 1.0 if c < 2 else -1.0
            sb = 1.0 if (c == 0 or c == 3) else -1.0
            u, v, depth = _project(cx + sa * ha * co - sb * hb * si - C[0],
                                   cy + sa * ha * si + sb * hb * co - C[1], z - C[2],
                                   R_wc, focal_px, cx_px, cy_px)
            u_lo = min(u_lo, u)
            u_hi = max(u_hi, u)
            v_lo = min(v_lo, v)
            v_hi = max(v_hi, v)
            depth_sum += depth
            ok = ok and depth > 1e-3
        tab[k, P_PX_PER_M] = focal_px / max(depth_sum / 4.0, 1e-3)
        tab[k, P_X0] = min(max(math.floor(u_lo) - 1.0, 0.0), width)
        tab[k, P_Y0] = min(max(math.floor(v_lo) - 1.0, 0.0), height)
        tab[k, P_X1] = min(max(math.ceil(u_hi) + 2.0, 0.0), width)
        tab[k, P_Y1] = min(max(math.ceil(v_hi) + 2.0, 0.0), height)
        if not ok:
            tab[k, P_X1] = tab[k, P_X0]  # behind the camera: nothing to scan


# An ellipse's outline for its image bound: the corners of a regular 32-gon around the unit
# circle, scaled by the half axes (an affine map keeps it around the ellipse). Lines stay
# lines through the pinhole, so the polygon's image holds the ellipse's, and its bound is at
# most 1 / cos(pi / 32) - 1 = 0.5 % of the radius wide.
OUTLINE_N = 32
_OUT_ANG = 2 * math.pi * (np.arange(OUTLINE_N) + 0.5) / OUTLINE_N
OUTLINE_A = np.cos(_OUT_ANG) / math.cos(math.pi / OUTLINE_N)
OUTLINE_B = np.sin(_OUT_ANG) / math.cos(math.pi / OUTLINE_N)


@njit
def outline_bounds(rows: np.ndarray, owner: np.ndarray, n_items: int, R_wc: np.ndarray,
                   C: np.ndarray, focal_px: float, cx_px: float, cy_px: float,
                   out: np.ndarray) -> None:
    """Image bound of the part rows ``rows`` (the 13 columns of ``Scene.parts``: shape,
    mode, z, cx, cy, cos, sin, ha, hb, ...) of each item: ``out[k] = (u_min, v_min, u_max,
    v_max, least depth)`` over the rows with ``owner == k`` (``inf``/``-inf`` for none).

    A rectangle is bounded by its 4 corners, an ellipse by the 32-gon around it
    (``OUTLINE_A``/``OUTLINE_B``), each point through the pinhole (camera-to-world ``R_wc``,
    centre ``C``) as ``PinholeCamera.project`` does (depth floored at 1e-6). Its
    pure-Python twin is in ``tests/sources/test_sim_truth.py``.
    """
    for k in range(n_items):
        out[k, 0] = math.inf
        out[k, 1] = math.inf
        out[k, 2] = -math.inf
        out[k, 3] = -math.inf
        out[k, 4] = math.inf
    for r in range(rows.shape[0]):
        k = owner[r]
        rect = rows[r, 0] != 0.0
        z = rows[r, 2]
        cx = rows[r, 3]
        cy = rows[r, 4]
        co = rows[r, 5]
        si = rows[r, 6]
        ha = rows[r, 7]
        hb = rows[r, 8]
        n_pts = 4 if rect else OUTLINE_N
        for j in range(n_pts):
            if rect:
                a = ha if j < 2 else -ha
                b = hb if (j == 0 or j == 3) else -hb
            else:
                a = OUTLINE_A[j] * ha
                b = OUTLINE_B[j] * hb
            u, v, depth = _project(cx + a * co - b * si - C[0], cy + a * si + b * co - C[1],
                                   z - C[2], R_wc, focal_px, cx_px, cy_px)
            out[k, 0] = min(out[k, 0], u)
            out[k, 1] = min(out[k, 1], v)
            out[k, 2] = max(out[k, 2], u)
            out[k, 3] = max(out[k, 3], v)
            out[k, 4] = min(out[k, 4], depth)
