"""Compiled per-event clustering (grvc_e_clustering style) on fixed-capacity state arrays.

State (allocated once by :class:`payload.clustering.EventClusterer`, mutated here):

- window ring of the last ``W`` events: ``ring_t``, ``ring_x``, ``ring_y``, ``ring_lab``
  (cluster slot or -1), ``ring_link[i] = (prev, next)`` chaining each cluster's entries in a
  doubly linked list (merges and expiries touch only that cluster's entries, not the whole
  window), and ``ring_meta = [oldest index, count, lower bound of min t_last over clusters]``;
- clusters by slot (capacity ``C``): ``cl_f[c] = (cx, cy)`` centre (px, integer pixel
  coordinates), ``cl_i[c]`` = the ``I_*`` columns (counts, times, uid, list ends, and the
  bounding box of every member it ever had: the centre and every sample lie inside it, so an
  event farther than the radius from that box cannot join, which skips most clusters in 4
  compares);
- per cluster the last ``M`` member positions ``samp[c, :, (x, y)]`` with
  ``samp_meta[c] = (len, head)``, the pool the kappa random members are drawn from;
- the active list ``act[:n_act]`` and free stack ``free[:n_free]`` (``pool_meta``);
- ``counters``: see the ``K_*`` indices.

Randomness is counter-based (a splitmix64 hash of event sequence number, cluster uid and
draw index), so results do not depend on the order clusters are visited in and a plain
Python reference reproduces them exactly.
"""

from __future__ import annotations

import numba
import numpy as np

from payload._numba import njit

# Helpers called per event are inlined into the caller at numba IR level: a call that is not
# inlined increfs and decrefs every array argument (atomic ops, ~20 cycles each), which was
# ~1/3 of the kernel's time (measured with perf: NRT_incref/decref at the top). Inlined,
# numba's refcount pruning removes them. Same code, same results; still callable from Python.
_inline = numba.njit(cache=True, nogil=True, inline="always")

# cl_i columns
I_N = 0  # member events currently in the window
I_TOTAL = 1  # events ever assigned
I_T_FIRST = 2
I_T_LAST = 3
I_UID = 4
I_ACT_POS = 5  # index in act[], -1 when the slot is free
I_HEAD = 6  # first ring entry of the cluster's member list (-1 = none)
I_TAIL = 7
I_BX0 = 8  # all-time member box, inclusive px
I_BY0 = 9
I_BX1 = 10
I_BY1 = 11
N_CL_I = 12

# counters
K_CREATED = 0
K_MERGED = 1  # clusters absorbed by another
K_EXPIRED_TIMEOUT = 2
K_EXPIRED_EMPTY = 3  # every member left the window
K_CAPACITY = 4  # events not clustered because all slots were in use
K_NEXT_UID = 5
K_SEQ = 6  # events seen (drives the counter-based random draws)
K_ASSIGNED = 7
N_COUNTERS = 8

_M1 = np.uint64(0x9E3779B97F4A7C15)
_M2 = np.uint64(0xBF58476D1CE4E5B9)
_M3 = np.uint64(0x94D049BB133111EB)
_S30 = np.uint64(30)
_S27 = np.uint64(27)
_S31 = np.uint64(31)


@_inline
def draw_index(seq: int, uid: int, k: int, n: int) -> int:
    """Deterministic pseudo-random integer in ``[0, n)`` from (seq, uid, k) (splitmix64)."""
    z = np.uint64(seq) * _M1 + np.uint64(uid) * _M2 + np.uint64(k) + np.uint64(1)
    z = z ^ (z >> _S30)
    z = z * _M2
    z = z ^ (z >> _S27)
    z = z * _M3
    z = z ^ (z >> _S31)
    return int(z % np.uint64(n))


@njit
def init_state(cl_i, samp_meta, act, free, pool_meta, ring_meta, counters):
    """Reset every slot to free and the window to empty."""
    cap = cl_i.shape[0]
    for c in range(cap):
        for j in range(N_CL_I):
            cl_i[c, j] = 0
        cl_i[c, I_ACT_POS] = -1
        samp_meta[c, 0] = 0
        samp_meta[c, 1] = 0
        act[c] = -1
        free[c] = cap - 1 - c
    pool_meta[0] = 0
    pool_meta[1] = cap
    ring_meta[0] = 0
    ring_meta[1] = 0
    ring_meta[2] = -(2**62)
    for k in range(counters.shape[0]):
        counters[k] = 0


@_inline
def _release(c, cl_i, act, free, pool_meta):
    pos = cl_i[c, I_ACT_POS]
    last = pool_meta[0] - 1
    moved = act[last]
    act[pos] = moved
    cl_i[moved, I_ACT_POS] = pos
    act[last] = -1
    pool_meta[0] = last
    cl_i[c, I_ACT_POS] = -1
    cl_i[c, I_N] = 0
    free[pool_meta[1]] = c
    pool_meta[1] += 1


@_inline
def _relabel(c, new, cl_i, ring_lab, ring_link):
    i = cl_i[c, I_HEAD]
    while i >= 0:
        ring_lab[i] = new
        i = ring_link[i, 1]


@_inline
def _append(c, e, cl_i, ring_link):
    tail = cl_i[c, I_TAIL]
    ring_link[e, 0] = tail
    ring_link[e, 1] = -1
    if tail >= 0:
        ring_link[tail, 1] = e
    else:
        cl_i[c, I_HEAD] = e
    cl_i[c, I_TAIL] = e


@_inline
def _unlink(c, e, cl_i, ring_link):
    prv = ring_link[e, 0]
    nxt = ring_link[e, 1]
    if prv >= 0:
        ring_link[prv, 1] = nxt
    else:
        cl_i[c, I_HEAD] = nxt
    if nxt >= 0:
        ring_link[nxt, 0] = prv
    else:
        cl_i[c, I_TAIL] = prv


@_inline
def _pop_oldest(ring_lab, ring_link, ring_meta, cl_i, act, free, pool_meta, counters):
    w = ring_lab.shape[0]
    i = ring_meta[0]
    lab = ring_lab[i]
    ring_meta[0] = i + 1 if i + 1 < w else 0
    ring_meta[1] -= 1
    if lab >= 0:
        _unlink(lab, i, cl_i, ring_link)
        cl_i[lab, I_N] -= 1
        if cl_i[lab, I_N] == 0:
            _release(lab, cl_i, act, free, pool_meta)
            counters[K_EXPIRED_EMPTY] += 1


@_inline
def advance_time(t_now_us, span_us, timeout_us, ring_t, ring_lab, ring_link, ring_meta, cl_i,
                 act, free, pool_meta, counters):
    """Age events out of the window and expire silent clusters as of ``t_now_us``.

    An event stays a member while ``t_now_us - t <= span_us``; a cluster expires when
    ``t_now_us - t_last > timeout_us`` or when its last member leaves the window.
    """
    while ring_meta[1] > 0 and t_now_us - ring_t[ring_meta[0]] > span_us:
        _pop_oldest(ring_lab, ring_link, ring_meta, cl_i, act, free, pool_meta, counters)
    # t_last only grows and new clusters start at "now", so the minimum seen at the last
    # sweep bounds today's minimum from below: no sweep is needed until it times out
    if t_now_us - ring_meta[2] <= timeout_us:
        return
    t_min = t_now_us
    j = 0
    while j < pool_meta[0]:
        c = act[j]
        if t_now_us - cl_i[c, I_T_LAST] > timeout_us:
            _relabel(c, -1, cl_i, ring_lab, ring_link)
            _release(c, cl_i, act, free, pool_meta)
            counters[K_EXPIRED_TIMEOUT] += 1
        else:
            t_min = min(t_min, cl_i[c, I_T_LAST])
            j += 1
    ring_meta[2] = t_min


@_inline
def _sample_push(c, x, y, samp, samp_meta):
    m = samp.shape[1]
    h = samp_meta[c, 1]
    samp[c, h, 0] = x
    samp[c, h, 1] = y
    samp_meta[c, 1] = h + 1 if h + 1 < m else 0
    if samp_meta[c, 0] < m:
        samp_meta[c, 0] += 1


@_inline
def _merge(a, b, cl_f, cl_i, samp, samp_meta, ring_lab, ring_link, act, free, pool_meta,
           counters):
    """Absorb cluster ``b`` into ``a`` (count-weighted centre, b's samples appended)."""
    na = cl_i[a, I_N]
    nb = cl_i[b, I_N]
    tot = na + nb
    cl_f[a, 0] = (na * cl_f[a, 0] + nb * cl_f[b, 0]) / tot
    cl_f[a, 1] = (na * cl_f[a, 1] + nb * cl_f[b, 1]) / tot
    cl_i[a, I_TOTAL] += cl_i[b, I_TOTAL]
    cl_i[a, I_T_FIRST] = min(cl_i[a, I_T_FIRST], cl_i[b, I_T_FIRST])
    cl_i[a, I_T_LAST] = max(cl_i[a, I_T_LAST], cl_i[b, I_T_LAST])
    cl_i[a, I_BX0] = min(cl_i[a, I_BX0], cl_i[b, I_BX0])
    cl_i[a, I_BY0] = min(cl_i[a, I_BY0], cl_i[b, I_BY0])
    cl_i[a, I_BX1] = max(cl_i[a, I_BX1], cl_i[b, I_BX1])
    cl_i[a, I_BY1] = max(cl_i[a, I_BY1], cl_i[b, I_BY1])
    m = samp.shape[1]
    lb = samp_meta[b, 0]
    start = samp_meta[b, 1] - lb
    for k in range(lb):
        s = (start + k) % m
        _sample_push(a, samp[b, s, 0], samp[b, s, 1], samp, samp_meta)
    # splice b's member list after a's (a has the larger or equal count: union by size)
    _relabel(b, a, cl_i, ring_lab, ring_link)
    hb = cl_i[b, I_HEAD]
    if hb >= 0:
        ta = cl_i[a, I_TAIL]
        if ta >= 0:
            ring_link[ta, 1] = hb
            ring_link[hb, 0] = ta
        else:
            cl_i[a, I_HEAD] = hb
        cl_i[a, I_TAIL] = cl_i[b, I_TAIL]
    _release(b, cl_i, act, free, pool_meta)
    cl_i[a, I_N] = tot
    counters[K_MERGED] += 1


@njit
def cluster_events(t, x, y, radius_px, kappa, alpha, span_us, timeout_us,
                   ring_t, ring_x, ring_y, ring_lab, ring_link, ring_meta,
                   cl_f, cl_i, samp, samp_meta, act, free, pool_meta, counters,
                   scratch, out_uid):
    """Assign each event (time-sorted ``t`` µs, ``x``/``y`` px) to a cluster.

    ``out_uid[i]`` receives the uid of the cluster event ``i`` joined, or -1 when every slot
    was in use (counted in ``counters[K_CAPACITY]``).
    """
    w = ring_t.shape[0]
    m = samp.shape[1]
    for i in range(t.shape[0]):
        ti = t[i]
        xi = x[i]
        yi = y[i]
        seq = counters[K_SEQ]
        counters[K_SEQ] = seq + 1
        # The hot path calls no helper that takes arrays (see the note at ``_inline``): the
        # tests that make advance_time / _release act are done here, their bodies when rare.
        if ((ring_meta[1] > 0 and ti - ring_t[ring_meta[0]] > span_us)
                or ti - ring_meta[2] > timeout_us):
            advance_time(ti, span_us, timeout_us, ring_t, ring_lab, ring_link, ring_meta, cl_i,
                         act, free, pool_meta, counters)
        if ring_meta[1] == w:  # _pop_oldest, written out
            e = ring_meta[0]
            lab = ring_lab[e]
            ring_meta[0] = e + 1 if e + 1 < w else 0
            ring_meta[1] -= 1
            if lab >= 0:
                prv = ring_link[e, 0]
                nxt = ring_link[e, 1]
                if prv >= 0:
                    ring_link[prv, 1] = nxt
                else:
                    cl_i[lab, I_HEAD] = nxt
                if nxt >= 0:
                    ring_link[nxt, 0] = prv
                else:
                    cl_i[lab, I_TAIL] = prv
                cl_i[lab, I_N] -= 1
                if cl_i[lab, I_N] == 0:
                    _release(lab, cl_i, act, free, pool_meta)
                    counters[K_EXPIRED_EMPTY] += 1
        n_match = 0
        for j in range(pool_meta[0]):
            c = act[j]
            bd = (max(cl_i[c, I_BX0] - xi, 0, xi - cl_i[c, I_BX1])
                  + max(cl_i[c, I_BY0] - yi, 0, yi - cl_i[c, I_BY1]))
            if bd > radius_px:
                continue
            d = abs(xi - cl_f[c, 0]) + abs(yi - cl_f[c, 1])
            hit = d <= radius_px
            if not hit:
                ln = samp_meta[c, 0]
                start = samp_meta[c, 1] - ln
                uid = cl_i[c, I_UID]
                for k in range(kappa):
                    s = (start + draw_index(seq, uid, k, ln)) % m
                    if abs(xi - samp[c, s, 0]) + abs(yi - samp[c, s, 1]) <= radius_px:
                        hit = True
                        break
            if hit:
                scratch[n_match] = c
                n_match += 1
        target = -1
        if n_match == 0:
            if pool_meta[1] > 0:
                pool_meta[1] -= 1
                target = free[pool_meta[1]]
                pos = pool_meta[0]
                act[pos] = target
                pool_meta[0] = pos + 1
                cl_i[target, I_ACT_POS] = pos
                cl_i[target, I_N] = 0
                cl_i[target, I_TOTAL] = 0
                cl_i[target, I_T_FIRST] = ti
                cl_i[target, I_T_LAST] = ti
                cl_i[target, I_UID] = counters[K_NEXT_UID]
                counters[K_NEXT_UID] += 1
                cl_f[target, 0] = xi
                cl_f[target, 1] = yi
                cl_i[target, I_HEAD] = -1
                cl_i[target, I_TAIL] = -1
                cl_i[target, I_BX0] = xi
                cl_i[target, I_BY0] = yi
                cl_i[target, I_BX1] = xi
                cl_i[target, I_BY1] = yi
                samp_meta[target, 0] = 0
                samp_meta[target, 1] = 0
                counters[K_CREATED] += 1
            else:
                counters[K_CAPACITY] += 1
        else:
            # sort matches by uid so that merges happen in one defined order
            for a in range(1, n_match):
                v = scratch[a]
                b = a - 1
                while b >= 0 and cl_i[scratch[b], I_UID] > cl_i[v, I_UID]:
                    scratch[b + 1] = scratch[b]
                    b -= 1
                scratch[b + 1] = v
            target = scratch[0]
            for a in range(1, n_match):
                if cl_i[scratch[a], I_N] > cl_i[target, I_N]:
                    target = scratch[a]
            for a in range(n_match):
                c = scratch[a]
                if c != target:
                    _merge(target, c, cl_f, cl_i, samp, samp_meta, ring_lab, ring_link, act,
                           free, pool_meta, counters)
        if target >= 0:
            cl_i[target, I_N] += 1
            cl_i[target, I_TOTAL] += 1
            cl_i[target, I_T_LAST] = ti
            cl_f[target, 0] = alpha * cl_f[target, 0] + (1.0 - alpha) * xi
            cl_f[target, 1] = alpha * cl_f[target, 1] + (1.0 - alpha) * yi
            h = samp_meta[target, 1]  # _sample_push, written out
            samp[target, h, 0] = xi
            samp[target, h, 1] = yi
            samp_meta[target, 1] = h + 1 if h + 1 < m else 0
            if samp_meta[target, 0] < m:
                samp_meta[target, 0] += 1
            cl_i[target, I_BX0] = min(cl_i[target, I_BX0], xi)
            cl_i[target, I_BY0] = min(cl_i[target, I_BY0], yi)
            cl_i[target, I_BX1] = max(cl_i[target, I_BX1], xi)
            cl_i[target, I_BY1] = max(cl_i[target, I_BY1], yi)
            counters[K_ASSIGNED] += 1
            out_uid[i] = cl_i[target, I_UID]
        else:
            out_uid[i] = -1
        head = ring_meta[0] + ring_meta[1]
        if head >= w:
            head -= w
        ring_t[head] = ti
        ring_x[head] = xi
        ring_y[head] = yi
        ring_lab[head] = target
        if target >= 0:  # _append, written out
            tail = cl_i[target, I_TAIL]
            ring_link[head, 0] = tail
            ring_link[head, 1] = -1
            if tail >= 0:
                ring_link[tail, 1] = head
            else:
                cl_i[target, I_HEAD] = head
            cl_i[target, I_TAIL] = head
        ring_meta[1] += 1


@njit
def cluster_summaries(ring_t, ring_x, ring_y, ring_lab, ring_meta, box, sums):
    """Per slot: member box ``box[c] = (min x, min y, max x, max y)`` and ``sums[c] = (Σx, Σy,
    Σ(t - t0), Σx², Σy²)``, t0 the oldest event in the window (float64 stays exact on the
    offsets and on the squares of pixel coordinates).

    Slots without members keep ``min > max``.
    """
    cap = box.shape[0]
    for c in range(cap):
        box[c, 0] = 2**30
        box[c, 1] = 2**30
        box[c, 2] = -1
        box[c, 3] = -1
        sums[c, 0] = 0.0
        sums[c, 1] = 0.0
        sums[c, 2] = 0.0
        sums[c, 3] = 0.0
        sums[c, 4] = 0.0
    w = ring_x.shape[0]
    i = ring_meta[0]
    t0 = ring_t[i]
    for _ in range(ring_meta[1]):
        c = ring_lab[i]
        if c >= 0:
            xi = ring_x[i]
            yi = ring_y[i]
            box[c, 0] = min(box[c, 0], xi)
            box[c, 1] = min(box[c, 1], yi)
            box[c, 2] = max(box[c, 2], xi)
            box[c, 3] = max(box[c, 3], yi)
            sums[c, 0] += xi
            sums[c, 1] += yi
            sums[c, 2] += ring_t[i] - t0
            sums[c, 3] += float(xi) * xi
            sums[c, 4] += float(yi) * yi
        i += 1
        if i == w:
            i = 0
