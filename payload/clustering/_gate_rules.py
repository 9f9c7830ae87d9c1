"""Two reporting rules of the detection gate (``payload.clustering.gate``), per object:

- **polarity**: an illumination edge (a light pool's rim, a moving shadow) changes each
  place's brightness one way, so it fires one polarity; a solid object has a leading and a
  trailing edge inside its box and fires both. ``PolarityCount`` keeps an object's ON / OFF
  events, exponentially decayed, and says when they are significantly one-sided.
- **light edge**: the same physics seen locally. Per map cell, the ON / OFF counts of the
  APM-kept events are decayed over tens of ms (``LightEdgeMap``); a cell whose window of
  cells is nearly all one polarity lies on a moving light edge. An object most of whose
  events lie in such cells is a light edge, whatever its size (``PolarityCount`` keeps its
  decayed (edge, other) event counts). It runs on the package's cells, not per event.
- **lockstep**: the clusterer splits a car into front and rear parts, and at night its
  headlight pool ahead of it is a second moving group. Parts of one rigid body move with one
  velocity, close together: ``merge_lockstep`` reports them as one object.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from payload.clustering.ground import lsq_velocity
from payload.detection import Detection, pooled_spread


@dataclass
class PolarityCount:
    """ON / OFF events of an object, decayed with time constant ``window_us``."""

    window_us: int
    on: float = 0.0
    off: float = 0.0
    t_us: int = 0

    def add(self, on: float, off: float, t_us: int) -> None:
        if self.on or self.off:
            f = math.exp(-max(0, t_us - self.t_us) / self.window_us)
            self.on *= f
            self.off *= f
        self.on += on
        self.off += off
        self.t_us = max(self.t_us, t_us)

    def share_on(self, min_events: float) -> float:
        """The first count's share of both (0 below ``min_events`` decayed events). As
        (edge, other) counts: the share of an object's events on a light edge."""
        n = self.on + self.off
        return self.on / n if n >= min_events and n > 0.0 else 0.0

    def one_sided(self, max_imbalance: float, min_z: float) -> bool:
        """``|ON - OFF| > max_imbalance * n`` and ``> min_z * sqrt(n)`` (Poisson sigmas)."""
        n = self.on + self.off
        if n <= 0.0:
            return False
        d = abs(self.on - self.off)
        return d > max_imbalance * n and d > min_z * math.sqrt(n)


@dataclass
class CentroidPath:
    """An object's centroids over the last ``window_us``, for its image velocity."""

    window_us: int
    points: deque[tuple[int, float, float]] = field(default_factory=deque)

    def add(self, t_us: int, x_px: float, y_px: float, now_us: int) -> None:
        self.points.append((t_us, x_px, y_px))
        while self.points and self.points[0][0] < now_us - self.window_us:
            self.points.popleft()

    def velocity_px_s(self) -> tuple[float, float] | None:
        """Least-squares px/s (``lsq_velocity``)."""
        return lsq_velocity(self.points)


def in_lockstep(va: tuple[float, float] | None, vb: tuple[float, float] | None,
                box_a: tuple[float, ...], box_b: tuple[float, ...], min_speed: float,
                max_dv: float, max_gap_px: float) -> bool:
    """Both move at ``min_speed`` or more (the velocities' units), their velocities differ
    by at most ``max_dv`` of the faster one, and their boxes are at most ``max_gap_px``
    apart."""
    if va is None or vb is None:
        return False
    sa, sb = math.hypot(*va), math.hypot(*vb)
    if min(sa, sb) < min_speed:
        return False
    if math.hypot(va[0] - vb[0], va[1] - vb[1]) > max_dv * max(sa, sb):
        return False
    gap = max(box_b[0] - box_a[2], box_a[0] - box_b[2], box_b[1] - box_a[3],
              box_a[1] - box_b[3], 0.0)
    return gap <= max_gap_px


def merge_lockstep(reports: list[Detection], velocities: Sequence[tuple[float, float] | None],
                   min_speed: float, max_dv: float, max_gap_px: float,
                   max_size_px: float) -> tuple[list[Detection], int]:
    """Reports of objects in lockstep (transitively) become one: the union box under the
    smallest (oldest) id, events summed, event-weighted centroid; when the union would be
    larger than ``max_size_px`` (> 0), the member with the most events stands for the
    group. Returns the reports and how many were merged away."""
    n = len(reports)
    parent = list(range(n))

    def root(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    for i in range(n):
        for j in range(i + 1, n):
            if in_lockstep(velocities[i], velocities[j], reports[i].box_px,
                           reports[j].box_px, min_speed, max_dv, max_gap_px):
                parent[root(j)] = root(i)
    groups: dict[int, list[Detection]] = {}
    for i in range(n):
        groups.setdefault(root(i), []).append(reports[i])
    if len(groups) == n:
        return reports, 0
    out: list[Detection] = []
    for ds in groups.values():
        out.append(ds[0] if len(ds) == 1 else _union(ds, max_size_px))
    return out, n - len(out)


def _union(ds: list[Detection], max_size_px: float) -> Detection:
    oid = min(d.cluster_id for d in ds)
    big = max(ds, key=lambda d: d.n_events)
    x0, y0 = min(d.box_px[0] for d in ds), min(d.box_px[1] for d in ds)
    x1, y1 = max(d.box_px[2] for d in ds), max(d.box_px[3] for d in ds)
    if max_size_px > 0 and max(x1 - x0, y1 - y0) > max_size_px:
        return Detection(big.t_us, big.box_px, big.centroid_px, big.n_events,
                         big.n_corner_tracks, big.score, oid, big.centroid_t_us, big.spread_px)
    tot = sum(d.n_events for d in ds)
    if tot:
        cx = sum(d.centroid_px[0] * d.n_events for d in ds) / tot
        cy = sum(d.centroid_px[1] * d.n_events for d in ds) / tot
        ct = round(sum(d.centroid_time_us * d.n_events for d in ds) / tot)
    else:  # held (predicted) reports carry no events
        cx = sum(d.centroid_px[0] for d in ds) / len(ds)
        cy = sum(d.centroid_px[1] for d in ds) / len(ds)
        ct = big.centroid_time_us
    return Detection(max(d.t_us for d in ds), (x0, y0, x1, y1), (cx, cy), tot,
                     sum(d.n_corner_tracks for d in ds), max(d.score for d in ds), oid, ct,
                     pooled_spread(ds))


class LightEdgeMap:
    """Per-cell ON / OFF counts of the APM-kept events, decayed package by package.

    A cell is on a light edge when its window of ``(2 radius + 1)^2`` cells holds at least
    ``min_events`` decayed events, more than ``(1 + max_imbalance) / 2`` of them of one
    polarity. ``update`` adds a package; ``edge_counts(box)`` gives (this package's events in
    the box's edge cells, all of this package's events in the box's cells). Whole cells: an
    event in a cell the box only touches counts too.
    """

    def __init__(self, width_px: int, height_px: int, cell_px: int, radius_cells: int,
                 decay_us: int, max_imbalance: float, min_events: float) -> None:
        self.cell_px = cell_px
        self.rows = -(-height_px // cell_px)
        self.cols = -(-width_px // cell_px)
        self.radius = radius_cells
        self.decay_us = decay_us
        self.max_imbalance = max_imbalance
        self.min_events = min_events
        self._on = np.zeros((self.rows, self.cols))
        self._off = np.zeros((self.rows, self.cols))
        self._count = np.zeros((self.rows, self.cols))
        self._t_us: int | None = None

    def update(self, x_px: np.ndarray, y_px: np.ndarray, p: np.ndarray, t_end_us: int) -> None:
        if self._t_us is not None:
            f = math.exp(-max(0, t_end_us - self._t_us) / self.decay_us)
            self._on *= f
            self._off *= f
        self._t_us = t_end_us
        idx = (y_px.astype(np.int64) // self.cell_px) * self.cols + x_px // self.cell_px
        size = self.rows * self.cols
        on = np.bincount(idx, weights=(p != 0).astype(np.float64), minlength=size)
        tot = np.bincount(idx, minlength=size).astype(np.float64)
        self._on += on.reshape(self.rows, self.cols)
        self._off += (tot - on).reshape(self.rows, self.cols)
        self._count = tot.reshape(self.rows, self.cols)

    def _edges_in(self, ra: int, rb: int, ca: int, cb: int) -> np.ndarray:
        """Bool ``(rb - ra, cb - ca)``: which cells of that range are on a light edge. The
        window sums come from a local integral image over the range +- radius, so the cost
        is the box's area, not the sensor's (1280x720: 57 600 cells)."""
        r = self.radius
        r0, r1 = max(ra - r, 0), min(rb + r, self.rows)
        c0, c1 = max(ca - r, 0), min(cb + r, self.cols)
        sums = []
        for grid in (self._on, self._off):
            ii = np.zeros((r1 - r0 + 1, c1 - c0 + 1))
            ii[1:, 1:] = grid[r0:r1, c0:c1].cumsum(0).cumsum(1)
            # window of cell (i, j): rows i - r .. i + r, cols j - r .. j + r, clipped
            ya = np.clip(np.arange(ra, rb) - r, r0, r1) - r0
            yb = np.clip(np.arange(ra, rb) + r + 1, r0, r1) - r0
            xa = np.clip(np.arange(ca, cb) - r, c0, c1) - c0
            xb = np.clip(np.arange(ca, cb) + r + 1, c0, c1) - c0
            sums.append(ii[yb][:, xb] - ii[ya][:, xb] - ii[yb][:, xa] + ii[ya][:, xa])
        on, off = sums
        n = on + off
        return (n >= self.min_events) & (np.abs(on - off) > self.max_imbalance * n)

    def edge_cells(self) -> np.ndarray:
        """Bool ``(rows, cols)``: the cells on a light edge after the last ``update``."""
        return self._edges_in(0, self.rows, 0, self.cols)

    def edge_counts(self, box_px: tuple[float, float, float, float]) -> tuple[int, int]:
        """(this package's events in the box's light-edge cells, in all its cells)."""
        x0, y0, x1, y1 = box_px
        c = self.cell_px
        ca, cb = max(int(x0) // c, 0), min(math.ceil(x1) // c + 1, self.cols)
        ra, rb = max(int(y0) // c, 0), min(math.ceil(y1) // c + 1, self.rows)
        if ca >= cb or ra >= rb:
            return 0, 0
        cnt = self._count[ra:rb, ca:cb]
        return int((cnt * self._edges_in(ra, rb, ca, cb)).sum()), int(cnt.sum())
