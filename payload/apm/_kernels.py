"""Compiled per-event kernel of the attention priority map (see ``payload.apm`` for the model).

State handed in by the wrapper and mutated here:

- ``cell_map`` float64 (rows + 2R, cols + 2R), R = ``radius_cells`` (a border that is never
  read, see :func:`apm_filter`): windowed event count of each cell in *scaled* units,
  i.e. multiplied by ``exp((t_ref - t_origin) / tau)``. Storing scaled values lets each event
  add one weight instead of decaying the whole map; the map is rescaled (O(cells)) only when
  the scale would exceed ``exp(horizon / tau)``.
- ``origin_us`` int64[1]: the time at which scaled and true values coincide.
- ``map_sum`` float64[1]: sum of ``cell_map`` (scaled), i.e. the scene-wide total.
- ``stationary`` float64 (rows, cols): slow time average of each cell's true windowed count,
  updated once per package by :func:`update_stationary` (what the cell "usually" holds).
- ``decay_hi``, ``decay_lo`` float64: :func:`decay_tables`, so that an event's weight
  ``exp(d / tau)``, ``d = t - origin``, is ``decay_hi[d >> 12] * decay_lo[d & 4095]``: two
  loads and a multiply instead of a libm ``exp`` (~10 ns), within 2 ulp of ``exp``.
"""

from __future__ import annotations

import math

import numpy as np

from payload._numba import njit

DECAY_LO_BITS = 12
_LO_MASK = (1 << DECAY_LO_BITS) - 1


def decay_tables(inv_tau_per_us: float, horizon_us: int) -> tuple[np.ndarray, np.ndarray]:
    """``(hi, lo)`` with ``hi[k] = exp((k << 12) / tau)`` for every ``k`` up to the horizon
    and ``lo[j] = exp(j / tau)`` for ``j < 4096`` (float64; at most 8k entries each)."""
    hi = np.exp((np.arange((horizon_us >> DECAY_LO_BITS) + 2, dtype=np.int64)
                 << DECAY_LO_BITS) * inv_tau_per_us)
    lo = np.exp(np.arange(1 << DECAY_LO_BITS, dtype=np.int64) * inv_tau_per_us)
    return hi, lo


@njit
def rescale_map(cell_map: np.ndarray, origin_us: np.ndarray, map_sum: np.ndarray,
                now_us: int, inv_tau_per_us: float) -> None:
    """Move the scale origin to ``now_us`` (true values unchanged, scaled ones shrink)."""
    f = math.exp(-(now_us - origin_us[0]) * inv_tau_per_us)
    rows, cols = cell_map.shape
    for r in range(rows):
        for c in range(cols):
            cell_map[r, c] *= f
    map_sum[0] *= f
    origin_us[0] = now_us


@njit
def apm_filter(t: np.ndarray, x: np.ndarray, y: np.ndarray, cell_map: np.ndarray,
               origin_us: np.ndarray, map_sum: np.ndarray, stationary: np.ndarray,
               keep: np.ndarray, decay_hi: np.ndarray, decay_lo: np.ndarray, cell_px: int,
               radius_cells: int, inv_tau_per_us: float, horizon_us: int, omega: float,
               gain_per_cell: float, floor_count: float, stationary_gain: float) -> int:
    """Raise each event's window, then keep it if its cell's normalised value exceeds omega.

    ``cell_map`` is C-contiguous and *padded*: ``(rows + 2R, cols + 2R)`` for R =
    ``radius_cells``, real cell ``(r, c)`` at ``[r + R, c + R]`` (``stationary`` is the
    unpadded ``(rows, cols)``). The border takes the raises that fall off the sensor, so the
    window adds need no clamping; it is never read and ``map_sum`` counts real cells only.

    Normalised value: ``W / (W + D)``, ``D = max(gain_per_cell * sum(W) + floor_count,
    stationary_gain * stationary[cell])``, with ``W`` the decayed window count of the event's
    cell; the test is done without division as ``W * (1 - omega) > omega * D``. Writes
    ``keep[i]``; returns the number kept.
    """
    pad = radius_cells
    rows = cell_map.shape[0] - 2 * pad
    cols = cell_map.shape[1] - 2 * pad
    stride = cell_map.shape[1]
    flat = cell_map.ravel()  # a view: contiguous
    n_kept = 0
    # Per column / row, once per call: cell index and how many real cells its window
    # covers. A runtime-divisor floor division costs ~30 cycles, twice per event.
    xmax = 0
    ymax = 0
    for i in range(x.shape[0]):
        xmax = max(xmax, x[i])
        ymax = max(ymax, y[i])
    lut_x = np.empty((xmax + 1, 2), np.int64)
    for v in range(xmax + 1):
        cx = v // cell_px
        lut_x[v, 0] = cx
        lut_x[v, 1] = min(cx + pad, cols - 1) - max(cx - pad, 0) + 1
    lut_y = np.empty((ymax + 1, 2), np.int64)
    for v in range(ymax + 1):
        cy = v // cell_px
        lut_y[v, 0] = cy
        lut_y[v, 1] = min(cy + pad, rows - 1) - max(cy - pad, 0) + 1
    # Scalars live in locals: LLVM cannot prove the state arrays do not alias cell_map, so
    # reading them through memory would reload them after every add.
    origin = origin_us[0]
    total = map_sum[0]
    one_minus_omega = 1.0 - omega
    for i in range(t.shape[0]):
        ti = t[i]
        if ti - origin > horizon_us:
            map_sum[0] = total
            rescale_map(cell_map, origin_us, map_sum, ti, inv_tau_per_us)
            origin = origin_us[0]
            total = map_sum[0]
        d = ti - origin
        if d >= 0:
            w = decay_hi[d >> DECAY_LO_BITS] * decay_lo[d & _LO_MASK]
        else:  # an event older than the origin (out-of-order input): off the tables
            w = math.exp(d * inv_tau_per_us)
        xi = x[i]
        yi = y[i]
        cx = lut_x[xi, 0]
        cy = lut_y[yi, 0]
        b = (cy + pad) * stride + cx + pad  # flat index of the event's own cell
        if pad == 1:  # the default window, unrolled: 2x faster than the loop nest
            flat[b - stride - 1] += w
            flat[b - stride] += w
            flat[b - stride + 1] += w
            flat[b - 1] += w
            flat[b] += w
            flat[b + 1] += w
            flat[b + stride - 1] += w
            flat[b + stride] += w
            flat[b + stride + 1] += w
        else:
            for dr in range(-pad, pad + 1):
                o = b + dr * stride
                for dc in range(-pad, pad + 1):
                    flat[o + dc] += w
        total += w * (lut_x[xi, 1] * lut_y[yi, 1])
        # D in scaled units: the scene term is already scaled, the per-cell terms are not.
        # The bar is the larger of two estimates of what this cell holds without a target:
        # the scene-wide level (+ floor) and the cell's own slow average. Summing them would
        # count uniform noise twice (the slow average of a noise cell is the scene level).
        expected = max(gain_per_cell * total + floor_count * w,
                       stationary_gain * stationary[cy, cx] * w)
        k = flat[b] * one_minus_omega > omega * expected
        keep[i] = k
        n_kept += k
    map_sum[0] = total
    return n_kept


@njit
def update_stationary(cell_map: np.ndarray, origin_us: np.ndarray, stationary: np.ndarray,
                      now_us: int, inv_tau_per_us: float, alpha: float) -> None:
    """``stationary <- (1 - alpha) * stationary + alpha * W(now)`` per cell (true units)."""
    f = math.exp(-(now_us - origin_us[0]) * inv_tau_per_us)
    rows, cols = cell_map.shape
    for r in range(rows):
        for c in range(cols):
            stationary[r, c] += alpha * (cell_map[r, c] * f - stationary[r, c])
