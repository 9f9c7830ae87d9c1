"""What is on the ground and how it is lit: intruders, distractors, light sources.

Intruders walk or drive on straight-ish routes that cross the camera's footprint at a
planned time (some at the start, some later, some leaving), so that every flight has
targets entering and leaving the view. Each is drawn as a few horizontal primitives at
their true heights (shadow, legs, torso, head; body, bonnet, roof, windows), which gives the
parallax of a 3D object seen from above. Colours are drawn independently of the ground, so
contrast has either sign and is sometimes weak.

Distractors are trees/bushes whose crowns sway (texture moves with them) and, in sunlight,
cast swaying shadows; some are only the moving shadow of a tree outside the view. They make
events but are not intruders (truth kind DISTRACTOR, label/truth id ``-(1000 + j)``).

Lighting: day = sun + sky (shadows remove the sun's share); night = a uniform level
``night_illum_ratio`` of day, with headlight pools ahead of vehicles; dynamic = night plus
sweeping searchlights and mains lamps flickering at ``flicker_hz``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from payload.config.schema import SimConfig
from payload.records import Lighting, TargetKind, TargetTruth
from payload.sources.sim import _kernels as K
from payload.sources.sim.trajectory import Trajectory

DISTRACTOR_LABEL_BASE = 1000


@dataclass(frozen=True, slots=True)
class Target:
    target_id: int
    kind: TargetKind
    p0: tuple[float, float]  # position at t_c, ENU m
    heading: float  # direction of travel, rad from East (math convention)
    speed: float  # m/s
    t_c: float  # s
    wobble_m: float
    wobble_hz: float
    phase: float
    colours: tuple[float, ...]
    gait_hz: float

    def state(self, t_s: float) -> tuple[float, float, float, float]:
        """(x, y, vx, vy) in ENU m and m/s."""
        c, s = math.cos(self.heading), math.sin(self.heading)
        d = self.speed * (t_s - self.t_c)
        w = 2 * math.pi * self.wobble_hz
        off = self.wobble_m * math.sin(w * t_s + self.phase)
        doff = self.wobble_m * w * math.cos(w * t_s + self.phase)
        x = self.p0[0] + c * d - s * off
        y = self.p0[1] + s * d + c * off
        return x, y, c * self.speed - s * doff, s * self.speed + c * doff


@dataclass(frozen=True, slots=True)
class Distractor:
    label: int  # negative
    pos: tuple[float, float]
    radius_m: float
    height_m: float
    shadow_only: bool
    sway_m: float
    sway_hz: float
    flutter_m: float
    flutter_hz: float
    phase: float
    albedo: float

    def sway(self, t_s: float) -> tuple[float, float, float, float]:
        """Crown displacement (dx, dy) and leaf texture offset, m."""
        w = 2 * math.pi * self.sway_hz
        gust = 1.0 + 0.5 * math.sin(0.13 * w * t_s + self.phase)
        dx = self.sway_m * gust * math.sin(w * t_s + self.phase)
        dy = 0.4 * self.sway_m * gust * math.sin(1.3 * w * t_s + 2 * self.phase)
        wf = 2 * math.pi * self.flutter_hz
        return (dx, dy, self.flutter_m * math.sin(wf * t_s),
                self.flutter_m * math.cos(1.7 * wf * t_s + self.phase))


class Scene:
    """Targets, distractors and lights planned from the config and the flight path."""

    def __init__(self, cfg: SimConfig, traj: Trajectory, footprint_m: tuple[float, float],
                 rng: np.random.Generator) -> None:
        self.cfg = cfg
        dur = cfg.duration_s
        fw, fh = footprint_m
        day = cfg.lighting is Lighting.DAY
        self.sun_level = (1.0 - cfg.sky_fraction) if day else 0.0
        self.base_illum = cfg.sky_fraction if day else cfg.night_illum_ratio
        el = math.radians(cfg.sun_elevation_deg)
        az = math.radians(cfg.sun_azimuth_deg)  # from North, clockwise: direction TO the sun
        # Shadows fall away from the sun: offset per metre of height, ENU.
        k = 1.0 / math.tan(el)
        self.shadow_dir = (-math.sin(az) * k, -math.cos(az) * k)

        self.targets: list[Target] = []
        kinds = [TargetKind.PERSON] * cfg.n_people + [TargetKind.VEHICLE] * cfg.n_vehicles
        n = len(kinds)
        for i, kind in enumerate(kinds):
            # Crossing times spread over the flight; the first one at the start.
            if i == 0:
                t_c = rng.uniform(0.0, 0.3) * dur
            else:
                t_c = rng.uniform(-0.2, 1.1) * dur
            colours: tuple[float, ...]
            if kind is TargetKind.VEHICLE:
                t_c = float(np.clip(t_c, 0.1 * dur, 0.9 * dur))
                speed = rng.uniform(3.0, 12.0)
                colours = (float(rng.choice([0.05, 0.08, 0.2, 0.35, 0.5, 0.6, 0.65])),)
                wob, wob_hz = 0.0, 0.0
            else:
                speed = rng.uniform(2.5, 4.0) if rng.random() < 0.25 else rng.uniform(0.8, 1.8)
                colours = tuple(float(c) for c in rng.uniform(0.05, 0.65, 3))  # legs, torso, hair
                wob, wob_hz = rng.uniform(0.2, 1.0), rng.uniform(0.02, 0.1)
            dx, dy, _ = traj.position(t_c)
            off = rng.uniform(-0.3, 0.3, 2) * np.array([fw, fh])
            self.targets.append(Target(
                i + 1, kind, (dx + float(off[0]), dy + float(off[1])),
                float(rng.uniform(-math.pi, math.pi)), float(speed), float(t_c), float(wob),
                float(wob_hz), float(rng.uniform(0, 2 * math.pi)), colours,
                float(speed / 0.75 / 2)))  # steps of ~0.75 m, a gait cycle is two steps
        del n

        self.distractors: list[Distractor] = []
        for j in range(cfg.n_distractors):
            t_at = rng.uniform(0.0, 1.0) * dur if traj.speed > 0 else 0.0
            dx, dy, _ = traj.position(t_at)
            off = rng.uniform(-0.4, 0.4, 2) * np.array([fw, fh])
            shadow_only = day and rng.random() < 0.3
            self.distractors.append(Distractor(
                -(DISTRACTOR_LABEL_BASE + j), (dx + float(off[0]), dy + float(off[1])),
                float(rng.uniform(0.6, 1.8)), float(rng.uniform(1.5, 4.0)), shadow_only,
                float(rng.uniform(0.05, 0.2)), float(rng.uniform(0.3, 1.5)),
                float(rng.uniform(0.01, 0.04)), float(rng.uniform(3.0, 6.0)),
                float(rng.uniform(0, 2 * math.pi)), float(rng.uniform(0.5, 0.9))))

        # Light sources (not in daylight, where they would be invisible against the sun).
        self.searchlights: list[tuple[float, ...]] = []
        self.lamps: list[tuple[float, ...]] = []
        if cfg.lighting is Lighting.DYNAMIC:
            for _ in range(cfg.n_searchlights):
                ax, ay = rng.uniform(-0.3, 0.3, 2) * np.array([fw, fh])
                r_sweep = rng.uniform(4.0, 10.0)
                speed = rng.uniform(2.0, 6.0)
                self.searchlights.append((float(ax), float(ay), float(r_sweep),
                                          float(speed / r_sweep * rng.choice([-1, 1])),
                                          float(rng.uniform(0, 2 * math.pi)),
                                          float(rng.uniform(3.0, 6.0)),
                                          float(rng.uniform(0.03, 0.1))))
            for _ in range(cfg.n_flicker_lamps):
                ax, ay = rng.uniform(-0.3, 0.3, 2) * np.array([fw, fh])
                self.lamps.append((float(ax), float(ay), float(rng.uniform(5.0, 9.0)),
                                   float(rng.uniform(0.04, 0.1)),
                                   float(rng.uniform(0, 2 * math.pi))))
        self.headlights = cfg.lighting is not Lighting.DAY
        self._shadow_only = {float(d.label) for d in self.distractors if d.shadow_only}
        self.max_sway_mps = max([2 * math.pi * (1.5 * d.sway_hz * d.sway_m * 1.5
                                                + 3.0 * 1.7 * d.flutter_hz * d.flutter_m)
                                 for d in self.distractors] + [0.0])
        self.max_light_speed_mps = max([s[2] * abs(s[3]) for s in self.searchlights] + [0.0])

    # -- per render ------------------------------------------------------------------------
    def lights(self, t_s: float) -> np.ndarray:
        rows: list[tuple[float, float, float, float]] = []
        for ax, ay, r, w, ph, rad, lev in self.searchlights:
            rows.append((ax + r * math.cos(w * t_s + ph), ay + r * math.sin(w * t_s + ph),
                         rad, lev))
        depth = self.cfg.flicker_depth
        for ax, ay, rad, lev, ph in self.lamps:
            # Lamp on rectified mains: light ~ sin^2, i.e. a dip at flicker_hz.
            mod = 1.0 - depth * (0.5 + 0.5 * math.cos(2 * math.pi * self.cfg.flicker_hz * t_s + ph))
            rows.append((ax, ay, rad, lev * mod))
        if self.headlights:
            for tg in self.targets:
                if tg.kind is TargetKind.VEHICLE:
                    x, y, _, _ = tg.state(t_s)
                    c, s = math.cos(tg.heading), math.sin(tg.heading)
                    rows.append((x + 7.0 * c, y + 7.0 * s, 5.0, 0.03))
        arr = np.zeros((max(len(rows), 1), K.N_LIGHT_COLS))
        if rows:
            arr[: len(rows)] = rows
        return arr[: len(rows)] if rows else arr[:0]

    def parts(self, t_s: float) -> list[tuple[float, ...]]:
        """Primitive rows (without bbox / scale columns), in paint order."""
        shadows, bodies = self._rows(t_s)
        bodies.sort(key=lambda r: r[2])
        return shadows + bodies

    def _rows(self, t_s: float) -> tuple[list[tuple[float, ...]], list[tuple[float, ...]]]:
        """:meth:`parts`' shadow rows and body rows, each in target then distractor order."""
        shadows: list[tuple[float, ...]] = []
        bodies: list[tuple[float, ...]] = []
        sdx, sdy = self.shadow_dir
        sun = self.sun_level > 0
        for tg in self.targets:
            x, y, vx, vy = tg.state(t_s)
            h = math.atan2(vy, vx) if (vx or vy) else tg.heading
            c, s = math.cos(h), math.sin(h)
            lab = float(tg.target_id)
            if tg.kind is TargetKind.PERSON:
                legs, torso, hair = tg.colours
                if sun:
                    shadows.append(_shadow(x, y, 1.7, 0.3, 0.25, sdx, sdy, 0, lab))
                swing = min(0.3, 0.2 * tg.speed) * math.sin(2 * math.pi * tg.gait_hz * t_s)
                for side, sgn in ((-0.11, 1.0), (0.11, -1.0)):
                    bodies.append((0, 0, 0.45, x + c * sgn * swing - s * side,
                                   y + s * sgn * swing + c * side, c, s, 0.13, 0.08, legs,
                                   lab, 0.0, 0.0))
                bodies.append((0, 0, 1.35, x, y, c, s, 0.2, 0.28, torso, lab, 0.0, 0.0))
                bodies.append((0, 0, 1.72, x + 0.03 * c, y + 0.03 * s, c, s, 0.11, 0.1, hair,
                               lab, 0.0, 0.0))
            else:
                (body,) = tg.colours
                if sun:
                    shadows.append(_shadow(x, y, 1.5, 2.3, 0.95, sdx, sdy, 1, lab, c, s))
                bodies.append((1, 0, 0.7, x, y, c, s, 2.25, 0.9, body, lab, 0.0, 0.0))
                bodies.append((1, 0, 0.95, x, y, c, s, 2.2, 0.86, min(0.65, body * 1.08), lab,
                               0.0, 0.0))
                bodies.append((1, 0, 1.2, x + 0.95 * c, y + 0.95 * s, c, s, 0.35, 0.72, 0.06,
                               lab, 0.0, 0.0))
                bodies.append((1, 0, 1.25, x - 1.55 * c, y - 1.55 * s, c, s, 0.25, 0.72, 0.07,
                               lab, 0.0, 0.0))
                bodies.append((1, 0, 1.45, x - 0.35 * c, y - 0.35 * s, c, s, 1.0, 0.78, body,
                               lab, 0.0, 0.0))
        for d in self.distractors:
            dx, dy, fx, fy = d.sway(t_s)
            lab = float(d.label)
            cx, cy = d.pos[0] + dx, d.pos[1] + dy
            if sun:
                # The shadow sways with the crown; it is what an off-view tree shows.
                shadows.append((0, 1, 0.0, cx + sdx * d.height_m, cy + sdy * d.height_m,
                                1.0, 0.0, d.radius_m, d.radius_m * 0.9, 0.0, lab, 0.0, 0.0))
            if not d.shadow_only:
                bodies.append((0, 2, d.height_m, cx, cy, 1.0, 0.0, d.radius_m,
                               d.radius_m * 0.9, d.albedo, lab, 3.0 * fx + 37.0 * d.label,
                               3.0 * fy))
        return shadows, bodies

    def boxes_3d(self, t_s: float) -> list[tuple[int, TargetKind, np.ndarray, tuple, tuple]]:
        """Per target and distractor: (id, kind, 8 corners (8,3), world pos, velocity); the
        corners are of a 3D box around it, for the occlusion test (its image box is that of
        its drawn parts, :meth:`drawn_rows`)."""
        out = []
        for tg in self.targets:
            x, y, vx, vy = tg.state(t_s)
            if tg.kind is TargetKind.PERSON:
                ha, hb, hz = 0.3, 0.3, 1.75
            else:
                ha, hb, hz = 2.25, 0.9, 1.5
            h = math.atan2(vy, vx)
            out.append((tg.target_id, tg.kind, _box_corners(x, y, h, ha, hb, hz), (x, y, 0.0),
                        (vx, vy)))
        for d in self.distractors:
            dx, dy, _, _ = d.sway(t_s)
            cx, cy = d.pos[0] + dx, d.pos[1] + dy
            r = d.radius_m
            if d.shadow_only:
                sx, sy = self.shadow_dir
                cx, cy, hz = cx + sx * d.height_m, cy + sy * d.height_m, 0.0
            else:
                hz = d.height_m
            out.append((d.label, TargetKind.DISTRACTOR, _box_corners(cx, cy, 0.0, r, r, hz),
                        (cx, cy, 0.0), (0.0, 0.0)))
        return out

    def crowns(self, t_s: float) -> np.ndarray:
        """Opaque tree crowns at ``t_s``: rows ``(cx, cy, z, ra, rb)`` (ENU m; axis-aligned
        ellipses at height ``z``, as ``parts`` draws them)."""
        rows = []
        for d in self.distractors:
            if d.shadow_only:
                continue
            dx, dy, _, _ = d.sway(t_s)
            rows.append((d.pos[0] + dx, d.pos[1] + dy, d.height_m, d.radius_m,
                         d.radius_m * 0.9))
        return np.array(rows, dtype=np.float64).reshape(-1, 5)

    def drawn_rows(self, t_s: float, ids: list[int]) -> tuple[np.ndarray, np.ndarray]:
        """What the truth boxes bound: the part rows :meth:`parts` draws for ``ids`` (target
        ids and distractor labels) at ``t_s``, shadows left out (a shadow-only distractor is
        its shadow), ``(r, 13)``, and each row's index into ``ids`` ``(r,)``, ascending;
        every id owns at least one row."""
        shadows, bodies = self._rows(t_s)
        bodies += [r for r in shadows if r[10] in self._shadow_only]
        index = {float(tid): k for k, tid in enumerate(ids)}
        owner = np.array([index[r[10]] for r in bodies], dtype=np.int64)
        order = np.argsort(owner, kind="stable")
        return np.array(bodies, dtype=np.float64).reshape(-1, 13)[order], owner[order]

    def max_target_speed_mps(self) -> float:
        return max([tg.speed + 2 * math.pi * tg.wobble_hz * tg.wobble_m
                    for tg in self.targets] + [0.0])


def _shadow(x: float, y: float, height: float, ha: float, hb: float, sdx: float, sdy: float,
            shape: int, lab: float, c: float = 1.0, s: float = 0.0) -> tuple[float, ...]:
    """Ground shadow of an object of ``height``: stretched and offset away from the sun."""
    length = math.hypot(sdx, sdy) * height
    if shape == 0:  # person: an ellipse from the feet along the sun direction
        ang = math.atan2(sdy, sdx)
        return (0, 1, 0.0, x + sdx * height / 2, y + sdy * height / 2, math.cos(ang),
                math.sin(ang), ha + length / 2, hb, 0.0, lab, 0.0, 0.0)
    # vehicle: its footprint shifted by half the shadow length, grown by the rest
    return (1, 1, 0.0, x + sdx * height / 2, y + sdy * height / 2, c, s,
            ha + abs(sdx * c + sdy * s) * height / 2, hb + abs(-sdx * s + sdy * c) * height / 2,
            0.0, lab, 0.0, 0.0)


def _box_corners(x: float, y: float, h: float, ha: float, hb: float, hz: float) -> np.ndarray:
    c, s = math.cos(h), math.sin(h)
    pts = []
    for z in (0.0, hz):
        for a, b in ((ha, hb), (ha, -hb), (-ha, -hb), (-ha, hb)):
            pts.append((x + a * c - b * s, y + a * s + b * c, z))
    return np.array(pts)


# Where a target is sampled for occlusion: a 3x3 grid on its box's top face and at 3/4 of
# its height (what a camera above sees: head and shoulders, a roof), as fractions of the box.
_OCC_UV = np.array([(u, v) for u in (0.2, 0.5, 0.8) for v in (0.2, 0.5, 0.8)])
_OCC_Z = (1.0, 0.75)


def occluded_fraction(corners: np.ndarray, camera_m: np.ndarray, crowns: np.ndarray) -> float:
    """Share of a target's sample points hidden from the camera by an opaque crown.

    ``corners``: the 8 box corners of :meth:`Scene.boxes_3d` (4 at z = 0, then 4 on top);
    ``camera_m``: camera centre (ENU m); ``crowns``: :meth:`Scene.crowns` rows. A point is
    hidden when the ray from it to the camera crosses a crown's ellipse at the crown's
    height, and the crown is above the point.
    """
    return float(occluded_fractions(corners[None], camera_m, crowns)[0])


def occluded_fractions(corners: np.ndarray, camera_m: np.ndarray,
                       crowns: np.ndarray) -> np.ndarray:
    """:func:`occluded_fraction` of every box of ``corners`` ``(n, 8, 3)`` at once."""
    n = corners.shape[0]
    if crowns.shape[0] == 0 or n == 0:
        return np.zeros(n)
    # top corner, its neighbours along hb, ha
    a, b, d = corners[:, 4, None], corners[:, 5, None], corners[:, 7, None]
    flat = np.array([1.0, 1.0, 0.0])  # the grid spans the top face; heights come from _OCC_Z
    grid = a + _OCC_UV[:, :1] * ((d - a) * flat) + _OCC_UV[:, 1:] * ((b - a) * flat)  # (n, 9, 3)
    p = np.concatenate([grid * np.array([1.0, 1.0, zf]) for zf in _OCC_Z], axis=1)  # (n, 18, 3)
    cz = float(camera_m[2])
    hidden = np.zeros(p.shape[:2], bool)
    px, py, pz = p[..., 0], p[..., 1], p[..., 2]
    for cx, cy, z, ra, rb in crowns:
        above = (pz < z) & (z < cz)
        s = (z - pz) / np.maximum(cz - pz, 1e-9)  # ray parameter at the crown plane
        qx = px + s * (camera_m[0] - px)
        qy = py + s * (camera_m[1] - py)
        hidden |= above & (((qx - cx) / ra) ** 2 + ((qy - cy) / rb) ** 2 <= 1.0)
    return hidden.mean(axis=1)


def truth_boxes(items: list, bounds: np.ndarray, width: int, height: int,
                visible_fraction: float, camera_m: np.ndarray | None = None,
                crowns: np.ndarray | None = None,
                occluded_max: float = 1.0) -> tuple[TargetTruth, ...]:
    """Clipped image boxes of the items from ``bounds`` (per item ``(u_min, v_min, u_max,
    v_max, least depth)`` of what is drawn of it: ``_kernels.outline_bounds`` of
    :meth:`Scene.drawn_rows`); visible if in front of the camera, enough of the box is
    inside and, for intruders with ``crowns`` given, at most ``occluded_max`` of its 3D
    box's top (``items``' corners) is under a crown.

    All items in one occlusion test (per box, numpy's call overhead made this ~0.5 ms per
    truth sample)."""
    if not items:
        return ()
    ahead = bounds[:, 4] > 1e-3
    x0, y0, x1, y1 = bounds[:, 0], bounds[:, 1], bounds[:, 2], bounds[:, 3]
    area = np.maximum(x1 - x0, 1e-6) * np.maximum(y1 - y0, 1e-6)
    cx0, cy0 = np.minimum(np.maximum(x0, 0.0), width), np.minimum(np.maximum(y0, 0.0), height)
    cx1, cy1 = np.minimum(np.maximum(x1, 0.0), width), np.minimum(np.maximum(y1, 0.0), height)
    inside = np.maximum(cx1 - cx0, 0.0) * np.maximum(cy1 - cy0, 0.0)
    vis = ahead & (inside >= visible_fraction * area)
    if crowns is not None and camera_m is not None:
        test = vis & np.array([it[1] is not TargetKind.DISTRACTOR for it in items])
        if test.any():
            idx = np.flatnonzero(test)
            occ = occluded_fractions(np.stack([items[k][2] for k in idx]), camera_m, crowns)
            vis[idx] = occ <= occluded_max
    out = []
    for k, (tid, kind, _, pos, vel) in enumerate(items):
        box = ((float(cx0[k]), float(cy0[k]), float(cx1[k]), float(cy1[k])) if ahead[k]
               else (0.0, 0.0, 0.0, 0.0))
        out.append(TargetTruth(int(tid), kind, box, (float(pos[0]), float(pos[1]), 0.0),
                               (float(vel[0]), float(vel[1])), bool(vis[k])))
    return tuple(out)
