"""Compiled eFAST and Arc* corner tests on a surface of active events (SAE) per polarity.

Both follow their reference implementations (uzh-rpg/rpg_corner_events ``fast_detector.cpp``
for eFAST, Mueggler et al. BMVC 2017; ialzugaray/arc_star_ros ``arc_star_detector.cc`` for
Arc*, Alzugaray & Chli RA-L 2018) check for check, on int64 µs timestamps. ``sae`` is int64
(2, height, width) indexed ``[p, y, x]``; circles are (n, 2) int32 ``(dx, dy)`` in order.
"""

from __future__ import annotations

import numba
import numpy as np

from payload._numba import njit

BORDER_PX = 4  # the radius-4 circle must fit inside the sensor

# Helpers called per event are inlined into the caller at numba IR level: a call that is not
# inlined increfs and decrefs every array argument (atomic ops), as in the clustering kernel.
_inline = numba.njit(cache=True, nogil=True, inline="always")


@njit
def _offsets(circle: np.ndarray, width: int) -> np.ndarray:
    """Flat offsets ``dy * width + dx`` of a circle's elements in one SAE plane."""
    off = np.empty(circle.shape[0], np.int64)
    for k in range(circle.shape[0]):
        off[k] = circle[k, 1] * width + circle[k, 0]
    return off


@_inline
def _gather(flat: np.ndarray, base: int, off: np.ndarray, v: np.ndarray) -> None:
    for k in range(off.shape[0]):
        v[k] = flat[base + off[k]]


@_inline
def _fast_arc(v: np.ndarray, min_arc: int, max_arc: int) -> bool:
    """eFAST on the circle's values ``v``: some contiguous arc of min_arc..max_arc elements
    all strictly newer than every element outside it (what the reference's arc loop tests;
    its boundary checks follow from that).

    Such an arc of size s is the set of the s newest elements, so it holds the newest one,
    and growing an arc from there towards the newer neighbour reaches it: at each step the
    neighbour inside the set is newer than the one outside. So one greedy growth decides
    every size: size s passes iff exactly s elements are at least the grown arc's minimum.
    That count never falls as the arc grows, so once it exceeds max_arc no size can pass.
    About 30x cheaper than trying every start and size.
    """
    n = v.shape[0]
    m = 0
    for k in range(1, n):
        if v[k] > v[m]:
            m = k
    lo_i = m  # the arc is lo_i .. hi_i clockwise (indices mod n)
    hi_i = m
    arc_min = v[m]
    count = -1  # elements >= arc_min, recounted only when arc_min falls
    for size in range(2, max_arc + 1):
        left = v[(lo_i - 1 + n) % n]
        right = v[(hi_i + 1) % n]
        if right >= left:
            hi_i = (hi_i + 1) % n
            added = right
        else:
            lo_i = (lo_i - 1 + n) % n
            added = left
        if added < arc_min:
            arc_min = added
            count = -1
        if size >= min_arc:
            if count < 0:
                count = 0
                for k in range(n):
                    count += v[k] >= arc_min
            if count == size:
                return True
            if count > max_arc:
                return False
    return False


@njit
def efast(t: np.ndarray, x: np.ndarray, y: np.ndarray, p: np.ndarray, sae: np.ndarray,
          circle3: np.ndarray, circle4: np.ndarray, is_corner: np.ndarray) -> int:
    """Update the SAE with each event and test it; writes ``is_corner``, returns the count.

    ``sae`` must be C-contiguous: circle elements are read at flat offsets.
    """
    _, height, width = sae.shape
    flat = sae.ravel()
    plane = height * width
    off3 = _offsets(circle3, width)
    off4 = _offsets(circle4, width)
    v3 = np.empty(off3.shape[0], np.int64)
    v4 = np.empty(off4.shape[0], np.int64)
    n_corner = 0
    for i in range(t.shape[0]):
        xi, yi = x[i], y[i]
        pi = 1 if p[i] else 0
        # an event off the sensor (the APM and noise filter drop them, but both can be off)
        # would be written outside the SAE: it is no corner and leaves the surface alone
        if not (0 <= xi < width and 0 <= yi < height):
            is_corner[i] = False
            continue
        base = pi * plane + yi * width + xi
        flat[base] = t[i]
        c = False
        if BORDER_PX <= xi < width - BORDER_PX and BORDER_PX <= yi < height - BORDER_PX:
            _gather(flat, base, off3, v3)
            if _fast_arc(v3, 3, 6):
                _gather(flat, base, off4, v4)
                c = _fast_arc(v4, 4, 8)
        is_corner[i] = c
        n_corner += c
    return n_corner


@_inline
def _arc_star(v: np.ndarray, min_arc: int, max_arc: int, majority: bool) -> bool:
    """Arc* on the circle's values ``v``: grow the newest arc greedily from the newest
    element towards the newer side (arc_star_detector.cc, check for check)."""
    n = v.shape[0]
    new_min = v[0]
    right = 0
    for i in range(1, n):
        if v[i] > new_min:
            new_min = v[i]
            right = i
    left = (right - 1 + n) % n
    right = (right + 1) % n
    left_v = v[left]
    right_v = v[right]
    left_min = left_v
    right_min = right_v
    size = min_arc
    for it in range(1, n):
        if right_v > left_v:
            if it >= min_arc:
                if right_v >= new_min:
                    size = it + 1
                    if right_min < new_min:
                        new_min = right_min
            elif right_min < new_min:
                new_min = right_min
            right = (right + 1) % n
            right_v = v[right]
            if right_v < right_min:
                right_min = right_v
        else:
            if it >= min_arc:
                if left_v >= new_min:
                    size = it + 1
                    if left_min < new_min:
                        new_min = left_min
            elif left_min < new_min:
                new_min = left_min
            left = (left - 1 + n) % n
            left_v = v[left]
            if left_v < left_min:
                left_min = left_v
    if size <= max_arc:
        return True
    return majority and n - max_arc <= size <= n - min_arc


@njit
def arc_star(t: np.ndarray, x: np.ndarray, y: np.ndarray, p: np.ndarray, sae: np.ndarray,
             sae_latest: np.ndarray, circle3: np.ndarray, circle4: np.ndarray,
             refractory_us: int, majority: bool, is_corner: np.ndarray) -> int:
    """Refractory-filtered SAE update plus the Arc* test; writes ``is_corner``, returns count.

    An event updates the SAE only if its pixel's last same-polarity event is older than
    ``refractory_us`` or the opposite polarity fired since (a new edge); filtered events are
    never corners. ``sae_latest`` keeps the last event time of every pixel and polarity.
    Both surfaces must be C-contiguous (flat offsets).
    """
    _, height, width = sae.shape
    flat = sae.ravel()
    latest = sae_latest.ravel()
    plane = height * width
    off3 = _offsets(circle3, width)
    off4 = _offsets(circle4, width)
    v3 = np.empty(off3.shape[0], np.int64)
    v4 = np.empty(off4.shape[0], np.int64)
    n_corner = 0
    for i in range(t.shape[0]):
        xi, yi = x[i], y[i]
        pi = 1 if p[i] else 0
        if not (0 <= xi < width and 0 <= yi < height):  # off the sensor: see efast
            is_corner[i] = False
            continue
        ti = t[i]
        pix = yi * width + xi
        base = pi * plane + pix
        last = latest[base]
        passed = ti > last + refractory_us or latest[(1 - pi) * plane + pix] > last
        latest[base] = ti
        c = False
        if passed:
            flat[base] = ti
            if BORDER_PX <= xi < width - BORDER_PX and BORDER_PX <= yi < height - BORDER_PX:
                _gather(flat, base, off3, v3)
                if _arc_star(v3, 3, 6, majority):
                    _gather(flat, base, off4, v4)
                    c = _arc_star(v4, 4, 8, majority)
        is_corner[i] = c
        n_corner += c
    return n_corner
