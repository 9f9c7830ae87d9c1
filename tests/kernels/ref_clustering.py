"""Plain-Python reference of ``payload.clustering._kernels`` (dicts, a deque, lists).

Same semantics as the compiled kernels, written for reading, not speed: a window of
``(t, x, y, uid)`` entries, clusters keyed by uid, and the same counter-based random draws.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

MASK = (1 << 64) - 1
M1 = 0x9E3779B97F4A7C15
M2 = 0xBF58476D1CE4E5B9
M3 = 0x94D049BB133111EB


def draw_index(seq: int, uid: int, k: int, n: int) -> int:
    z = (seq * M1 + uid * M2 + k + 1) & MASK
    z ^= z >> 30
    z = (z * M2) & MASK
    z ^= z >> 27
    z = (z * M3) & MASK
    z ^= z >> 31
    return z % n


@dataclass
class RefCluster:
    cx: float
    cy: float
    t_first: int
    t_last: int
    n: int = 0
    total: int = 0
    samples: list[tuple[int, int]] = field(default_factory=list)


class RefClusterer:
    def __init__(self, window: int, capacity: int, sample_size: int, radius: float, kappa: int,
                 alpha: float, span_us: int, timeout_us: int) -> None:
        self.window_n, self.capacity, self.m = window, capacity, sample_size
        self.radius, self.kappa, self.alpha = radius, kappa, alpha
        self.span_us, self.timeout_us = span_us, timeout_us
        self.window: deque[list[int]] = deque()
        self.clusters: dict[int, RefCluster] = {}
        self.seq = 0
        self.next_uid = 0
        self.counts = {"created": 0, "merged": 0, "expired_timeout": 0, "expired_empty": 0,
                       "capacity": 0, "assigned": 0}

    def _pop_oldest(self) -> None:
        _, _, _, uid = self.window.popleft()
        if uid >= 0:
            cl = self.clusters[uid]
            cl.n -= 1
            if cl.n == 0:
                del self.clusters[uid]
                self.counts["expired_empty"] += 1

    def advance(self, t_now: int) -> None:
        while self.window and t_now - self.window[0][0] > self.span_us:
            self._pop_oldest()
        for uid in list(self.clusters):
            if t_now - self.clusters[uid].t_last > self.timeout_us:
                for e in self.window:
                    if e[3] == uid:
                        e[3] = -1
                del self.clusters[uid]
                self.counts["expired_timeout"] += 1

    def _hit(self, uid: int, x: int, y: int) -> bool:
        cl = self.clusters[uid]
        if abs(x - cl.cx) + abs(y - cl.cy) <= self.radius:
            return True
        for k in range(self.kappa):
            sx, sy = cl.samples[draw_index(self.seq, uid, k, len(cl.samples))]
            if abs(x - sx) + abs(y - sy) <= self.radius:
                return True
        return False

    def add(self, t: int, x: int, y: int) -> int:
        """Cluster one event; return the uid it joined (-1 = no free slot)."""
        self.advance(t)
        if len(self.window) == self.window_n:
            self._pop_oldest()
        matches = sorted(uid for uid in self.clusters if self._hit(uid, x, y))
        self.seq += 1
        target = -1
        if not matches:
            if len(self.clusters) < self.capacity:
                target = self.next_uid
                self.next_uid += 1
                self.clusters[target] = RefCluster(float(x), float(y), t, t)
                self.counts["created"] += 1
            else:
                self.counts["capacity"] += 1
        else:
            target = matches[0]
            for uid in matches[1:]:
                if self.clusters[uid].n > self.clusters[target].n:
                    target = uid
            a = self.clusters[target]
            for uid in matches:
                if uid == target:
                    continue
                b = self.clusters.pop(uid)
                tot = a.n + b.n
                a.cx = (a.n * a.cx + b.n * b.cx) / tot
                a.cy = (a.n * a.cy + b.n * b.cy) / tot
                a.total += b.total
                a.t_first = min(a.t_first, b.t_first)
                a.t_last = max(a.t_last, b.t_last)
                a.samples = (a.samples + b.samples)[-self.m:]
                a.n = tot
                for e in self.window:
                    if e[3] == uid:
                        e[3] = target
                self.counts["merged"] += 1
        if target >= 0:
            cl = self.clusters[target]
            cl.n += 1
            cl.total += 1
            cl.t_last = t
            cl.cx = self.alpha * cl.cx + (1.0 - self.alpha) * x
            cl.cy = self.alpha * cl.cy + (1.0 - self.alpha) * y
            cl.samples = [*cl.samples, (x, y)][-self.m:]
            self.counts["assigned"] += 1
        self.window.append([t, x, y, target])
        return target

    def boxes(self) -> dict[int, tuple[int, int, int, int, float, float, float, float]]:
        """uid -> (min x, min y, max x, max y, mean x, mean y, std x, std y) over members in
        the window (population standard deviations)."""
        pts: dict[int, list[tuple[int, int]]] = {}
        for _, x, y, uid in self.window:
            if uid >= 0:
                pts.setdefault(uid, []).append((x, y))
        out = {}
        for uid, p in pts.items():
            xs = [q[0] for q in p]
            ys = [q[1] for q in p]
            mx, my = sum(xs) / len(xs), sum(ys) / len(ys)
            sx = (sum((v - mx) ** 2 for v in xs) / len(xs)) ** 0.5
            sy = (sum((v - my) ** 2 for v in ys) / len(ys)) ** 0.5
            out[uid] = (min(xs), min(ys), max(xs), max(ys), mx, my, sx, sy)
        return out
