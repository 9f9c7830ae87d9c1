"""Plain-Python twins of the APM, corner and corner-track kernels (one event at a time)."""

from __future__ import annotations

import math

import numpy as np


def apm_filter(t, x, y, cell_map, origin_us, map_sum, stationary, decay_hi, decay_lo, cell_px,
               radius_cells, inv_tau_per_us, horizon_us, omega, gain_per_cell, floor_count,
               stationary_gain):
    """Unpadded map, clamped windows; ``exp(d / tau)`` as ``hi[d >> 12] * lo[d & 4095]``."""
    rows, cols = cell_map.shape
    keep = []
    for ti, xi, yi in zip(t.tolist(), x.tolist(), y.tolist(), strict=True):
        if ti - origin_us[0] > horizon_us:
            f = math.exp(-(ti - origin_us[0]) * inv_tau_per_us)
            cell_map *= f
            map_sum[0] *= f
            origin_us[0] = ti
        d = ti - origin_us[0]
        w = (decay_hi[d >> 12] * decay_lo[d & 4095] if d >= 0
             else math.exp(d * inv_tau_per_us))
        cx, cy = xi // cell_px, yi // cell_px
        c0, c1 = max(cx - radius_cells, 0), min(cx + radius_cells, cols - 1)
        r0, r1 = max(cy - radius_cells, 0), min(cy + radius_cells, rows - 1)
        for r in range(r0, r1 + 1):
            for c in range(c0, c1 + 1):
                cell_map[r, c] += w
        map_sum[0] += w * ((c1 - c0 + 1) * (r1 - r0 + 1))
        d = max(gain_per_cell * map_sum[0] + floor_count * w,
                stationary_gain * stationary[cy, cx] * w)
        keep.append(cell_map[cy, cx] * (1.0 - omega) > omega * d)
    return np.array(keep, dtype=bool)


def _vals(sae, p, x, y, circle):
    return [int(sae[p, y + dy, x + dx]) for dx, dy in circle.tolist()]


def fast_arc(sae, p, x, y, circle, lo, hi):
    """eFAST by definition: some contiguous arc of lo..hi elements, bounded by older (or
    equal) neighbours, with every element outside the arc older than the arc's minimum."""
    v = _vals(sae, p, x, y, circle)
    n = len(v)
    for i in range(n):
        for size in range(lo, hi + 1):
            arc = [v[(i + j) % n] for j in range(size)]
            rest = [v[(i + j) % n] for j in range(size, n)]
            if v[i] < v[(i - 1) % n] or arc[-1] < v[(i + size) % n]:
                continue
            if all(r < min(arc) for r in rest):
                return True
    return False


def efast(t, x, y, p, sae, circle3, circle4):
    _, h, w = sae.shape
    out = []
    for ti, xi, yi, pi in zip(t.tolist(), x.tolist(), y.tolist(), p.tolist(), strict=True):
        pi = 1 if pi else 0
        if not (0 <= xi < w and 0 <= yi < h):  # off the sensor: no corner, SAE untouched
            out.append(False)
            continue
        sae[pi, yi, xi] = ti
        inside = 4 <= xi < w - 4 and 4 <= yi < h - 4
        out.append(inside and fast_arc(sae, pi, xi, yi, circle3, 3, 6)
                   and fast_arc(sae, pi, xi, yi, circle4, 4, 8))
    return np.array(out, dtype=bool)


def arc_star_arc(sae, p, x, y, circle, lo, hi, majority):
    """Transcription of arc_star_detector.cc's circle exploration."""
    v = _vals(sae, p, x, y, circle)
    n = len(v)
    newest = max(range(n), key=lambda i: (v[i], -i))
    new_min = v[newest]
    left, right = (newest - 1) % n, (newest + 1) % n
    left_min, right_min = v[left], v[right]
    size = lo
    for it in range(1, n):
        if v[right] > v[left]:
            if it < lo or v[right] >= new_min:
                if it >= lo:
                    size = it + 1
                new_min = min(new_min, right_min)
            right = (right + 1) % n
            right_min = min(right_min, v[right])
        else:
            if it < lo or v[left] >= new_min:
                if it >= lo:
                    size = it + 1
                new_min = min(new_min, left_min)
            left = (left - 1) % n
            left_min = min(left_min, v[left])
    return size <= hi or (majority and n - hi <= size <= n - lo)


def arc_star(t, x, y, p, sae, latest, circle3, circle4, refractory_us, majority):
    _, h, w = sae.shape
    out = []
    for ti, xi, yi, pi in zip(t.tolist(), x.tolist(), y.tolist(), p.tolist(), strict=True):
        pi = 1 if pi else 0
        if not (0 <= xi < w and 0 <= yi < h):
            out.append(False)
            continue
        last = int(latest[pi, yi, xi])
        passed = ti > last + refractory_us or latest[1 - pi, yi, xi] > last
        latest[pi, yi, xi] = ti
        c = False
        if passed:
            sae[pi, yi, xi] = ti
            c = (4 <= xi < w - 4 and 4 <= yi < h - 4
                 and arc_star_arc(sae, pi, xi, yi, circle3, 3, 6, majority)
                 and arc_star_arc(sae, pi, xi, yi, circle4, 4, 8, majority))
        out.append(c)
    return np.array(out, dtype=bool)


class RefCornerTracker:
    """grvc_ef_tracker with lists and a deque, as the C++ does it (Euclidean search)."""

    def __init__(self, width, height, n_buf, min_nb, radius_px, split):
        self.w, self.h, self.n_buf, self.min_nb, self.r = width, height, n_buf, min_nb, radius_px
        self.split = split
        self.sae = {s: {} for s in (0, 1)}
        self.buf = {0: [], 1: []}
        self.tracks = {0: [], 1: []}  # dicts in creation order
        self.next_id = 1

    def feed(self, t, x, y, p):
        kept = []
        for ti, xi, yi, pi in zip(t.tolist(), x.tolist(), y.tolist(), p.tolist(), strict=True):
            s = (1 if pi else 0) if self.split else 0
            if not (0 <= xi < self.w and 0 <= yi < self.h):  # off the sensor: ignored
                kept.append(False)
                continue
            self.sae[s][(xi, yi)] = ti
            buf = self.buf[s]
            buf.append(ti)
            if len(buf) > self.n_buf:
                buf.pop(0)
            oldest = buf[0]
            if not (1 <= xi <= self.w - 2 and 1 <= yi <= self.h - 2):
                kept.append(False)
                continue
            newer = -1 + sum(self.sae[s].get((xi + dx, yi + dy), -(2**62)) > oldest
                             for dx in (-1, 0, 1) for dy in (-1, 0, 1))
            if newer <= self.min_nb:
                kept.append(False)
                continue
            kept.append(True)
            tr = self.tracks[s]
            near = [k for k in tr if (k["x"] - xi) ** 2 + (k["y"] - yi) ** 2 <= self.r**2]
            if near:
                best = min(near, key=lambda k: k["id"])
                best.update(x=xi, y=yi, t=ti, n=best["n"] + 1)
                tr[:] = [k for k in tr if k is best or k not in near]
            else:
                tr.append({"id": self.next_id, "x": xi, "y": yi, "t": ti, "n": 1})
                self.next_id += 1
            tr[:] = [k for k in tr if k["t"] > oldest]
        return np.array(kept, dtype=bool)

    def snapshot(self):
        rows = [(k["id"], k["x"], k["y"], k["t"], k["n"], s)
                for s in (0, 1) for k in self.tracks[s]]
        return sorted(rows)
