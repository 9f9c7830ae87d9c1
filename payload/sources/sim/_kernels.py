"""Per-pixel kernels of the simulator: scene rendering, the DVS pixel model, noise, sorting.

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
def render_ground(M: np.ndarray, C: np.ndarray, tex: np.ndarray, texel_m: float,
                  lights: np.ndarray, n_lights: int, base_illum: float, sun_level: float,
                  width: int, height: int,
                  inten: np.ndarray, illum: np.ndarray, label: np.ndarray) -> None:
    """Render the lit ground: ``inten = albedo * illum`` (linear), label 0 everywhere.

    ``illum`` is sky/base light + sun + light pools (no shadows yet): objects use it too.
    The texture lookup is :func:`sample_texture` inlined on the flat tile (the hot loop).
    """
    n = tex.shape[0]
    mask = n - 1
    flat = tex.ravel()
    inv = 1.0 / texel_m
    off = 0.5 * n - 0.5
    cx, cy, cz = C[0], C[1], C[2]
    e0 = base_illum + sun_level
    for v in range(height):
        vc = v + 0.5
        # Row-constant parts of the ray direction.
        r0 = M[0, 1] * vc + M[0, 2]
        r1 = M[1, 1] * vc + M[1, 2]
        r2 = M[2, 1] * vc + M[2, 2]
        base = v * width
        for u in range(width):
            uc = u + 0.5
            i = base + u
            label[i] = 0
            dz = M[2, 0] * uc + r2
            if dz >= -1e-9:  # ray does not reach the ground (above the horizon)
                inten[i] = 0.0
                illum[i] = base_illum
                continue
            s = -cz / dz
            gx = cx + s * (M[0, 0] * uc + r0)
            gy = cy + s * (M[1, 0] * uc + r1)
            e = e0
            for j in range(n_lights):
                ddx = gx - lights[j, L_CX]
                ddy = gy - lights[j, L_CY]
                q = (ddx * ddx + ddy * ddy) / (lights[j, L_R] * lights[j, L_R])
                if q < 1.0:
                    f = 1.0 - q
                    e += lights[j, L_LEVEL] * f * f
            gu = gx * inv + off
            gv = gy * inv + off
            fu = math.floor(gu)
            fv = math.floor(gv)
            au = gu - fu
            av = gv - fv
            iu = int(fu) & mask
            iv = int(fv) & mask
            iu1 = (iu + 1) & mask
            ra = iv * n
            rb = ((iv + 1) & mask) * n
            top = flat[ra + iu] + (flat[ra + iu1] - flat[ra + iu]) * au
            bot = flat[rb + iu] + (flat[rb + iu1] - flat[rb + iu]) * au
            illum[i] = e
            inten[i] = (top + (bot - top) * av) * e


@njit
def render_parts(M: np.ndarray, C: np.ndarray, parts: np.ndarray, n_parts: int,
                 tex: np.ndarray, texel_m: float, sun_level: float, width: int,
                 inten: np.ndarray, illum: np.ndarray, label: np.ndarray) -> None:
    """Paint parts in table order (shadows first, then bodies bottom-up), antialiased.

    Coverage is ``clip(0.5 - signed_distance_px, 0, 1)``, so a sub-pixel move of an edge
    changes intensity gradually, as the photodiode area integrates it. A pixel takes the
    part's label when the part covers at least half of it.
    """
    cx, cy, cz = C[0], C[1], C[2]
    for k in range(n_parts):
        z = parts[k, P_Z]
        pcx = parts[k, P_CX]
        pcy = parts[k, P_CY]
        co = parts[k, P_COS]
        si = parts[k, P_SIN]
        ha = parts[k, P_HA]
        hb = parts[k, P_HB]
        alb = parts[k, P_ALBEDO]
        lab = int(parts[k, P_LABEL])
        ppm = parts[k, P_PX_PER_M]
        mode = int(parts[k, P_MODE])
        ellipse = parts[k, P_SHAPE] == 0.0
        hmin = min(ha, hb)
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
                dz = M[2, 0] * uc + r2
                if dz >= -1e-9:
                    continue
                s = (z - cz) / dz
                wx = cx + s * (M[0, 0] * uc + r0) - pcx
                wy = cy + s * (M[1, 0] * uc + r1) - pcy
                a = wx * co + wy * si
                b = -wx * si + wy * co
                if ellipse:
                    rho = math.sqrt((a / ha) ** 2 + (b / hb) ** 2)
                    sd = (rho - 1.0) * hmin
                else:
                    sd = max(abs(a) - ha, abs(b) - hb)
                cov = 0.5 - sd * ppm
                if cov <= 0.0:
                    continue
                if cov > 1.0:
                    cov = 1.0
                i = v * width + u
                e = illum[i]
                if mode == 1:
                    # Shadow: the sun's share of this pixel's light is blocked.
                    if e > 0.0:
                        inten[i] *= 1.0 - cov * sun_level / e
                else:
                    if mode == 2:
                        val = alb * sample_texture(tex, texel_m, a + parts[k, P_TEX_DX],
                                                   b + parts[k, P_TEX_DY]) * e
                    else:
                        val = alb * e
                    inten[i] = inten[i] * (1.0 - cov) + val * cov
                if cov >= 0.5:
                    label[i] = lab


@njit
def dvs_step(inten: np.ndarray, lab_cur: np.ndarray, lab_prev: np.ndarray,
             lp: np.ndarray, mem: np.ndarray, ref: np.ndarray, last_t: np.ndarray,
             th_on: np.ndarray, th_off: np.ndarray, leak: np.ndarray,
             dark: float, w_per_inten: float, w_min: float, refractory_us: int,
             t0_us: int, dt_us: int, width: int, start: int,
             out_t: np.ndarray, out_x: np.ndarray, out_y: np.ndarray, out_p: np.ndarray,
             out_lab: np.ndarray, n_out: int) -> tuple[int, int]:
    """Advance every pixel from ``t0_us`` to ``t0_us + dt_us`` against the new render.

    Photoreceptor: ``L = log(I + dark)`` through a first-order low-pass whose angular cutoff
    ``w = max(w_min, w_per_inten * I)`` (rad/s) falls with light (v2e); backward Euler so it
    is stable at any step. Memory drifts down by ``leak`` (log/s) to make leak ON events.
    Each threshold crossing is an event, its time interpolated linearly inside the step;
    crossings within ``refractory_us`` of the pixel's last event are suppressed (the memory
    still follows, as the reset samples the current level). An ON event is labelled -1
    (leak) when the leak drift since the pixel's last event exceeds half a threshold while
    the signal itself rose less than that (``ref``: filtered level at the last event).

    Processes pixels from ``start``; returns ``(next_pixel, n_out)``. ``next_pixel < h*w``
    means the output buffers were full before that pixel (nothing of it was changed): grow
    them and call again from there.
    """
    n_pix = inten.shape[0]
    cap = out_t.shape[0]
    dt_s = dt_us * 1e-6
    for i in range(start, n_pix):
        L = math.log(inten[i] + dark)
        w = w_per_inten * inten[i]
        if w < w_min:
            w = w_min
        a = w * dt_s / (1.0 + w * dt_s)
        lp0 = lp[i]
        lp1 = lp0 + a * (L - lp0)
        m0 = mem[i]
        m1 = m0 - leak[i] * dt_s
        g0 = lp0 - m0
        g1 = lp1 - m1
        ton = th_on[i]
        toff = th_off[i]
        n_on = 0
        n_off = 0
        if g1 >= ton:
            n_on = int(g1 / ton)
        elif g1 <= -toff:
            n_off = int(-g1 / toff)
        n = n_on + n_off
        if n == 0:
            lp[i] = lp1
            mem[i] = m1
            continue
        if n_out + n > cap:
            return i, n_out
        lab = lab_cur[i]
        if lab == 0:
            lab = lab_prev[i]
        if (n_on > 0 and leak[i] * (t0_us + dt_us - last_t[i]) * 1e-6 > 0.5 * ton
                and lp1 - ref[i] < 0.5 * ton):
            lab = -1  # leak drift since the last reset did most of the way: a leak event
        x = i % width
        y = i // width
        dg = g1 - g0
        lt = last_t[i]
        emitted = False
        for k in range(1, n + 1):
            if n_on > 0:
                level = k * ton
            else:
                level = -k * toff
            # g0 can already sit past a threshold after a noise reset: fire at the start.
            frac = (level - g0) / dg if dg != 0.0 else 0.0
            if frac < 0.0:
                frac = 0.0
            elif frac > 1.0:
                frac = 1.0
            t = t0_us + int(frac * dt_us)
            if t >= t0_us + dt_us:
                t = t0_us + dt_us - 1
            if t - lt >= refractory_us:
                out_t[n_out] = t
                out_x[n_out] = x
                out_y[n_out] = y
                out_p[n_out] = 1 if n_on > 0 else 0
                out_lab[n_out] = lab
                n_out += 1
                lt = t
                emitted = True
        last_t[i] = lt
        if emitted:
            ref[i] = lp1
        lp[i] = lp1
        if n_on > 0:
            mem[i] = m1 + n_on * ton
        else:
            mem[i] = m1 - n_off * toff
    return n_pix, n_out


@njit
def noise_step(cand_pix: np.ndarray, cand_t: np.ndarray, cand_p: np.ndarray,
               cand_u: np.ndarray, n_shot: int, illum: np.ndarray,
               rate_day: float, rate_night: float, illum_day: float, log_span: float,
               last_t: np.ndarray, refractory_us: int, width: int,
               out_t: np.ndarray, out_x: np.ndarray, out_y: np.ndarray, out_p: np.ndarray,
               out_lab: np.ndarray, n_out: int) -> int:
    """Append shot-noise (first ``n_shot`` candidates) and hot-pixel events (the rest).

    Shot candidates were drawn uniformly at the night rate; each is kept with probability
    ``rate(pixel) / rate_night``, where the rate rises from ``rate_day`` to ``rate_night``
    with the log of the light deficit ``log(illum_day / illum) / log_span`` (clipped 0..1).
    Noise events leave the pixel's memory alone (a simplification: a real reset on a noisy
    level would often add a rebound event of the other sign, which labels could not tell
    from signal) but do make the pixel refractory; candidates within ``refractory_us`` of
    the pixel's last event are lost. Caller guarantees capacity for every candidate. Label -1.
    """
    n_c = cand_pix.shape[0]
    for k in range(n_c):
        i = cand_pix[k]
        if k < n_shot:
            e = illum[i]
            f = 1.0
            if e > 0.0:
                f = math.log(illum_day / e) / log_span
                if f < 0.0:
                    f = 0.0
                elif f > 1.0:
                    f = 1.0
            r = rate_day + (rate_night - rate_day) * f
            if cand_u[k] * rate_night >= r:
                continue
        t = cand_t[k]
        if abs(t - last_t[i]) < refractory_us:
            continue
        if t > last_t[i]:
            last_t[i] = t
        p = cand_p[k]
        out_t[n_out] = t
        out_x[n_out] = i % width
        out_y[n_out] = i // width
        out_p[n_out] = p
        out_lab[n_out] = -1
        n_out += 1
    return n_out


@njit
def counting_sort(t: np.ndarray, x: np.ndarray, y: np.ndarray, p: np.ndarray,
                  lab: np.ndarray, n: int, t0_us: int, span_us: int, counts: np.ndarray,
                  st: np.ndarray, sx: np.ndarray, sy: np.ndarray, sp: np.ndarray,
                  slab: np.ndarray) -> None:
    """Stable sort of the first ``n`` events by ``t`` in ``[t0_us, t0_us + span_us)``.

    ``counts`` has at least ``span_us + 1`` slots; O(n + span) instead of O(n log n).
    """
    for j in range(span_us + 1):
        counts[j] = 0
    for k in range(n):
        counts[t[k] - t0_us + 1] += 1
    for j in range(1, span_us + 1):
        counts[j] += counts[j - 1]
    for k in range(n):
        b = t[k] - t0_us
        d = counts[b]
        counts[b] = d + 1
        st[d] = t[k]
        sx[d] = x[k]
        sy[d] = y[k]
        sp[d] = p[k]
        slab[d] = lab[k]
