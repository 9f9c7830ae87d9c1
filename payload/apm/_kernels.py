"""Compiled per-event kernel of the attention priority map (see ``payload.apm`` for the model).

State handed in by the wrapper and mutated here:

- ``cell_map`` float64 (rows, cols): windowed event count of each cell in *scaled* units,
  i.e. multiplied by ``exp((t_ref - t_origin) / tau)``. Storing scaled values lets each event
  add one weight instead of decaying the whole map; the map is rescaled (O(cells)) only when
  the scale would exceed ``exp(horizon / tau)``.
- ``origin_us`` int64[1]: the time at which scaled and true values coincide.
- ``map_sum`` float64[1]: sum of ``cell_map`` (scaled), i.e. the scene-wide total.
- ``stationary`` float64 (rows, cols): slow time average of each cell's true windowed count,
  updated once per package by :func:`update_stationary` (what the cell "usually" holds).
"""

from __future__ import annotations

import math

import numpy as np

from payload._numba import njit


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
               keep: np.ndarray, cell_px: int, radius_cells: int, inv_tau_per_us: float,
               horizon_us: int, omega: float, gain_per_cell: float, floor_count: float,
               stationary_gain: float) -> int:
    """Raise each event's window, then keep it if its cell's normalised value exceeds omega.

    Normalised value: ``W / (W + D)``, ``D = gain_per_cell * sum(W) + floor_count +
    stationary_gain * stationary[cell]``, with ``W`` the decayed window count of the event's
    cell; the test is done without division as ``W * (1 - omega) > omega * D``. Writes
    ``keep[i]``; returns the number kept.
    """
    rows, cols = cell_map.shape
    n_kept = 0
    t_prev = np.int64(-(2**62))
    w = 0.0
    # Scalars live in locals: LLVM cannot prove the state arrays do not alias cell_map, so
    # reading them through memory would reload them after every add.
    origin = origin_us[0]
    total = map_sum[0]
    one_minus_omega = 1.0 - omega
    for i in range(t.shape[0]):
        ti = t[i]
        if ti != t_prev:  # at 12 Mev/s a dozen events share each µs: one exp per µs
            if ti - origin > horizon_us:
                map_sum[0] = total
                rescale_map(cell_map, origin_us, map_sum, ti, inv_tau_per_us)
                origin = origin_us[0]
                total = map_sum[0]
            w = math.exp((ti - origin) * inv_tau_per_us)
            t_prev = ti
        cx = x[i] // cell_px
        cy = y[i] // cell_px
        c0 = max(cx - radius_cells, 0)
        c1 = min(cx + radius_cells, cols - 1)
        r0 = max(cy - radius_cells, 0)
        r1 = min(cy + radius_cells, rows - 1)
        for r in range(r0, r1 + 1):
            for c in range(c0, c1 + 1):
                cell_map[r, c] += w
        total += w * ((c1 - c0 + 1) * (r1 - r0 + 1))
        # D in scaled units: the scene term is already scaled, the per-cell terms are not.
        expected = gain_per_cell * total + (floor_count + stationary_gain * stationary[cy, cx]) * w
        k = cell_map[cy, cx] * one_minus_omega > omega * expected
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
