"""Factored ground render kernels (albedo, shading, rect spans) vs plain-Python references."""

from __future__ import annotations

import itertools

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from payload.sources.sim import _kernels as K
from payload.sources.sim.camera import PinholeCamera
from payload.sources.sim.planner import _clip_boxes, light_rects, pool_corners
from tests.kernels.test_sim_kernels import (
    H,
    W,
    camera,
    ground_point,
    in_spans,
    random_spans,
    ref_render_ground,
    ref_sample,
    tex16,
)


# -- references ----------------------------------------------------------------------------
def ref_albedo(M, C, tex, texel):
    alb = np.zeros(W * H)
    for v in range(H):
        for u in range(W):
            g = ground_point(M, C, u, v, 0.0)
            if g is not None:
                alb[v * W + u] = ref_sample(tex, texel, *g)
    return alb


def ref_shade(M, C, alb0, alb1, frac, lights, base, sun):
    """Per pixel: illumination as ``ref_render_ground`` (every light everywhere), albedo
    interpolated ``frac`` of the way from ``alb0`` to ``alb1``."""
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
            inten[i] = (alb0[i] + frac * (alb1[i] - alb0[i])) * e
    return inten, illum


def real_camera(seed: int) -> tuple[PinholeCamera, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    cam = PinholeCamera(W, H, 10.0, float(rng.uniform(0, 30)))
    R = cam.rot_world_cam(*rng.uniform(-0.2, 0.2, 2), float(rng.uniform(-3, 3)))
    C = np.array([*rng.uniform(-3, 3, 2), rng.uniform(2, 6)])
    return cam, R, C


# -- tests -----------------------------------------------------------------------------------
@settings(max_examples=25, deadline=None)
@given(st.integers(0, 10_000))
def test_render_albedo_spans_matches_reference_on_its_spans(seed: int) -> None:
    M, C = camera(seed)
    tex = tex16(seed)
    spans = random_spans(np.random.default_rng(seed + 7), W * H)
    alb = np.full(W * H, -1.0, np.float32)
    win = np.pad(tex, ((0, 1), (0, 1)), mode="wrap")  # the whole tile as a window
    K.render_albedo_spans(M, C, win, tex.shape[0], 0, 0, 0.3, W, spans, len(spans), alb)
    sel = in_spans(spans, W * H)
    np.testing.assert_allclose(alb[sel], ref_albedo(M, C, tex, 0.3)[sel], rtol=1e-5,
                               atol=1e-6)
    assert (alb[~sel] == -1).all()


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 10_000), st.floats(0.0, 1.0))
def test_shade_spans_matches_reference_with_light_boxes(seed: int, frac: float) -> None:
    cam, R, C = real_camera(seed)
    M = cam.ray_map(R)
    rng = np.random.default_rng(seed + 11)
    lights = np.column_stack([rng.uniform(-3, 3, 3), rng.uniform(-3, 3, 3),
                              rng.uniform(0.3, 2, 3), rng.uniform(0, 0.5, 3)])
    boxes = light_rects(cam, R, C, lights, W, H)  # the boxes the simulator uses
    alb0 = rng.uniform(0.04, 0.65, W * H).astype(np.float32)
    alb1 = rng.uniform(0.04, 0.65, W * H).astype(np.float32)
    spans = random_spans(rng, W * H)
    inten = np.full(W * H, -1.0, np.float32)
    illum = np.full(W * H, -1.0, np.float32)
    label = np.arange(W * H, dtype=np.int32) + 3
    lab_prev = np.full(W * H, -9, np.int32)
    K.shade_spans(M, C, alb0, alb1, frac, lights, 3, boxes, 0.2, 0.7, W, spans, len(spans),
                  inten, illum, label, lab_prev)
    ri, re = ref_shade(M, C, alb0.astype(float), alb1.astype(float), frac, lights, 0.2, 0.7)
    sel = in_spans(spans, W * H)
    np.testing.assert_allclose(inten[sel], ri[sel], rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(illum[sel], re[sel], rtol=1e-5)
    assert (label[sel] == 0).all() and (lab_prev[sel] == np.arange(W * H)[sel] + 3).all()
    assert (inten[~sel] == -1).all() and (illum[~sel] == -1).all()
    assert (lab_prev[~sel] == -9).all() and (label[~sel] == np.arange(W * H)[~sel] + 3).all()


@settings(max_examples=15, deadline=None)
@given(st.integers(0, 10_000))
def test_albedo_then_shade_is_the_fused_ground_render(seed: int) -> None:
    """frac = 1 on the end albedo gives the reference ground render (albedo x lights)."""
    M, C = camera(seed)
    tex = tex16(seed)
    rng = np.random.default_rng(seed + 13)
    lights = np.column_stack([rng.uniform(-3, 3, 2), rng.uniform(-3, 3, 2),
                              rng.uniform(0.5, 3, 2), rng.uniform(0, 0.5, 2)])
    everywhere = np.tile(np.array([[0, 0, W, H]], np.int64), (2, 1))
    win = np.pad(tex, ((0, 1), (0, 1)), mode="wrap")
    whole = np.array([[0, W * H]], np.int64)
    alb = np.empty(W * H, np.float32)
    K.render_albedo_spans(M, C, win, tex.shape[0], 0, 0, 0.3, W, whole, 1, alb)
    inten = np.empty(W * H, np.float32)
    illum = np.empty(W * H, np.float32)
    lab = np.zeros(W * H, np.int32)
    K.shade_spans(M, C, alb, alb, 1.0, lights, 2, everywhere, 0.2, 0.7, W, whole, 1, inten,
                  illum, lab, np.zeros(W * H, np.int32))
    ri, re = ref_render_ground(M, C, tex, 0.3, lights, 0.2, 0.7)
    np.testing.assert_allclose(inten, ri, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(illum, re, rtol=1e-5)


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 10_000))
def test_rect_spans_tiles_the_image_into_the_union_and_the_rest(seed: int) -> None:
    rng = np.random.default_rng(seed)
    n = int(rng.integers(0, 6))
    x0 = rng.integers(0, W + 1, n)
    y0 = rng.integers(0, H + 1, n)
    rects = np.column_stack([x0, y0, np.minimum(x0 + rng.integers(0, W, n), W),
                             np.minimum(y0 + rng.integers(0, H, n), H)])
    rects = rects.astype(np.int64).reshape(-1, 4)
    ref = np.zeros((H, W), bool)
    for a, b, c, d in rects:
        ref[b:d, a:c] = True
    diff = np.full(W * H + 1, 99, np.int32)  # scratch: any content
    on = np.empty((W * H // 2 + 1, 2), np.int64)
    off = np.empty_like(on)
    n_on, n_off = K.rect_spans(rects, n, W, diff, on, off)
    np.testing.assert_array_equal(in_spans(on[:n_on], W * H), ref.ravel())
    np.testing.assert_array_equal(in_spans(off[:n_off], W * H), ~ref.ravel())
    runs = sorted([tuple(r) for r in on[:n_on]] + [tuple(r) for r in off[:n_off]])
    assert runs[0][0] == 0 and runs[-1][1] == W * H
    assert all(a[1] == b[0] for a, b in itertools.pairwise(runs))  # tiling
    assert all(b > a for a, b in runs)  # no empty run
    # maximal runs: consecutive runs alternate between covered and not
    kinds = [bool(ref.ravel()[a]) for a, _ in runs]
    assert all(p != q for p, q in itertools.pairwise(kinds))


# -- light pools narrowed to their chord: the same bits as the whole box ---------------------
W2, H2 = 64, 48  # pools several pixels wide, so rows cut their discs off-centre


def pool_scene(seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    cam = PinholeCamera(W2, H2, 40.0, float(rng.uniform(0, 40)))
    R = cam.rot_world_cam(*rng.uniform(-0.3, 0.3, 2), float(rng.uniform(-3, 3)))
    C = np.array([*rng.uniform(-3, 3, 2), rng.uniform(2, 6)])
    n = int(rng.integers(1, 5))
    lights = np.column_stack([rng.uniform(-6, 6, n), rng.uniform(-6, 6, n),
                              rng.uniform(0.2, 4, n), rng.uniform(0, 0.5, n)])
    return cam.ray_map(R), C, lights, light_rects(cam, R, C, lights, W2, H2)


def ref_illum_box_f32(M, C, lights, boxes, base, sun, v, ua, ub):
    """The box scan as the kernel did it before the chords, op for op in float32 (numpy
    scalars round like the kernel): every pixel of every box on the row."""
    f32 = np.float32
    vc = v + 0.5
    r0 = M[0, 1] * vc + M[0, 2]
    r1 = M[1, 1] * vc + M[1, 2]
    r2 = M[2, 1] * vc + M[2, 2]
    out = {}
    for u in range(ua, ub):
        uc = u + 0.5
        dz = M[2, 0] * uc + r2
        if not dz < -1e-9:
            out[u] = f32(base)
            continue
        s = -C[2] * (1.0 / dz)
        gx = f32(C[0] + s * (M[0, 0] * uc + r0))
        gy = f32(C[1] + s * (M[1, 0] * uc + r1))
        e = f32(base + sun)
        for j in range(lights.shape[0]):
            x0, y0, x1, y1 = boxes[j]
            if not (y0 <= v < y1 and x0 <= u < x1):
                continue
            ddx = gx - f32(lights[j, 0])
            ddy = gy - f32(lights[j, 1])
            q = f32(1.0) - (ddx * ddx + ddy * ddy) * f32(1.0 / (lights[j, 2] * lights[j, 2]))
            q = q if q > f32(0.0) else f32(0.0)
            e = e + f32(lights[j, 3]) * q * q
        out[u] = e
    return out


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 10_000))
def test_pool_chord_holds_every_pixel_its_pool_lights(seed: int) -> None:
    M, C, lights, boxes = pool_scene(seed)
    f32 = np.float32
    for j in range(lights.shape[0]):
        x0, y0, x1, y1 = (int(b) for b in boxes[j])
        one = lights[j:j + 1]
        for v in range(y0, y1):
            vc = v + 0.5
            r0 = M[0, 1] * vc + M[0, 2]
            r1 = M[1, 1] * vc + M[1, 2]
            r2 = M[2, 1] * vc + M[2, 2]
            a, b = K.pool_chord(lights[j, 0], lights[j, 1], lights[j, 2], C[0], C[1], C[2],
                                M[0, 0], M[1, 0], M[2, 0], r0, r1, r2, x0, x1)
            assert x0 <= a and b <= x1
            lit = ref_illum_box_f32(M, C, one, boxes[j:j + 1], 0.0, 0.0, v, x0, x1)
            for u, e in lit.items():
                if e != f32(0.0):
                    assert a <= u < b, (j, v, u, a, b)


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 10_000), st.sampled_from([0.0, 0.37, 1.0]))
def test_shade_spans_is_the_box_scan_bit_for_bit(seed: int, frac: float) -> None:
    M, C, lights, boxes = pool_scene(seed)
    rng = np.random.default_rng(seed + 5)
    n_pix = W2 * H2
    alb0 = rng.uniform(0.04, 0.65, n_pix).astype(np.float32)
    alb1 = rng.uniform(0.04, 0.65, n_pix).astype(np.float32)
    spans = random_spans(rng, n_pix) if seed % 2 else np.array([[0, n_pix]], np.int64)
    inten = np.full(n_pix, -1.0, np.float32)
    illum = np.full(n_pix, -1.0, np.float32)
    label = np.zeros(n_pix, np.int32)
    K.shade_spans(M, C, alb0, alb1, frac, lights, lights.shape[0], boxes, 0.02, 0.0, W2,
                  spans, len(spans), inten, illum, label, np.zeros(n_pix, np.int32))
    f = np.float32(frac)
    for i0, i1 in spans:
        for v in range(i0 // W2, (i1 - 1) // W2 + 1):
            ua, ub = max(i0 - v * W2, 0), min(i1 - v * W2, W2)
            ref = ref_illum_box_f32(M, C, lights, boxes, 0.02, 0.0, v, ua, ub)
            for u, e in ref.items():
                i = v * W2 + u
                assert illum[i] == e, (v, u)
                assert inten[i] == (alb0[i] + f * (alb1[i] - alb0[i])) * e, (v, u)


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 10_000))
def test_light_rects_are_the_numpy_boxes(seed: int) -> None:
    """The kernels behind ``light_rects`` give the boxes of the numpy corners and clip
    (``_clip_boxes``), including pools partly behind the camera (steep tilts)."""
    rng = np.random.default_rng(seed)
    cam = PinholeCamera(W2, H2, 40.0, float(rng.uniform(0, 80)))
    R = cam.rot_world_cam(*rng.uniform(-0.6, 0.6, 2), float(rng.uniform(-3, 3)))
    C = np.array([*rng.uniform(-3, 3, 2), rng.uniform(0.5, 6)])
    n = int(rng.integers(1, 6))
    lights = np.column_stack([rng.uniform(-20, 20, n), rng.uniform(-20, 20, n),
                              rng.uniform(0.2, 8, n), rng.uniform(0, 0.5, n)])
    corners = np.empty((n, 4, 3))
    for k, (sa, sb) in enumerate(((1, 1), (1, -1), (-1, -1), (-1, 1))):
        corners[:, k, 0] = lights[:, 0] + sa * lights[:, 2]
        corners[:, k, 1] = lights[:, 1] + sb * lights[:, 2]
        corners[:, k, 2] = 0.0
    got = np.empty((n, 4, 3))
    pool_corners(lights, got)
    assert np.array_equal(got, corners)
    uv, depth = cam.project(R, C, corners)
    ref = _clip_boxes(uv, np.all(depth > 1e-3, axis=1), W2, H2)
    np.testing.assert_array_equal(light_rects(cam, R, C, lights, W2, H2), ref)
