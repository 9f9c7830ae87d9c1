"""DVS pixel model, noise and sorting kernels of the simulator.

The pixel model runs over *spans* (flat ``[i0, i1)`` pixel ranges in raster order), so a
step can advance only the pixels of a region of interest. Inside a span it works on chunks:
a branch-free pass (vectorised by LLVM) computes the log intensity, the low-pass and the
threshold test for the whole chunk; the chunk's firing pixels are then compacted into an index
list (branch-free), their crossings counted (so a full buffer stops before any write), a
scalar loop does the event work for those only, and one vectorised pass stores every pixel's
new state (a per-pixel branch on the firing flag mispredicted often and an out-of-line event
function carried ~100 arguments: 180 -> 70 ns per event; storing quiet pixels in runs between
firing ones cost a loop per ~20-pixel run). Pure-Python twins live in
``tests/kernels/test_sim_kernels.py``.
"""

from __future__ import annotations

import math

import numpy as np

from payload._numba import njit

_CHUNK = 512  # pixels per vectorised pass: scratch stays in L1
_F1 = np.float32(1.0)
# ``x ** -1`` compiles to 1 / x without numba's zero-division check, which would keep LLVM
# from vectorising the loop (measured: 0.8 -> 0.16 ns per division).
_FM1 = np.float32(-1.0)
_LN2 = np.float32(math.log(2.0))
# 2 atanh(s) series of log(m), m in [0.707, 1.414]: |s| <= 0.172, error < 3e-8.
_C1 = np.float32(2.0)
_C3 = np.float32(2.0 / 3.0)
_C5 = np.float32(2.0 / 5.0)
_C7 = np.float32(2.0 / 7.0)
_C9 = np.float32(2.0 / 9.0)


@njit
def log_f32(x: np.ndarray, out: np.ndarray, n: int, mant: np.ndarray, expo: np.ndarray) -> None:
    """``out[:n] = log(x[:n])`` for positive float32, vectorisable (libm's logf is not).

    Splits ``x = 2^e * m`` through an int32 view of its bits (``mant``: int32 scratch,
    ``expo``: float32 scratch, both at least ``n``), folds ``m`` into ``[0.707, 1.414)`` and
    sums the odd series of ``2 atanh((m - 1) / (m + 1))``; relative error ~1e-7.
    """
    xi = x.view(np.int32)
    for k in range(n):
        b = xi[k]
        m = b & 0x7FFFFF
        big = m > 0x3504F3  # mantissa above sqrt(2): use m / 2 and e + 1
        mant[k] = m | (0x3F000000 if big else 0x3F800000)
        expo[k] = np.float32((b >> 23) - (126 if big else 127))
    mf = mant.view(np.float32)
    for k in range(n):
        m = mf[k]
        s = (m - _F1) * (m + _F1) ** _FM1  # x ** -1 == 1 / x, see _FM1
        s2 = s * s
        out[k] = expo[k] * _LN2 + s * (_C1 + s2 * (_C3 + s2 * (_C5 + s2 * (_C7 + s2 * _C9))))


@njit
def dvs_spans(inten: np.ndarray, lab_cur: np.ndarray, lab_prev: np.ndarray,
              lp: np.ndarray, mem: np.ndarray, ref: np.ndarray, last_t: np.ndarray,
              th_on: np.ndarray, th_off: np.ndarray, leak: np.ndarray,
              dark: float, w_per_inten: float, w_min: float, refractory_us: int,
              t0_us: int, dt_us: int, width: int, spans: np.ndarray, n_spans: int, start: int,
              out_t: np.ndarray, out_x: np.ndarray, out_y: np.ndarray, out_p: np.ndarray,
              out_lab: np.ndarray, n_out: int) -> tuple[int, int]:
    """Advance the pixels of ``spans[:n_spans]`` (rows ``[i0, i1)``, ascending, disjoint)
    from ``t0_us`` to ``t0_us + dt_us`` against the new render.

    Photoreceptor: ``L = log(I + dark)`` through a first-order low-pass whose angular cutoff
    ``w = max(w_min, w_per_inten * I)`` (rad/s) falls with light (v2e); backward Euler so it
    is stable at any step. Memory drifts down by ``leak`` (log/s) to make leak ON events.
    Each threshold crossing is an event, its time interpolated linearly inside the step;
    crossings within ``refractory_us`` of the pixel's last event are suppressed (the memory
    still follows, as the reset samples the current level). An ON event is labelled -1
    (leak) when the leak drift since the pixel's last event exceeds half a threshold while
    the signal itself rose less than that (``ref``: filtered level at the last event).
    ``dark``, ``w_per_inten`` and ``w_min`` are float32 (the whole pass is single precision).

    Starts at pixel ``start`` (0 for a fresh step); returns ``(next_pixel, n_out)``.
    ``next_pixel < inten.shape[0]`` means the output buffers were full before that pixel
    (nothing of it was changed): grow them and call again from there.
    """
    n_pix = inten.shape[0]
    cap = out_t.shape[0]
    dt_s = np.float32(dt_us * 1e-6)
    inv_w = 1.0 / width  # y = i // width by a multiply and a correction, not a division
    t_end = t0_us + dt_us
    xs = np.empty(_CHUNK, np.float32)
    logs = np.empty(_CHUNK, np.float32)
    mant = np.empty(_CHUNK, np.int32)
    expo = np.empty(_CHUNK, np.float32)
    lp1s = np.empty(_CHUNK, np.float32)
    m1s = np.empty(_CHUNK, np.float32)
    fire = np.empty(_CHUNK, np.bool_)
    idx = np.empty(_CHUNK, np.int32)
    ncross = np.empty(_CHUNK, np.int32)
    for sp in range(n_spans):
        i1 = spans[sp, 1]
        if i1 <= start:
            continue
        i0 = max(spans[sp, 0], start)
        for c0 in range(i0, i1, _CHUNK):
            nc = min(_CHUNK, i1 - c0)
            for k in range(nc):
                xs[k] = inten[c0 + k] + dark
            log_f32(xs, logs, nc, mant, expo)
            for k in range(nc):
                i = c0 + k
                w = max(w_min, w_per_inten * inten[i])
                wd = w * dt_s
                lp0 = lp[i]
                lp1 = lp0 + wd * (_F1 + wd) ** _FM1 * (logs[k] - lp0)
                m1 = mem[i] - leak[i] * dt_s
                g1 = lp1 - m1
                lp1s[k] = lp1
                m1s[k] = m1
                fire[k] = (g1 >= th_on[i]) | (g1 <= -th_off[i])
            # Pixels that fire, compacted (branch-free), so the event loops see only them.
            nf = 0
            for k in range(nc):
                idx[nf] = k
                nf += 1 if fire[k] else 0
            # Crossings per firing pixel; stop before the first pixel whose events might
            # not fit (nothing of it or after it is changed: the caller grows and resumes).
            lim = nc
            need = n_out
            for kf in range(nf):
                k = idx[kf]
                i = c0 + k
                g1 = lp1s[k] - m1s[k]
                if g1 >= th_on[i]:
                    nk = int(g1 / th_on[i])
                else:
                    nk = -int(-g1 / th_off[i])  # OFF counted negative
                ncross[kf] = nk
                need += abs(nk)
                if need > cap:
                    lim = k
                    nf = kf
                    break
            # Event work for the firing pixels (old lp, mem still in place), new memory
            # level into the scratch; then every pixel's state is stored in one pass.
            for kf in range(nf):
                k = idx[kf]
                i = c0 + k
                lp1 = lp1s[k]
                m1 = m1s[k]
                nk = ncross[kf]
                on = nk > 0
                n = nk if on else -nk
                step = th_on[i] if on else -th_off[i]
                g0 = lp[i] - mem[i]
                g1 = lp1 - m1
                lab = lab_cur[i]
                if lab == 0:
                    lab = lab_prev[i]
                if (on and leak[i] * (t_end - last_t[i]) * 1e-6 > 0.5 * step
                        and lp1 - ref[i] < 0.5 * step):
                    lab = -1  # leak drift since the last reset did most of the way: a leak event
                y = int(i * inv_w)
                if y * width > i:
                    y -= 1
                elif (y + 1) * width <= i:
                    y += 1
                x = i - y * width
                dg = g1 - g0
                inv_dg = 1.0 / dg if dg != 0.0 else 0.0
                lt = last_t[i]
                emitted = False
                pol = 1 if on else 0
                for kk in range(1, n + 1):
                    # g0 can already sit past a threshold after a noise reset: fire at the start.
                    frac = min(max((kk * step - g0) * inv_dg, 0.0), 1.0)
                    t = min(t0_us + int(frac * dt_us), t_end - 1)
                    if t - lt >= refractory_us:
                        out_t[n_out] = t
                        out_x[n_out] = x
                        out_y[n_out] = y
                        out_p[n_out] = pol
                        out_lab[n_out] = lab
                        n_out += 1
                        lt = t
                        emitted = True
                last_t[i] = lt
                if emitted:
                    ref[i] = lp1
                m1s[k] = m1 + n * step
            for k in range(lim):
                lp[c0 + k] = lp1s[k]
                mem[c0 + k] = m1s[k]
            if lim < nc:
                return c0 + lim, n_out
    return n_pix, n_out


@njit
def dvs_step(inten: np.ndarray, lab_cur: np.ndarray, lab_prev: np.ndarray,
             lp: np.ndarray, mem: np.ndarray, ref: np.ndarray, last_t: np.ndarray,
             th_on: np.ndarray, th_off: np.ndarray, leak: np.ndarray,
             dark: float, w_per_inten: float, w_min: float, refractory_us: int,
             t0_us: int, dt_us: int, width: int, start: int,
             out_t: np.ndarray, out_x: np.ndarray, out_y: np.ndarray, out_p: np.ndarray,
             out_lab: np.ndarray, n_out: int) -> tuple[int, int]:
    """:func:`dvs_spans` over the whole image (one span)."""
    spans = np.empty((1, 2), np.int64)
    spans[0, 0] = 0
    spans[0, 1] = inten.shape[0]
    return dvs_spans(inten, lab_cur, lab_prev, lp, mem, ref, last_t, th_on, th_off, leak,
                     dark, w_per_inten, w_min, refractory_us, t0_us, dt_us, width, spans, 1,
                     start, out_t, out_x, out_y, out_p, out_lab, n_out)


@njit
def noise_events(cand_pix: np.ndarray, cand_t: np.ndarray, cand_p: np.ndarray,
                 cand_u: np.ndarray, n_shot: int, last0: np.ndarray, illum: np.ndarray,
                 rate_day: float, rate_night: float, rate_cand: float, illum_day: float,
                 log_span: float, last_t: np.ndarray, refractory_us: int, width: int,
                 out_t: np.ndarray, out_x: np.ndarray, out_y: np.ndarray, out_p: np.ndarray,
                 out_lab: np.ndarray, n_step: int, n_out: int, mark: np.ndarray) -> int:
    """Append a step's shot-noise (first ``n_shot`` candidates) and hot-pixel events (the
    rest), each at least ``refractory_us`` from every other event of its pixel.

    Shot candidates were drawn uniformly at ``rate_cand`` (at least the highest pixel rate);
    each is kept with probability ``rate(pixel) / rate_cand``, where the rate rises from
    ``rate_day`` to ``rate_night`` with the log of the light deficit ``log(illum_day /
    illum) / log_span`` (clipped 0..1).
    Noise events leave the pixel's memory alone (a simplification: a real reset on a noisy
    level would often add a rebound event of the other sign, which labels could not tell
    from signal) but do make the pixel refractory. A candidate is lost when it falls within
    ``refractory_us`` of its pixel's last event before the step (``last0[k]``, taken before
    the step's DVS pass), of any of the step's DVS events of that pixel (``out_*[n_step:
    n_out]``) or of an earlier kept candidate of that pixel: candidates are taken in time
    order (the earliest wins), whatever order they were drawn in. ``last_t`` is raised to
    the kept events' times. Events are appended in candidate order, label -1; the caller
    guarantees capacity for every candidate. ``mark``: int32 scratch, one per pixel, all
    zero (left zero). Its pure-Python twin is in ``tests/sources/test_sim_refractory.py``.
    """
    n_c = cand_pix.shape[0]
    keep = np.zeros(n_c, np.bool_)
    for k in range(n_c):
        if k < n_shot:
            e = illum[cand_pix[k]]
            f = 1.0
            if e > 0.0:
                f = math.log(illum_day / e) / log_span
                if f < 0.0:
                    f = 0.0
                elif f > 1.0:
                    f = 1.0
            r = rate_day + (rate_night - rate_day) * f
            if cand_u[k] * rate_cand >= r:
                continue
        keep[k] = True
    # One slot per candidate pixel (mark[pixel] = slot + 1); its candidates grouped by slot.
    slot = np.empty(n_c, np.int64)
    n_slot = 0
    for k in range(n_c):
        if keep[k]:
            i = cand_pix[k]
            if mark[i] == 0:
                n_slot += 1
                mark[i] = n_slot
            slot[k] = mark[i] - 1
    c_first = np.zeros(n_slot + 1, np.int64)
    for k in range(n_c):
        if keep[k]:
            c_first[slot[k] + 1] += 1
    for s in range(n_slot):
        c_first[s + 1] += c_first[s]
    c_fill = c_first[:n_slot].copy()
    c_idx = np.empty(c_first[n_slot], np.int64)
    for k in range(n_c):
        if keep[k]:
            c_idx[c_fill[slot[k]]] = k
            c_fill[slot[k]] += 1
    # The step's DVS events on those pixels (one pass over the step's events), by slot.
    hit_s = np.empty(max(n_out - n_step, 0), np.int64)
    hit_t = np.empty(max(n_out - n_step, 0), np.int64)
    n_hit = 0
    for e in range(n_step, n_out):
        s = mark[np.int64(out_y[e]) * width + out_x[e]]
        if s > 0:
            hit_s[n_hit] = s - 1
            hit_t[n_hit] = out_t[e]
            n_hit += 1
    d_first = np.zeros(n_slot + 1, np.int64)
    for h in range(n_hit):
        d_first[hit_s[h] + 1] += 1
    for s in range(n_slot):
        d_first[s + 1] += d_first[s]
    d_fill = d_first[:n_slot].copy()
    dvs_t = np.empty(n_hit, np.int64)
    for h in range(n_hit):
        dvs_t[d_fill[hit_s[h]]] = hit_t[h]
        d_fill[hit_s[h]] += 1
    for s in range(n_slot):
        a = c_first[s]
        b = c_first[s + 1]
        # the pixel's candidates in time order (insertion sort: stable, groups are tiny)
        for m in range(a + 1, b):
            k = c_idx[m]
            q = m
            while q > a and cand_t[c_idx[q - 1]] > cand_t[k]:
                c_idx[q] = c_idx[q - 1]
                q -= 1
            c_idx[q] = k
        has_kept = False
        last_kept = 0
        for m in range(a, b):
            k = c_idx[m]
            t = cand_t[k]
            ok = abs(t - last0[k]) >= refractory_us
            if has_kept and t - last_kept < refractory_us:
                ok = False
            for d in range(d_first[s], d_first[s + 1]):
                if abs(t - dvs_t[d]) < refractory_us:
                    ok = False
            keep[k] = ok
            if ok:
                last_kept = t
                has_kept = True
    for k in range(n_c):
        i = cand_pix[k]
        mark[i] = 0
        if keep[k]:
            t = cand_t[k]
            if t > last_t[i]:
                last_t[i] = t
            out_t[n_out] = t
            out_x[n_out] = i % width
            out_y[n_out] = i // width
            out_p[n_out] = cand_p[k]
            out_lab[n_out] = -1
            n_out += 1
    return n_out


@njit
def noise_step(cand_pix: np.ndarray, cand_t: np.ndarray, cand_p: np.ndarray,
               cand_u: np.ndarray, n_shot: int, illum: np.ndarray,
               rate_day: float, rate_night: float, rate_cand: float, illum_day: float,
               log_span: float, last_t: np.ndarray, refractory_us: int, width: int,
               out_t: np.ndarray, out_x: np.ndarray, out_y: np.ndarray, out_p: np.ndarray,
               out_lab: np.ndarray, n_out: int) -> int:
    """:func:`noise_events` for candidates whose pixels have no event in the step so far:
    ``last_t`` is each pixel's last event (the step loop calls :func:`noise_events`)."""
    mark = np.zeros(last_t.shape[0], np.int32)
    return noise_events(cand_pix, cand_t, cand_p, cand_u, n_shot, last_t[cand_pix], illum,
                        rate_day, rate_night, rate_cand, illum_day, log_span, last_t,
                        refractory_us, width, out_t, out_x, out_y, out_p, out_lab, n_out,
                        n_out, mark)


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
