"""Factored ground render: albedo (changes with the pose) x illumination (changes with time).

The albedo image under the camera moves by less than ``max_step_px`` over a coarse step, so
it is gathered from the texture once per coarse step (at its end; its start is the previous
step's end) and interpolated linearly in time for the region-of-interest sub-steps, as the
DVS pass already interpolates the rest of the frame across the whole coarse step. Only the
illumination (sky + sun, analytic light pools, flicker) is evaluated per sub-step, and a
light pool only over the pixels of its own box, on each row only along the chord of its
disc (``pool_chord``: a superset of the pixels it lights, so the same sums bit for bit).

Same conventions as ``_kernels.py`` (flat images, ray map ``M``, camera centre ``C``,
spans ``[i0, i1)``). Pure-Python twins live in ``tests/kernels/test_sim_kernels.py``.
"""

from __future__ import annotations

import math

import numpy as np

from payload._numba import njit

# Columns of the light table (as in _kernels.py; repeated to keep this module standalone).
_L_CX = 0
_L_CY = 1
_L_R = 2
_L_LEVEL = 3
_ONE = np.float32(1.0)
_ZERO = np.float32(0.0)


@njit
def render_albedo_spans(M: np.ndarray, C: np.ndarray, win: np.ndarray, tile_n: int, u0: int,
                        v0: int, texel_m: float, width: int, spans: np.ndarray, n_spans: int,
                        alb: np.ndarray) -> None:
    """Bilinear ground albedo of the pixels of ``spans[:n_spans]`` into ``alb`` (0 where the
    ray misses the ground).

    Texels and weights of the bilinear tile lookup (``win`` is the texture window of
    :func:`ground_window`, tile texel ``(v0, u0)`` at its origin). Per row, the ray/ground
    intersection, texel index and weights go to scratch in one branch-free loop (LLVM
    vectorises it), then a second loop does only the gathers and the blend: fused, the
    scalar index maths sat between the loads (12.6 -> 5.7 ns/pixel at 346 x 260). Indices
    are int32 (a window is far below 2^31 texels): in the step loop, between DVS passes
    that evict the window from L2, int64 indices cost 920 vs 640 us per 346 x 260 frame.
    """
    mask = np.int32(tile_n - 1)
    wh = win.shape[0]
    ww = win.shape[1]
    ww_i = np.int32(ww)
    u0_i = np.int32(u0)
    v0_i = np.int32(v0)
    last_u = np.int32(ww - 2)
    last_v = np.int32(wh - 2)
    flat = win.ravel()
    inv = 1.0 / texel_m
    off = 0.5 * tile_n - 0.5
    cx, cy, cz = C[0], C[1], C[2]
    m00, m10, m20 = M[0, 0], M[1, 0], M[2, 0]
    idx = np.empty(width, np.int32)
    aus = np.empty(width, np.float32)
    avs = np.empty(width, np.float32)
    oks = np.empty(width, np.float32)
    for sp in range(n_spans):
        i0 = spans[sp, 0]
        i1 = spans[sp, 1]
        v = i0 // width
        while v * width < i1:
            base = v * width
            ua = max(i0 - base, 0)
            ub = min(i1 - base, width)
            vc = v + 0.5
            r0 = M[0, 1] * vc + M[0, 2]
            r1 = M[1, 1] * vc + M[1, 2]
            r2 = M[2, 1] * vc + M[2, 2]
            for u in range(ua, ub):
                uc = u + 0.5
                dz = m20 * uc + r2
                ok = dz < -1e-9
                # above the horizon the ray misses the ground: any finite point, masked below
                s = -cz * (dz if ok else -1.0) ** -1.0  # 1 / x, vectorisable
                gu = (cx + s * (m00 * uc + r0)) * inv + off
                gv = (cy + s * (m10 * uc + r1)) * inv + off
                # in int32 range (grazing rays); the tile wraps, so only its texel matters
                gu = min(max(gu, -1e9), 1e9)
                gv = min(max(gv, -1e9), 1e9)
                fu = math.floor(gu)
                fv = math.floor(gv)
                aus[u] = gu - fu
                avs[u] = gv - fv
                iu = min((np.int32(fu) - u0_i) & mask, last_u)
                iv = min((np.int32(fv) - v0_i) & mask, last_v)
                idx[u] = iv * ww_i + iu
                oks[u] = 1.0 if ok else 0.0
            for u in range(ua, ub):
                ra = idx[u]
                rb = ra + ww
                ta = flat[ra]
                tb = flat[rb]
                au = aus[u]
                top = ta + (flat[ra + 1] - ta) * au
                bot = tb + (flat[rb + 1] - tb) * au
                alb[base + u] = (top + (bot - top) * avs[u]) * oks[u]
            v += 1


@njit
def shade_spans(M: np.ndarray, C: np.ndarray, alb0: np.ndarray, alb1: np.ndarray, frac: float,
                lights: np.ndarray, n_lights: int, light_boxes: np.ndarray,
                base_illum: float, sun_level: float, width: int, spans: np.ndarray,
                n_spans: int, inten: np.ndarray, illum: np.ndarray, label: np.ndarray,
                lab_prev: np.ndarray) -> None:
    """Lit ground on the pixels of ``spans``: ``inten = (alb0 + frac (alb1 - alb0)) * illum``.

    ``illum`` is sky/base light + sun + light pools (no shadows: objects use it too), or
    ``base_illum`` where the ray of camera ``(M, C)`` misses the ground (``inten`` 0 there).
    Light ``j`` is evaluated only inside its pixel box ``light_boxes[j]`` (``x0, y0, x1,
    y1``, exclusive, which contains its whole pool), on each row only where
    :func:`pool_chord` says its disc can be (outside, its falloff adds exactly 0), and the
    row's ground points only where some pool is. Each pixel's label moves to
    ``lab_prev`` (what the previous render showed there) and becomes 0 (ground).
    """
    cx, cy, cz = C[0], C[1], C[2]
    m00, m10, m20 = M[0, 0], M[1, 0], M[2, 0]
    e0 = base_illum + sun_level
    e0_f = np.float32(e0)  # the per-pixel blend in single precision, as inten and illum
    base_f = np.float32(base_illum)
    f = np.float32(frac)
    # Pool maths in single precision (ground points to ~1e-5 m, illum is stored float32
    # anyway): twice the SIMD width of the loop that dominates dynamic lighting.
    gxs = np.empty(width, np.float32)
    gys = np.empty(width, np.float32)
    es = np.empty(width, np.float32)
    cho = np.empty((max(n_lights, 1), 2), np.int64)
    for sp in range(n_spans):
        i0 = spans[sp, 0]
        i1 = spans[sp, 1]
        v = i0 // width
        while v * width < i1:
            base = v * width
            ua = max(i0 - base, 0)
            ub = min(i1 - base, width)
            vc = v + 0.5
            r0 = M[0, 1] * vc + M[0, 2]
            r1 = M[1, 1] * vc + M[1, 2]
            r2 = M[2, 1] * vc + M[2, 2]
            # Each pool's pixels on this row: its box, narrowed to the chord of its disc
            # (outside it q is 0 and adds exactly nothing).
            ga = ub
            gb = ua
            for j in range(n_lights):
                ja = ua
                jb = ua
                if light_boxes[j, 1] <= v < light_boxes[j, 3]:
                    ja, jb = pool_chord(lights[j, _L_CX], lights[j, _L_CY], lights[j, _L_R],
                                        cx, cy, cz, m00, m10, m20, r0, r1, r2,
                                        max(ua, light_boxes[j, 0]),
                                        min(ub, light_boxes[j, 2]))
                cho[j, 0] = ja
                cho[j, 1] = jb
                if jb > ja:
                    ga = min(ga, ja)
                    gb = max(gb, jb)
            if gb > ga:
                # Ground points once for every pool on the row (branch-free loops).
                for u in range(ua, ub):
                    es[u] = e0_f
                for u in range(ga, gb):
                    uc = u + 0.5
                    dz = m20 * uc + r2
                    s = -cz * (dz if dz < -1e-9 else -1.0) ** -1.0  # 1 / x, vectorisable
                    gxs[u] = cx + s * (m00 * uc + r0)
                    gys[u] = cy + s * (m10 * uc + r1)
                for j in range(n_lights):
                    if cho[j, 1] <= cho[j, 0]:
                        continue
                    lx = np.float32(lights[j, _L_CX])
                    ly = np.float32(lights[j, _L_CY])
                    ir2 = np.float32(1.0 / (lights[j, _L_R] * lights[j, _L_R]))
                    lev = np.float32(lights[j, _L_LEVEL])
                    for u in range(cho[j, 0], cho[j, 1]):
                        ddx = gxs[u] - lx
                        ddy = gys[u] - ly
                        q = _ONE - (ddx * ddx + ddy * ddy) * ir2
                        q = q if q > _ZERO else _ZERO
                        es[u] += lev * q * q
                for u in range(ua, ub):
                    i = base + u
                    e = es[u] if m20 * (u + 0.5) + r2 < -1e-9 else base_f
                    illum[i] = e
                    a0 = alb0[i]
                    inten[i] = (a0 + f * (alb1[i] - a0)) * e
            else:
                for u in range(ua, ub):
                    i = base + u
                    e = e0_f if m20 * (u + 0.5) + r2 < -1e-9 else base_f
                    illum[i] = e
                    a0 = alb0[i]
                    inten[i] = (a0 + f * (alb1[i] - a0)) * e
            # A separate loop: fused with the int32 label moves the blends did not vectorise.
            for u in range(ua, ub):
                i = base + u
                lab_prev[i] = label[i]
                label[i] = 0
            v += 1


@njit
def pool_chord(lx: float, ly: float, r: float, cx: float, cy: float, cz: float, m00: float,
               m10: float, m20: float, r0: float, r1: float, r2: float, ua: int,
               ub: int) -> tuple[int, int]:
    """Pixels ``[a, b)`` of ``[ua, ub)`` on one image row whose ground point can lie inside
    the pool of centre ``(lx, ly)`` and radius ``r`` (everywhere else its falloff is 0).

    The row's ray is ``(m00 uc + r0, m10 uc + r1, m20 uc + r2)`` at pixel centre ``uc = u +
    0.5``; its ground point minus the centre, times the ray's ``dz = m20 uc + r2`` (< 0), is
    linear in ``uc``, so being inside a disc of radius ``R`` is a quadratic inequality
    ``a uc^2 + b uc + c < 0``. Solved in float64 for ``R`` grown by 0.1 % + 1 mm (far beyond
    the float32 rounding of the pool maths), then widened by 2 px each side: a superset of
    the pixels where the pool adds light. The whole ``[ua, ub)`` when the ray can leave the
    ground inside it or the quadratic does not open upwards; empty when the row misses.
    """
    if ub <= ua:
        return ua, ua
    d_a = m20 * (ua + 0.5) + r2
    d_b = m20 * (ub - 0.5) + r2
    if not (d_a < -1e-6 and d_b < -1e-6):
        return ua, ub
    ex = cx - lx
    ey = cy - ly
    ax = ex * m20 - cz * m00
    bx = ex * r2 - cz * r0
    ay = ey * m20 - cz * m10
    by = ey * r2 - cz * r1
    rr = r * 1.001 + 1e-3
    rr2 = rr * rr
    qa = ax * ax + ay * ay - rr2 * m20 * m20
    qb = 2.0 * (ax * bx + ay * by - rr2 * m20 * r2)
    qc = bx * bx + by * by - rr2 * r2 * r2
    if not qa > 1e-12 * (ax * ax + ay * ay + rr2 * m20 * m20) or not qa > 0.0:
        return ua, ub
    disc = qb * qb - 4.0 * qa * qc
    if disc <= 0.0:
        return ua, ua
    sq = math.sqrt(disc)
    lo = (-qb - sq) / (2.0 * qa)
    hi = (-qb + sq) / (2.0 * qa)
    if not (lo > -1e9 and hi < 1e9):
        return ua, ub
    a = max(ua, math.floor(lo - 0.5) - 2)
    b = min(ub, math.ceil(hi - 0.5) + 3)
    if b <= a:
        return ua, ua
    return a, b


@njit
def rect_spans(rects: np.ndarray, n_rects: int, width: int, diff: np.ndarray, on: np.ndarray,
               off: np.ndarray) -> tuple[int, int]:
    """Spans of the union of pixel rects ``(x0, y0, x1, y1)`` (exclusive) of a flat image.

    ``diff`` (int32, at least ``n_pix + 1``; ``n_pix = len(diff) - 1``) only gives the image
    size. Per row, the rects crossing it (taken in order of ``x0``, sorted once) are merged
    into covered intervals, so the cost is rows x rects, not pixels (a running cover count
    over every pixel cost ~70 us per coarse step at 346 x 260; pixel marking 0.7 ms).
    Covered runs go to ``on``, the rest to ``off`` (each ``n_pix // 2 + 1`` rows), both
    maximal in raster order (a run may continue across rows); returns ``(n_on, n_off)``.
    """
    n_pix = diff.shape[0] - 1
    height = n_pix // width if width > 0 else 0
    order = np.argsort(rects[:n_rects, 0], kind="mergesort")
    n_on = 0
    n_off = 0
    kind = -1  # of the open run: 1 covered, 0 not, -1 none yet
    run = 0
    for v in range(height):
        base = v * width
        pos = 0  # first pixel of the row not yet assigned
        cov_a = -1  # open covered interval [cov_a, cov_b) of this row
        cov_b = -1
        for j in range(n_rects + 1):
            if j < n_rects:
                k = order[j]
                x0 = rects[k, 0]
                x1 = rects[k, 2]
                if x1 <= x0 or v < rects[k, 1] or v >= rects[k, 3]:
                    continue
                if cov_a >= 0 and x0 <= cov_b:
                    cov_b = max(cov_b, x1)
                    continue
            else:
                x0 = width  # the end of the row closes the open interval
                x1 = width
            if cov_a >= 0:
                # gap [pos, cov_a) then covered [cov_a, cov_b), each appended to the runs
                for seg_a, seg_b, seg_kind in ((pos, cov_a, 0), (cov_a, cov_b, 1)):
                    if seg_b <= seg_a:
                        continue
                    if seg_kind != kind:
                        if kind == 1:
                            on[n_on, 0] = run
                            on[n_on, 1] = base + seg_a
                            n_on += 1
                        elif kind == 0:
                            off[n_off, 0] = run
                            off[n_off, 1] = base + seg_a
                            n_off += 1
                        run = base + seg_a
                        kind = seg_kind
                pos = cov_b
            cov_a = x0
            cov_b = x1
        if pos < width:  # the row's uncovered tail
            if kind != 0:
                if kind == 1:
                    on[n_on, 0] = run
                    on[n_on, 1] = base + pos
                    n_on += 1
                run = base + pos
                kind = 0
    if kind == 1:
        on[n_on, 0] = run
        on[n_on, 1] = n_pix
        n_on += 1
    elif kind == 0:
        off[n_off, 0] = run
        off[n_off, 1] = n_pix
        n_off += 1
    return n_on, n_off
