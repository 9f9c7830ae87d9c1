"""The simulator's truth boxes against what its renderer draws."""

from __future__ import annotations

import math

import numpy as np
import pytest

from payload.config.schema import SimConfig
from payload.records import Lighting, MotionLevel
from payload.sources.sim import SimSource
from payload.sources.sim import _kernels as K
from payload.sources.sim.camera import PinholeCamera


def painted_labels(src: SimSource, t_us: int) -> np.ndarray:
    """The label image of what the renderer paints at ``t_us`` (parts covering >= half a
    pixel), where the events of objects come from."""
    w, h = src.cfg.width_px, src.cfg.height_px
    R, C = src._camera_t(t_us)
    parts = src._part_table(t_us * 1e-6, R, C)
    lab = np.zeros(w * h, np.int32)
    ones = np.ones(w * h, np.float32)
    K.render_parts(src.camera.ray_map(R), C, parts, parts.shape[0], np.ones((4, 4), np.float32),
                   0.04, src.scene.sun_level, w, ones.copy(), ones.copy(), lab)
    return lab.reshape(h, w)


@pytest.mark.parametrize(("motion", "tilt_deg", "scene"), [
    (MotionLevel.HOVER, 0.0, dict(n_people=4, n_vehicles=2, n_distractors=0)),
    (MotionLevel.PATROL, 30.0, dict(n_people=3, n_vehicles=3, n_distractors=0)),
    (MotionLevel.HOVER, 0.0, dict(n_people=0, n_vehicles=0, n_distractors=6)),
])
def test_truth_boxes_bound_what_is_drawn(motion: MotionLevel, tilt_deg: float,
                                         scene: dict) -> None:
    """A truth box is the image bound of the object's drawn parts (legs, torso, head; body,
    bonnet, roof, windows; a crown), not of a looser 3D box: that was 0.6 m square and from
    the ground to 1.75 m for a person, which is drawn 0.4-0.56 m wide from 0.45 to 1.72 m,
    so its box was 3-6 px too large on each side of a ~10 px person (IoU ~0.38 with what is
    drawn), and a swinging leg stuck out of it by up to 1.8 px."""
    cfg = SimConfig(duration_s=4.0, seed=2, lighting=Lighting.NIGHT, motion=motion,
                    tilt_deg=tilt_deg, ground_tile_px=1024, **scene)  # night: no shadows
    src = SimSource(cfg)
    w, h = cfg.width_px, cfg.height_px
    checked = 0
    for t_us in range(0, 4_000_000, 50_000):
        lab = painted_labels(src, t_us)
        targets = src.truth_at(t_us).targets
        for tg in targets:
            ys, xs = np.nonzero(lab == tg.target_id)
            if len(xs) < 20:
                continue
            x0, y0, x1, y1 = tg.box_px
            # every painted pixel's centre is inside the box
            assert (xs + 0.5).min() >= x0 and (xs + 0.5).max() <= x1
            assert (ys + 0.5).min() >= y0 and (ys + 0.5).max() <= y1
            # and the box is no larger than the painted pixels (antialiasing: < 1 px),
            # where nothing else is painted over it and it is not clipped
            alone = all(o is tg or o.box_px[2] <= x0 or o.box_px[0] >= x1
                        or o.box_px[3] <= y0 or o.box_px[1] >= y1 for o in targets)
            if alone and tg.visible and x0 > 0 and y0 > 0 and x1 < w and y1 < h:
                got = np.array([xs.min(), ys.min(), xs.max() + 1, ys.max() + 1])
                assert np.abs(got - np.array(tg.box_px)).max() < 1.0, (t_us, tg)
                checked += 1
    assert checked > 40


def ref_outline_bounds(rows: np.ndarray, owner: np.ndarray, n_items: int,
                       cam: PinholeCamera, R: np.ndarray, C: np.ndarray) -> np.ndarray:
    """Plain numpy ``outline_bounds``: the outline points through ``PinholeCamera.project``."""
    out = np.empty((n_items, 5))
    out[:, :2] = out[:, 4] = math.inf
    out[:, 2:4] = -math.inf
    ang = 2 * math.pi * (np.arange(32) + 0.5) / 32
    scale = 1.0 / math.cos(math.pi / 32)
    for row, k in zip(rows, owner, strict=True):
        if row[0] == 0.0:
            a, b = row[7] * scale * np.cos(ang), row[8] * scale * np.sin(ang)
        else:
            a = row[7] * np.array([1.0, 1.0, -1.0, -1.0])
            b = row[8] * np.array([1.0, -1.0, -1.0, 1.0])
        co, si = row[5], row[6]
        pts = np.stack([row[3] + a * co - b * si, row[4] + a * si + b * co,
                        np.full_like(a, row[2])], axis=1)
        uv, depth = cam.project(R, C, pts)
        out[k, :2] = np.minimum(out[k, :2], uv.min(axis=0))
        out[k, 2:4] = np.maximum(out[k, 2:4], uv.max(axis=0))
        out[k, 4] = min(out[k, 4], depth.min())
    return out


@pytest.mark.parametrize("seed", range(5))
def test_outline_bounds_matches_reference(seed: int) -> None:
    rng = np.random.default_rng(seed)
    cam = PinholeCamera(346, 260, 324.0, float(rng.uniform(0, 40)))
    R = cam.rot_world_cam(*rng.uniform(-0.3, 0.3, 2), float(rng.uniform(-math.pi, math.pi)))
    C = np.array([*rng.uniform(-5, 5, 2), 20.0])
    n_rows, n_items = 14, 5
    owner = np.sort(np.concatenate([np.arange(n_items), rng.integers(0, n_items, n_rows - 5)]))
    h = rng.uniform(-math.pi, math.pi, n_rows)
    rows = np.zeros((n_rows, 13))
    rows[:, 0] = rng.integers(0, 2, n_rows)  # ellipse / rectangle
    rows[:, 2] = rng.uniform(0.0, 4.0, n_rows)
    rows[:, 3:5] = rng.uniform(-12, 12, (n_rows, 2))
    rows[:, 5], rows[:, 6] = np.cos(h), np.sin(h)
    rows[:, 7:9] = rng.uniform(0.05, 2.5, (n_rows, 2))
    out = np.empty((n_items, 5))
    K.outline_bounds(rows, owner, n_items, R, C, cam.focal_px, cam.cx_px, cam.cy_px, out)
    np.testing.assert_allclose(out, ref_outline_bounds(rows, owner, n_items, cam, R, C),
                               rtol=1e-12, atol=1e-9)


def test_an_ellipse_bound_is_tight_and_a_turned_rectangle_bound_exact() -> None:
    cam = PinholeCamera(346, 260, 324.0, 0.0)
    R = cam.rot_world_cam(0.0, 0.0, 0.0)  # nadir, image x East, image up North
    C = np.array([0.0, 0.0, 20.0])
    c, s = math.cos(math.pi / 6), math.sin(math.pi / 6)
    rows = np.zeros((2, 13))
    rows[0, :9] = (0, 0, 2.0, 1.0, 2.0, c, s, 1.5, 0.6)  # ellipse at 2 m, turned 30 deg
    rows[1, :9] = (1, 0, 0.0, -3.0, 1.0, c, s, 2.25, 0.9)  # rectangle on the ground
    out = np.empty((2, 5))
    K.outline_bounds(rows, np.array([0, 1]), 2, R, C, 324.0, 173.0, 130.0, out)
    f = 324.0 / 18.0  # px per m at 2 m
    hx = math.hypot(1.5 * c, 0.6 * s)  # half extents of the turned ellipse along x, y
    hy = math.hypot(1.5 * s, 0.6 * c)
    ell = np.array([173 + (1 - hx) * f, 130 - (2 + hy) * f, 173 + (1 + hx) * f,
                    130 - (2 - hy) * f])
    np.testing.assert_allclose(out[0, :4], ell, atol=0.005 * 1.5 * f)  # the 32-gon: < 0.5 %
    assert np.all(out[0, :2] <= ell[:2]) and np.all(out[0, 2:4] >= ell[2:])  # never inside
    g = 324.0 / 20.0
    hx, hy = 2.25 * c + 0.9 * s, 2.25 * s + 0.9 * c
    np.testing.assert_allclose(out[1, :4], [173 + (-3 - hx) * g, 130 - (1 + hy) * g,
                                            173 + (-3 + hx) * g, 130 - (1 - hy) * g], atol=1e-9)
    np.testing.assert_allclose(out[:, 4], [18.0, 20.0])
