"""Compiled corner tracker (grvc_ef_tracker ``tracker.cpp``), one state slot per polarity.

State arrays, all indexed by slot ``s`` first (s = polarity, or 0 when polarities share):

- ``csae`` int64 (S, H, W): time of the last corner at each pixel.
- ``fifo`` int64 (S, N): ring of the last N corner times; ``fifo_pos`` int64 (S, 2) holds
  (next write index, fill count). Its oldest time is the "recent" limit.
- tracks, capacity M = N + 1 per slot (at most N tracks survive a cleanup, see below):
  ``tid`` int64, ``tx``/``ty`` int32, ``tt`` int64 (time of last update), ``tn`` int32
  (updates), ``alive`` bool, all (S, M); ``next_id`` int64[1] shared by the slots.

Per corner: the SAE and the FIFO take it; it is kept only if more than ``min_neighbours``
other pixels of its 3x3 patch had a corner newer than the oldest buffered one. A kept corner
replaces the oldest (smallest id: the reference's list order is creation order) track within
``radius_px`` (Euclidean; the reference switches to a box above 100 tracks, we do not) and
deletes the other tracks there, else it starts a track. Then every track whose last update
is not newer than the oldest buffered corner is deleted: a live track was updated by one of
the N buffered corners, so at most N tracks are alive after the cleanup.
"""

from __future__ import annotations

import numpy as np

from payload._numba import njit


@njit
def track_corners(t: np.ndarray, x: np.ndarray, y: np.ndarray, p: np.ndarray,
                  split_polarity: bool, csae: np.ndarray, fifo: np.ndarray,
                  fifo_pos: np.ndarray, tid: np.ndarray, tx: np.ndarray, ty: np.ndarray,
                  tt: np.ndarray, tn: np.ndarray, alive: np.ndarray, next_id: np.ndarray,
                  min_neighbours: int, radius_px: int, kept: np.ndarray) -> int:
    """Feed corner events in time order; writes ``kept`` per event, returns the number kept."""
    _, height, width = csae.shape
    n_buf = fifo.shape[1]
    cap = tid.shape[1]
    r2 = radius_px * radius_px
    n_kept = 0
    # per call, not per event: no slot at or above hi[s] holds a live track (a new track
    # takes the lowest free slot, so hi[s] grows by one at most), and near holds the slots
    # within range of the current corner
    hi = np.zeros(csae.shape[0], np.int64)
    for s in range(csae.shape[0]):
        for k in range(cap):
            if alive[s, k]:
                hi[s] = k + 1
    near = np.empty(cap, np.int64)
    for i in range(t.shape[0]):
        s = (1 if p[i] else 0) if split_polarity else 0
        ti, xi, yi = t[i], x[i], y[i]
        kept[i] = False
        # a corner off the sensor would be written outside the SAE: it is ignored (neither
        # in the SAE nor in the FIFO); the corner detectors never emit one
        if not (0 <= xi < width and 0 <= yi < height):
            continue
        csae[s, yi, xi] = ti
        w = fifo_pos[s, 0]
        fifo[s, w] = ti
        fifo_pos[s, 0] = (w + 1) % n_buf
        if fifo_pos[s, 1] < n_buf:
            fifo_pos[s, 1] += 1
        oldest = fifo[s, fifo_pos[s, 0]] if fifo_pos[s, 1] == n_buf else fifo[s, 0]
        if xi < 1 or xi > width - 2 or yi < 1 or yi > height - 2:
            continue
        newer = -1  # the corner itself is newer than the oldest (unless it is the oldest)
        for yy in range(yi - 1, yi + 2):
            for xx in range(xi - 1, xi + 2):
                if csae[s, yy, xx] > oldest:
                    newer += 1
        if newer <= min_neighbours:
            continue
        kept[i] = True
        n_kept += 1
        # One pass over the used slots (below hi[s]) instead of the reference's three (find
        # the oldest track in range, delete the others in range, delete the stale ones): a
        # track out of range is only subject to the stale test, whose outcome this corner
        # does not change; the ones in range are collected and settled after the pass.
        best = -1
        free = -1
        n_near = 0
        for k in range(hi[s]):
            if not alive[s, k]:
                if free < 0:
                    free = k  # lowest free slot, before this corner's deletions
                continue
            dx = tx[s, k] - xi
            dy = ty[s, k] - yi
            if dx * dx + dy * dy <= r2:
                near[n_near] = k
                n_near += 1
                if best < 0 or tid[s, k] < tid[s, best]:
                    best = k
            elif tt[s, k] <= oldest:
                alive[s, k] = False
        if best >= 0:
            for j in range(n_near):
                if near[j] != best:
                    alive[s, near[j]] = False
            tn[s, best] += 1
        else:
            best = free if free >= 0 else hi[s]
            if best >= hi[s]:
                hi[s] = best + 1
            tid[s, best] = next_id[0]
            next_id[0] += 1
            tn[s, best] = 1
            alive[s, best] = True
        tx[s, best] = xi
        ty[s, best] = yi
        tt[s, best] = ti
        if ti <= oldest:  # all buffered corners at this very time: the reference deletes it
            alive[s, best] = False
    return n_kept


@njit
def expire_and_snapshot(tid: np.ndarray, tx: np.ndarray, ty: np.ndarray, tt: np.ndarray,
                        tn: np.ndarray, alive: np.ndarray, split_polarity: bool,
                        min_t_us: int, out: np.ndarray) -> tuple[int, int]:
    """End-of-package step: expire live tracks last updated before ``min_t_us`` (µs), then
    write the live ones into ``out`` (``TRACK_DTYPE``, capacity >= S * M) sorted by id.

    One compiled call instead of ~15 small numpy operations per package. Returns
    ``(n_live, n_expired)``; ``out[:n_live]`` is the track list.
    """
    n_slots, cap = tid.shape
    n_expired = 0
    n = 0
    ids = np.empty(n_slots * cap, np.int64)
    where = np.empty(n_slots * cap, np.int64)  # s * cap + k of each live track
    for s in range(n_slots):
        for k in range(cap):
            if not alive[s, k]:
                continue
            if tt[s, k] < min_t_us:
                alive[s, k] = False
                n_expired += 1
                continue
            ids[n] = tid[s, k]
            where[n] = s * cap + k
            n += 1
    order = np.argsort(ids[:n])  # ids are unique: any sort gives the one order
    for j in range(n):
        w = where[order[j]]
        s = w // cap
        k = w - s * cap
        out[j].id = tid[s, k]
        out[j].x = tx[s, k]
        out[j].y = ty[s, k]
        out[j].t_last_us = tt[s, k]
        out[j].n_updates = tn[s, k]
        out[j].polarity = s if split_polarity else 0
    return n, n_expired
