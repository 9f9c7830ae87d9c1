"""Simulator kernels vs plain-Python references, on small random images."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from payload.sources.sim import _kernels as K

W, H = 13, 9


# -- references ----------------------------------------------------------------------------
def ref_sample(tex: np.ndarray, texel: float, x: float, y: float) -> float:
    n = tex.shape[0]
    u = x / texel + n / 2 - 0.5
    v = y / texel + n / 2 - 0.5
    iu, iv = math.floor(u), math.floor(v)
    au, av = u - iu, v - iv
    def t(a: int, b: int) -> float:
        return float(tex[b % n, a % n])
    return ((1 - av) * ((1 - au) * t(iu, iv) + au * t(iu + 1, iv))
            + av * ((1 - au) * t(iu, iv + 1) + au * t(iu + 1, iv + 1)))


def ground_point(M, C, u, v, z):
    d = M @ np.array([u + 0.5, v + 0.5, 1.0])
    if d[2] >= -1e-9:
        return None
    s = (z - C[2]) / d[2]
    return C[0] + s * d[0], C[1] + s * d[1]


def ref_render_ground(M, C, tex, texel, lights, base, sun):
    inten = np.zeros(W * H)
    illum = np.zeros(W * H)
    for v in range(H):
        for u in range(W):
            i = v * W + u
            g = ground_point(M, C, u, v, 0.0)
            if g is None:
                illum[i] = base
                continue
            e = base + sun
            for cx, cy, r, lev in lights:
                q = ((g[0] - cx) ** 2 + (g[1] - cy) ** 2) / r**2
                if q < 1:
                    e += lev * (1 - q) ** 2
            illum[i] = e
            inten[i] = ref_sample(tex, texel, *g) * e
    return inten, illum


def ref_render_parts(M, C, parts, tex, texel, sun, inten, illum, label):
    for row in parts:
        for v in range(int(row[K.P_Y0]), int(row[K.P_Y1])):
            for u in range(int(row[K.P_X0]), int(row[K.P_X1])):
                g = ground_point(M, C, u, v, row[K.P_Z])
                if g is None:
                    continue
                wx, wy = g[0] - row[K.P_CX], g[1] - row[K.P_CY]
                a = wx * row[K.P_COS] + wy * row[K.P_SIN]
                b = -wx * row[K.P_SIN] + wy * row[K.P_COS]
                ha, hb = row[K.P_HA], row[K.P_HB]
                if row[K.P_SHAPE] == 0:
                    sd = (math.hypot(a / ha, b / hb) - 1) * min(ha, hb)
                else:
                    sd = max(abs(a) - ha, abs(b) - hb)
                cov = min(1.0, 0.5 - sd * row[K.P_PX_PER_M])
                if cov <= 0:
                    continue
                i = v * W + u
                e = illum[i]
                if row[K.P_MODE] == 1:
                    inten[i] *= 1 - cov * sun / e
                else:
                    val = row[K.P_ALBEDO] * e
                    if row[K.P_MODE] == 2:
                        val *= ref_sample(tex, texel, a + row[K.P_TEX_DX], b + row[K.P_TEX_DY])
                    inten[i] = inten[i] * (1 - cov) + val * cov
                if cov >= 0.5:
                    label[i] = int(row[K.P_LABEL])


def ref_dvs(inten, lab_cur, lab_prev, lp, mem, ref, last_t, th_on, th_off, leak, dark, wpi,
            wmin, refr, t0, dt):
    """One DVS step, pixel by pixel, written from the model description."""
    out = []
    for i in range(len(inten)):
        L = math.log(inten[i] + dark)
        w = max(wmin, wpi * inten[i])
        a = w * dt * 1e-6 / (1 + w * dt * 1e-6)
        lp1 = lp[i] + a * (L - lp[i])
        m1 = mem[i] - leak[i] * dt * 1e-6
        g0, g1 = lp[i] - mem[i], lp1 - m1
        if g1 >= th_on[i]:
            n, step, pol = int(g1 / th_on[i]), th_on[i], 1
        elif g1 <= -th_off[i]:
            n, step, pol = int(-g1 / th_off[i]), -th_off[i], 0
        else:
            lp[i], mem[i] = lp1, m1
            continue
        lab = lab_cur[i] if lab_cur[i] != 0 else lab_prev[i]
        if pol == 1 and leak[i] * (t0 + dt - last_t[i]) * 1e-6 > 0.5 * th_on[i] \
                and lp1 - ref[i] < 0.5 * th_on[i]:
            lab = -1
        fired = False
        for k in range(1, n + 1):
            frac = (k * step - g0) / (g1 - g0) if g1 != g0 else 0.0
            t = t0 + int(min(max(frac, 0.0), 1.0) * dt)
            t = min(t, t0 + dt - 1)
            if t - last_t[i] >= refr:
                out.append((t, i % W, i // W, pol, lab))
                last_t[i] = t
                fired = True
        if fired:
            ref[i] = lp1
        lp[i] = lp1
        mem[i] = m1 + n * step
    return out


# -- fixtures ------------------------------------------------------------------------------
def camera(seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    from payload.sources.sim.camera import PinholeCamera
    cam = PinholeCamera(W, H, 10.0, float(rng.uniform(0, 30)))
    R = cam.rot_world_cam(*rng.uniform(-0.2, 0.2, 2), float(rng.uniform(-3, 3)))
    C = np.array([*rng.uniform(-3, 3, 2), rng.uniform(2, 6)])
    return cam.ray_map(R), C


def tex16(seed: int) -> np.ndarray:
    return np.random.default_rng(seed).uniform(0.05, 0.6, (16, 16)).astype(np.float32)


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 10_000))
def test_render_parts_matches_reference(seed: int) -> None:
    M, C = camera(seed)
    tex = tex16(seed)
    rng = np.random.default_rng(seed + 2)
    n = 5
    parts = np.zeros((n, K.N_PART_COLS))
    parts[:, K.P_SHAPE] = rng.integers(0, 2, n)
    parts[:, K.P_MODE] = rng.integers(0, 3, n)
    parts[:, K.P_Z] = rng.uniform(0, 1.5, n)
    parts[:, K.P_CX] = C[0] + rng.uniform(-2, 2, n)
    parts[:, K.P_CY] = C[1] + rng.uniform(-2, 2, n)
    ang = rng.uniform(0, 6.3, n)
    parts[:, K.P_COS], parts[:, K.P_SIN] = np.cos(ang), np.sin(ang)
    parts[:, K.P_HA] = rng.uniform(0.2, 1.5, n)
    parts[:, K.P_HB] = rng.uniform(0.2, 1.5, n)
    parts[:, K.P_ALBEDO] = rng.uniform(0.05, 0.6, n)
    parts[:, K.P_LABEL] = rng.integers(-1005, 7, n)
    parts[:, K.P_PX_PER_M] = rng.uniform(1, 5, n)
    parts[:, K.P_TEX_DX] = rng.uniform(-9, 9, n)
    parts[:, K.P_X0] = rng.integers(0, W // 2, n)
    parts[:, K.P_Y0] = rng.integers(0, H // 2, n)
    parts[:, K.P_X1] = rng.integers(W // 2, W + 1, n)
    parts[:, K.P_Y1] = rng.integers(H // 2, H + 1, n)
    inten = rng.uniform(0.01, 0.5, W * H).astype(np.float32)
    illum = rng.uniform(0.3, 1.0, W * H).astype(np.float32)
    label = np.zeros(W * H, np.int32)
    r_inten, r_label = inten.astype(np.float64), label.copy()
    ref_render_parts(M, C, parts, tex, 0.3, 0.6, r_inten, illum, r_label)
    K.render_parts(M, C, parts, n, tex, 0.3, 0.6, W, inten, illum, label)
    np.testing.assert_allclose(inten, r_inten, rtol=1e-4, atol=1e-6)
    np.testing.assert_array_equal(label, r_label)


def dvs_state(seed: int):
    rng = np.random.default_rng(seed)
    n = W * H
    f = np.float32
    inten = rng.uniform(0.0005, 0.6, n).astype(f)
    lp = np.log(rng.uniform(0.0005, 0.6, n) + 5e-4).astype(f)
    mem = (lp - rng.uniform(-0.2, 0.2, n)).astype(f)
    return dict(
        inten=inten, lab_cur=rng.integers(-2, 3, n).astype(np.int32),
        lab_prev=rng.integers(-2, 3, n).astype(np.int32), lp=lp, mem=mem,
        ref=(lp + rng.uniform(-0.3, 0.3, n)).astype(f),
        last_t=rng.integers(-20_000, 0, n).astype(np.int64),
        th_on=rng.uniform(0.1, 0.3, n).astype(f), th_off=rng.uniform(0.1, 0.3, n).astype(f),
        leak=rng.uniform(0, 0.2, n).astype(f))


@pytest.mark.parametrize("seed", range(8))
@pytest.mark.parametrize("refr", [0, 300])
def test_dvs_step_matches_reference(seed: int, refr: int) -> None:
    s = dvs_state(seed)
    r = {k: v.astype(np.float64) if v.dtype == np.float32 else v.copy() for k, v in s.items()}
    f = np.float32
    expect = ref_dvs(r["inten"], r["lab_cur"], r["lab_prev"], r["lp"], r["mem"], r["ref"],
                     r["last_t"], r["th_on"], r["th_off"], r["leak"], 5e-4, 2000.0, 20.0,
                     refr, 1000, 2500)
    cap = 4000
    bufs = [np.empty(cap, np.int64), np.empty(cap, np.int16), np.empty(cap, np.int16),
            np.empty(cap, np.uint8), np.empty(cap, np.int32)]
    nxt, n = K.dvs_step(s["inten"], s["lab_cur"], s["lab_prev"], s["lp"], s["mem"], s["ref"],
                        s["last_t"], s["th_on"], s["th_off"], s["leak"], f(5e-4), f(2000.0),
                        f(20.0), refr, 1000, 2500, W, 0, *bufs, 0)
    assert nxt == W * H
    got = sorted(zip(*(b[:n].tolist() for b in bufs), strict=True))
    assert len(expect) > 10  # the random state does fire
    # float32 vs float64 may move an interpolated time by 1 us; counts and pixels must agree.
    assert len(got) == len(expect)
    exp = sorted(expect)
    for g, e in zip(got, exp, strict=True):
        assert g[1:] == e[1:] and abs(g[0] - e[0]) <= 1
    np.testing.assert_allclose(s["lp"], r["lp"], rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(s["mem"], r["mem"], rtol=1e-5, atol=1e-5)
    assert np.abs(s["last_t"] - r["last_t"]).max() <= 1


def test_dvs_step_resumes_when_buffer_full() -> None:
    """A full buffer stops before a pixel (untouched) and resumes there: same output."""
    s1, s2 = dvs_state(3), dvs_state(3)
    f = np.float32
    args = (f(5e-4), f(2000.0), f(20.0), 0, 0, 2500, W)

    def bufs(cap):
        return [np.empty(cap, np.int64), np.empty(cap, np.int16), np.empty(cap, np.int16),
                np.empty(cap, np.uint8), np.empty(cap, np.int32)]

    big = bufs(10_000)
    _, n_big = K.dvs_step(*s1.values(), *args, 0, *big, 0)
    small = bufs(60)
    start, n, parts = 0, 0, []
    while start < W * H:
        before = start
        start, n = K.dvs_step(*s2.values(), *args, start, *small, 0)
        assert start > before, "no pixel needs more than 60 events here"
        parts.append([b[:n].copy() for b in small])
    assert len(parts) > 2  # the buffer did fill
    got = np.concatenate([p[0] for p in parts])
    np.testing.assert_array_equal(got, big[0][:n_big])
    np.testing.assert_array_equal(s1["mem"], s2["mem"])


def test_noise_step_thinning_and_refractory() -> None:
    n_pix = W * H
    illum = np.full(n_pix, 1.0, np.float32)
    illum[: n_pix // 2] = 1.0 / 300  # half the image at night level
    last_t = np.full(n_pix, -(10**9), np.int64)
    last_t[5] = 1000  # a pixel that just fired
    cand_pix = np.array([0, 1, n_pix - 1, n_pix - 2, 5, 5, 40], np.int64)
    cand_t = np.array([10, 20, 30, 40, 1200, 3000, 50], np.int64)
    cand_p = np.array([1, 0, 1, 0, 1, 1, 1], np.uint8)
    cand_u = np.array([0.9, 0.1, 0.9, 0.01, 0.0, 0.0, 0.99], np.float64)
    out = [np.empty(20, np.int64), np.empty(20, np.int16), np.empty(20, np.int16),
           np.empty(20, np.uint8), np.empty(20, np.int32)]
    # last candidate (pixel 40) is a hot-pixel event: never thinned
    n = K.noise_step(cand_pix, cand_t, cand_p, cand_u, 6, illum, 0.2, 4.0, 4.0, 1.0,
                     math.log(300), last_t, 500, W, *out, 0)
    # night pixels keep everything (rate = rate_night); day pixels keep u*4 < 0.2;
    # pixel 5 at t=1200 is refractory (last 1000), at 3000 it fires.
    kept_t = out[0][:n].tolist()
    assert kept_t == [10, 20, 40, 3000, 50]
    assert (out[4][:n] == -1).all()
    assert last_t[5] == 3000



def test_noise_step_thins_to_the_pixel_rate_from_the_candidate_rate() -> None:
    span = math.log(300)
    # A day frame draws its candidates at the day rate: each is kept with p = 0.2 / 0.2.
    n_pix = W * H
    rng = np.random.default_rng(4)
    k = 50
    cand = rng.integers(0, n_pix, k).astype(np.int64)
    out = [np.empty(k, np.int64), np.empty(k, np.int16), np.empty(k, np.int16),
           np.empty(k, np.uint8), np.empty(k, np.int32)]
    n = K.noise_step(cand, np.arange(k, dtype=np.int64) * 1000, np.ones(k, np.uint8),
                     rng.random(k), k, np.ones(n_pix, np.float32), 0.2, 4.0, 0.2, 1.0, span,
                     np.full(n_pix, -(10**9), np.int64), 0, W, *out, 0)
    assert n == k
    # Half the frame at night level with candidates at the night rate: day pixels keep 5 %.
    illum = np.ones(n_pix, np.float32)
    illum[: n_pix // 2] = 1.0 / 300
    big = 20_000
    cand = rng.integers(0, n_pix, big).astype(np.int64)
    out = [np.empty(big, np.int64), np.empty(big, np.int16), np.empty(big, np.int16),
           np.empty(big, np.uint8), np.empty(big, np.int32)]
    n = K.noise_step(cand, np.zeros(big, np.int64), np.ones(big, np.uint8), rng.random(big),
                     big, illum, 0.2, 4.0, 4.0, 1.0, span, np.full(n_pix, -(10**9), np.int64),
                     -1, W, *out, 0)
    pix = out[2][:n].astype(int) * W + out[1][:n]
    day = pix >= n_pix // 2
    assert np.sum(~day) == np.sum(cand < n_pix // 2)  # night: all kept
    assert np.sum(day) / np.sum(cand >= n_pix // 2) == pytest.approx(0.05, abs=0.01)

@settings(max_examples=30, deadline=None)
@given(st.integers(0, 10_000), st.integers(0, 300), st.integers(1, 5000))
def test_counting_sort_is_a_stable_sort(seed: int, n: int, span: int) -> None:
    rng = np.random.default_rng(seed)
    t = rng.integers(100, 100 + span, n).astype(np.int64)
    x = np.arange(n, dtype=np.int16)
    y = rng.integers(0, 100, n).astype(np.int16)
    p = rng.integers(0, 2, n).astype(np.uint8)
    lab = rng.integers(-5, 5, n).astype(np.int32)
    out = [np.empty(n, np.int64), np.empty(n, np.int16), np.empty(n, np.int16),
           np.empty(n, np.uint8), np.empty(n, np.int32)]
    K.counting_sort(t, x, y, p, lab, n, 100, span, np.empty(span + 2, np.int64), *out)
    order = np.argsort(t, kind="stable")
    for got, src in zip(out, (t, x, y, p, lab), strict=True):
        np.testing.assert_array_equal(got, src[order])


# -- regions of interest: spans, masks, the vectorised log ------------------------------------
def random_spans(rng: np.random.Generator, n_pix: int) -> np.ndarray:
    """Ascending disjoint ``[i0, i1)`` runs, some crossing rows, some empty of neighbours."""
    cuts = np.unique(rng.integers(0, n_pix + 1, 10))
    pairs = [(int(a), int(b)) for a, b in itertools.pairwise(cuts) if b > a]
    keep = [p for p in pairs if rng.random() < 0.6] or pairs[:1]
    return np.array(keep, np.int64).reshape(-1, 2)


def in_spans(spans: np.ndarray, n_pix: int) -> np.ndarray:
    sel = np.zeros(n_pix, bool)
    for a, b in spans:
        sel[a:b] = True
    return sel


@pytest.mark.parametrize("seed", range(6))
def test_dvs_spans_is_dvs_step_on_its_pixels_and_leaves_the_rest(seed: int) -> None:
    f = np.float32
    whole, part = dvs_state(seed), dvs_state(seed)
    spans = random_spans(np.random.default_rng(seed), W * H)
    sel = in_spans(spans, W * H)

    def bufs():
        return [np.empty(4000, np.int64), np.empty(4000, np.int16), np.empty(4000, np.int16),
                np.empty(4000, np.uint8), np.empty(4000, np.int32)]

    args = (f(5e-4), f(2000.0), f(20.0), 300, 1000, 2500, W)
    b1, b2 = bufs(), bufs()
    _, n1 = K.dvs_step(*whole.values(), *args, 0, *b1, 0)
    nxt, n2 = K.dvs_spans(*part.values(), *args, spans, len(spans), 0, *b2, 0)
    assert nxt == W * H
    pix1 = b1[2][:n1].astype(int) * W + b1[1][:n1]
    keep = sel[pix1]
    assert n2 == keep.sum() and n2 > 0
    for got, full in zip(b2, b1, strict=True):
        np.testing.assert_array_equal(got[:n2], full[:n1][keep])
    fresh = dvs_state(seed)
    for k in ("lp", "mem", "ref", "last_t"):
        np.testing.assert_array_equal(part[k][sel], whole[k][sel])
        np.testing.assert_array_equal(part[k][~sel], fresh[k][~sel])


def test_log_f32_matches_numpy() -> None:
    from payload.sources.sim._dvs_kernels import log_f32
    rng = np.random.default_rng(0)
    x = np.concatenate([np.exp(rng.uniform(-12, 3, 3000)), [1.0, 2.0, 0.5, 5e-4, 1.4142135]])
    x = x.astype(np.float32)
    out = np.empty_like(x)
    log_f32(x, out, len(x), np.empty(len(x), np.int32), np.empty(len(x), np.float32))
    np.testing.assert_allclose(out, np.log(x.astype(np.float64)), rtol=0, atol=2e-6)


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 10_000))
def test_ground_window_renders_bit_for_bit_as_the_whole_tile(seed: int) -> None:
    from payload.sources.sim.texwin import GroundWindow
    M, C = camera(seed)
    rng = np.random.default_rng(seed + 5)
    n, texel = 1024, 0.05  # a 51 m tile: the 13 x 9 view covers a small window of it
    tex = rng.uniform(0.05, 0.6, (n, n)).astype(np.float32)
    # Anywhere on the tile, the wrap seam (+-25.6 m) included.
    C = C + np.array([*rng.choice([0.0, 25.6, -25.6], 2), 0.0])
    spans = np.array([[0, W * H]], np.int64)
    outs = []
    gw = GroundWindow(W, H)
    for win, u0, v0 in (gw.get(M, C, tex, texel), (np.pad(tex, ((0, 1), (0, 1)), "wrap"), 0, 0)):
        alb = np.empty(W * H, np.float32)
        K.render_albedo_spans(M, C, win, n, u0, v0, texel, W, spans, 1, alb)
        outs.append(alb)
    assert gw.windows == 1 and gw.get(M, C, tex, texel)[0].shape[0] < n // 2  # a window
    np.testing.assert_array_equal(outs[0], outs[1])


def test_ground_window_copies_with_wrap() -> None:
    tex = np.arange(64, dtype=np.float32).reshape(8, 8)
    win = np.empty((3, 4), np.float32)
    K.ground_window(tex, 6, 5, win)
    np.testing.assert_array_equal(win, tex[np.ix_([6, 7, 0], [5, 6, 7, 0])])


def ref_part_boxes(tab: np.ndarray, cam, R: np.ndarray, C: np.ndarray) -> np.ndarray:
    """Scale and scan box of each part row, corner by corner through ``cam.project``."""
    out = tab.copy()
    for row in out:
        pts = []
        for sa, sb in ((1, 1), (1, -1), (-1, -1), (-1, 1)):
            a, b = sa * row[K.P_HA], sb * row[K.P_HB]
            pts.append((row[K.P_CX] + a * row[K.P_COS] - b * row[K.P_SIN],
                        row[K.P_CY] + a * row[K.P_SIN] + b * row[K.P_COS], row[K.P_Z]))
        uv, depth = cam.project(R, C, np.array(pts))
        row[K.P_PX_PER_M] = cam.focal_px / max(depth.mean(), 1e-3)
        row[K.P_X0] = min(max(math.floor(uv[:, 0].min()) - 1, 0), cam.width_px)
        row[K.P_Y0] = min(max(math.floor(uv[:, 1].min()) - 1, 0), cam.height_px)
        row[K.P_X1] = min(max(math.ceil(uv[:, 0].max()) + 2, 0), cam.width_px)
        row[K.P_Y1] = min(max(math.ceil(uv[:, 1].max()) + 2, 0), cam.height_px)
        if not np.all(depth > 1e-3):
            row[K.P_X1] = row[K.P_X0]
    return out


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 10_000))
def test_part_boxes_match_reference(seed: int) -> None:
    from payload.sources.sim.camera import PinholeCamera
    rng = np.random.default_rng(seed)
    cam = PinholeCamera(64, 48, 50.0, float(rng.uniform(0, 30)))
    R = cam.rot_world_cam(*rng.uniform(-0.3, 0.3, 2), float(rng.uniform(-3, 3)))
    C = np.array([*rng.uniform(-3, 3, 2), rng.uniform(2, 10)])
    n = 12
    tab = np.zeros((n, K.N_PART_COLS))
    tab[:, K.P_Z] = rng.uniform(0, 1.5, n)
    tab[:, K.P_CX:K.P_CY + 1] = rng.uniform(-15, 15, (n, 2))  # some off-view, some behind
    centre = cam.ground_point(R, C, 32.0, 24.0)  # where the optical axis meets the ground
    tab[:3, K.P_CX:K.P_CY + 1] = centre[:2] + rng.uniform(-0.5, 0.5, (3, 2))  # in view
    ang = rng.uniform(-math.pi, math.pi, n)
    tab[:, K.P_COS], tab[:, K.P_SIN] = np.cos(ang), np.sin(ang)
    tab[:, K.P_HA:K.P_HB + 1] = rng.uniform(0.05, 3, (n, 2))
    expect = ref_part_boxes(tab, cam, R, C)
    K.part_boxes(tab, n, R, C, cam.focal_px, cam.cx_px, cam.cy_px, cam.width_px,
                 cam.height_px)
    np.testing.assert_allclose(tab[:, K.P_PX_PER_M], expect[:, K.P_PX_PER_M], rtol=1e-12)
    np.testing.assert_array_equal(tab[:, K.P_X0:], expect[:, K.P_X0:])
    assert (tab[:, K.P_X1] > tab[:, K.P_X0]).any()  # some parts are in view


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 10_000))
def test_project_rect_matches_the_camera_projection_of_its_corners(seed: int) -> None:
    """The quad that bounds a part's row scan: its corners are the pinhole projection."""
    from payload.sources.sim.camera import PinholeCamera
    rng = np.random.default_rng(seed)
    cam = PinholeCamera(64, 48, 50.0, float(rng.uniform(0, 30)))
    R = cam.rot_world_cam(*rng.uniform(-0.3, 0.3, 2), float(rng.uniform(-3, 3)))
    C = np.array([*rng.uniform(-3, 3, 2), rng.uniform(4, 8)])
    M = cam.ray_map(R)
    Mi = np.empty((3, 3))
    K.inverse_3x3(M, Mi)
    np.testing.assert_allclose(Mi @ M, np.eye(3), atol=1e-9)
    pcx, pcy = C[:2] + rng.uniform(-2, 2, 2)
    z, ang = float(rng.uniform(0, 1.5)), float(rng.uniform(0, 6.3))
    ha, hb = rng.uniform(0.2, 2.0, 2)
    co, si = math.cos(ang), math.sin(ang)
    quad = np.empty((4, 2))
    assert K.project_rect(Mi, C, pcx, pcy, z, co, si, ha, hb, quad)
    corners = [(pcx + sa * ha * co - sb * hb * si, pcy + sa * ha * si + sb * hb * co, z)
               for sa, sb in ((1, 1), (1, -1), (-1, -1), (-1, 1))]
    uv, depth = cam.project(R, C, np.array(corners))
    assert np.all(depth > 0)
    np.testing.assert_allclose(quad, uv, atol=1e-6)


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 10_000))
def test_rect_spans_of_many_overlapping_rects_tile_the_union(seed: int) -> None:
    """As in a dynamic-lighting step (~100 rects: parts and pools of every sub-step), with
    empty, touching and whole-frame rects: maximal runs, the union and its complement."""
    w, h = 23, 17
    rng = np.random.default_rng(seed)
    n = int(rng.integers(0, 80))
    x0 = rng.integers(0, w + 1, n)
    y0 = rng.integers(0, h + 1, n)
    rects = np.column_stack([x0, y0, np.minimum(x0 + rng.integers(0, 8, n), w),
                             np.minimum(y0 + rng.integers(0, 8, n), h)]).astype(np.int64)
    if n and rng.random() < 0.2:
        rects[0] = (0, 0, w, h)
    if n > 2:
        rects[1, 0] = rects[2, 2]  # touching in x
    rects = rects.reshape(-1, 4)
    ref = np.zeros((h, w), bool)
    for a, b, c, d in rects:
        ref[b:d, a:c] = True
    diff = np.empty(w * h + 1, np.int32)
    on = np.empty((w * h // 2 + 1, 2), np.int64)
    off = np.empty_like(on)
    n_on, n_off = K.rect_spans(rects, len(rects), w, diff, on, off)
    np.testing.assert_array_equal(in_spans(on[:n_on], w * h), ref.ravel())
    np.testing.assert_array_equal(in_spans(off[:n_off], w * h), ~ref.ravel())
    runs = sorted([tuple(r) for r in on[:n_on]] + [tuple(r) for r in off[:n_off]])
    assert runs[0][0] == 0 and runs[-1][1] == w * h
    assert all(a[1] == b[0] for a, b in itertools.pairwise(runs))
    kinds = [bool(ref.ravel()[a]) for a, _ in runs]
    assert all(p != q for p, q in itertools.pairwise(kinds))
