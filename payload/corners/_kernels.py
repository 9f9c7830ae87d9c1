"""Compiled eFAST and Arc* corner tests on a surface of active events (SAE) per polarity.

Both follow their reference implementations (uzh-rpg/rpg_corner_events ``fast_detector.cpp``
for eFAST, Mueggler et al. BMVC 2017; ialzugaray/arc_star_ros ``arc_star_detector.cc`` for
Arc*, Alzugaray & Chli RA-L 2018) check for check, on int64 µs timestamps. ``sae`` is int64
(2, height, width) indexed ``[p, y, x]``; circles are (n, 2) int32 ``(dx, dy)`` in order.
"""

from __future__ import annotations

import numpy as np

from payload._numba import njit

BORDER_PX = 4  # the radius-4 circle must fit inside the sensor


@njit
def _fast_arc(sae: np.ndarray, p: int, x: int, y: int, circle: np.ndarray,
              min_arc: int, max_arc: int) -> bool:
    """eFAST: some contiguous arc of min_arc..max_arc elements all newer than every other."""
    n = circle.shape[0]
    for i in range(n):
        for size in range(min_arc, max_arc + 1):
            ip = (i - 1 + n) % n
            if sae[p, y + circle[i, 1], x + circle[i, 0]] < sae[p, y + circle[ip, 1], x + circle[ip, 0]]:
                continue
            ie = (i + size - 1) % n
            inx = (i + size) % n
            if sae[p, y + circle[ie, 1], x + circle[ie, 0]] < sae[p, y + circle[inx, 1], x + circle[inx, 0]]:
                continue
            min_t = sae[p, y + circle[i, 1], x + circle[i, 0]]
            for j in range(1, size):
                k = (i + j) % n
                tj = sae[p, y + circle[k, 1], x + circle[k, 0]]
                if tj < min_t:
                    min_t = tj
            ok = True
            for j in range(size, n):
                k = (i + j) % n
                if sae[p, y + circle[k, 1], x + circle[k, 0]] >= min_t:
                    ok = False
                    break
            if ok:
                return True
    return False


@njit
def efast(t: np.ndarray, x: np.ndarray, y: np.ndarray, p: np.ndarray, sae: np.ndarray,
          circle3: np.ndarray, circle4: np.ndarray, is_corner: np.ndarray) -> int:
    """Update the SAE with each event and test it; writes ``is_corner``, returns the count."""
    _, height, width = sae.shape
    n_corner = 0
    for i in range(t.shape[0]):
        xi, yi, pi = x[i], y[i], p[i]
        sae[pi, yi, xi] = t[i]
        c = False
        if BORDER_PX <= xi < width - BORDER_PX and BORDER_PX <= yi < height - BORDER_PX:
            c = _fast_arc(sae, pi, xi, yi, circle3, 3, 6) and _fast_arc(
                sae, pi, xi, yi, circle4, 4, 8)
        is_corner[i] = c
        n_corner += c
    return n_corner


@njit
def _arc_star(sae: np.ndarray, p: int, x: int, y: int, circle: np.ndarray,
              min_arc: int, max_arc: int, majority: bool) -> bool:
    """Arc*: grow the newest arc greedily from the newest element towards the newer side."""
    n = circle.shape[0]
    new_min = sae[p, y + circle[0, 1], x + circle[0, 0]]
    right = 0
    for i in range(1, n):
        ti = sae[p, y + circle[i, 1], x + circle[i, 0]]
        if ti > new_min:
            new_min = ti
            right = i
    left = (right - 1 + n) % n
    right = (right + 1) % n
    left_v = sae[p, y + circle[left, 1], x + circle[left, 0]]
    right_v = sae[p, y + circle[right, 1], x + circle[right, 0]]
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
            right_v = sae[p, y + circle[right, 1], x + circle[right, 0]]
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
            left_v = sae[p, y + circle[left, 1], x + circle[left, 0]]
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
    """
    _, height, width = sae.shape
    n_corner = 0
    for i in range(t.shape[0]):
        xi, yi, pi = x[i], y[i], p[i]
        ti = t[i]
        last = sae_latest[pi, yi, xi]
        passed = ti > last + refractory_us or sae_latest[1 - pi, yi, xi] > last
        sae_latest[pi, yi, xi] = ti
        c = False
        if passed:
            sae[pi, yi, xi] = ti
            if BORDER_PX <= xi < width - BORDER_PX and BORDER_PX <= yi < height - BORDER_PX:
                c = _arc_star(sae, pi, xi, yi, circle3, 3, 6, majority) and _arc_star(
                    sae, pi, xi, yi, circle4, 4, 8, majority)
        is_corner[i] = c
        n_corner += c
    return n_corner
