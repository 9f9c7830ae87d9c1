"""Compiled per-event kernel of the attention priority map (see ``payload.apm`` for the model).

State handed in by the wrapper and mutated here:

- ``cell_map`` float64 (rows + 2R, cols + 2R), R = ``radius_cells``: the decayed event count
  of each cell *on its own*, in *scaled* units, i.e. multiplied by
  ``exp((t_ref - t_origin) / tau)``. An event raises only its own cell; a cell's windowed
  count W (the sum over the (2R+1)^2 cells around it, which is what the paper's window
  raise gives) is read as that box sum: one store and 9 independent loads per event instead
  of 9 read-modify-write adds, whose store-to-load chains cost ~6 ns per event on sparse
  streams. The border of R cells is never written and reads as zero. Storing scaled values
  lets each event add one weight instead of decaying the whole map; the map is rescaled
  (O(cells)) only when the scale would exceed ``exp(horizon / tau)``.
- ``istate[I_ORIGIN]`` (int64): the time at which scaled and true values coincide.
- ``fstate[F_SUM]`` (float64): sum of the *windowed* map W over the real cells (scaled),
  i.e. the scene-wide total the normalisation uses. The other slots of ``istate`` /
  ``fstate`` hold the kernel's parameters (one array each: fewer arguments to dispatch).
- ``stationary`` float64 (rows, cols): slow time average of each cell's true windowed count,
  updated by :func:`update_stationary` at most every ``stationary_update_us`` of stream time
  (what the cell "usually" holds).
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


def window_lut(width_px: int, height_px: int, cell_px: int, radius_cells: int) -> np.ndarray:
    """Per pixel column ``x`` (row ``x``) and pixel row ``y`` (row ``width_px + y``): the flat
    offset of its cell in the padded map, its offset in the unpadded ``(rows, cols)`` map,
    and how many real cells its window covers along that axis (uint64, ``(w + h, 3)``).
    Built once per sensor: a runtime-divisor floor division costs ~30 cycles, twice per
    event, and the kernel then adds one x and one y offset per map."""
    rows = -(-height_px // cell_px)
    cols = -(-width_px // cell_px)
    stride = cols + 2 * radius_cells
    lut = np.empty((width_px + height_px, 3), dtype=np.uint64)
    for lo, size, n_cells, step, flat_step in ((0, width_px, cols, 1, 1),
                                               (width_px, height_px, rows, stride, cols)):
        c = np.arange(size, dtype=np.int64) // cell_px
        lut[lo:lo + size, 0] = (c + radius_cells) * step
        lut[lo:lo + size, 1] = c * flat_step
        lut[lo:lo + size, 2] = (np.minimum(c + radius_cells, n_cells - 1)
                                - np.maximum(c - radius_cells, 0) + 1)
    return lut


# Slots of the kernel's int64 / float64 state and parameter arrays (one array each instead
# of 11 arguments: numba's dispatch costs ~50 ns per argument and package).
I_ORIGIN, I_HORIZON, I_RADIUS, I_WIDTH, I_HEIGHT, I_LAST_T = range(6)
F_SUM, F_INV_TAU, F_OMEGA, F_GAIN, F_FLOOR, F_STAT_GAIN = range(6)


@njit
def apm_filter(events: np.ndarray, out_events: np.ndarray, keep: np.ndarray,
               cell_map: np.ndarray, stationary: np.ndarray, lut: np.ndarray,
               decay_hi: np.ndarray, decay_lo: np.ndarray, istate: np.ndarray,
               fstate: np.ndarray) -> tuple[int, int]:
    """Raise each event's cell, then keep it if its cell's normalised value exceeds omega.

    ``events``: C-contiguous ``EVENT_DTYPE`` array, read as its 16-byte rows (flat int64:
    ``t``, then ``x | y << 16 | p << 32``, little-endian; a view taken here, which costs
    less than numpy's view per package). ``cell_map`` is C-contiguous and *padded*: ``(rows + 2R, cols +
    2R)`` for R = radius, real cell ``(r, c)`` at ``[r + R, c + R]`` (``stationary`` is the
    unpadded, C-contiguous ``(rows, cols)``). The border stays zero, so the window's box sum
    needs no clamping; the sum ``fstate[F_SUM]`` counts the windowed values of real cells only
    (each event adds its weight times the number of real cells its window covers).
    ``lut``: :func:`window_lut` of the sensor; an event off the sensor raises nothing and is
    not kept. ``istate`` = ``[origin_us, horizon_us, radius, width, height, last_t_us]``
    (the origin and the last event's time are updated), ``fstate`` = ``[sum, 1/tau (1/us), omega, gain_per_cell, floor_count,
    stationary_gain]`` (the sum is updated); :data:`I_ORIGIN` ... name the slots.

    Normalised value: ``W / (W + D)``, ``D = max(gain_per_cell * sum(W) + floor_count,
    stationary_gain * stationary[cell])``, with ``W`` the decayed window count of the event's
    cell; the test is done without division as ``W * (1 - omega) > omega * D``. Writes
    ``keep[i]`` unless ``keep`` is empty; when ``out_events`` is not empty (C-contiguous,
    room for every event), copies each kept event's row to its next row, so the wrapper
    needs no separate compaction pass. Returns ``(kept, off_sensor)``.

    Every index is unsigned: numba guards a signed index that could be negative with a
    compare and a select, which on this loop's 14 indexed accesses cost a third of its time.
    """
    words = events.view(np.int64)
    out_words = out_events.view(np.int64)
    n = events.shape[0]
    flat = cell_map.ravel()  # views: both are contiguous
    sflat = stationary.ravel()
    write_keep = keep.shape[0] > 0
    compact = out_words.shape[0] > 0
    stride = np.uint64(cell_map.shape[1])
    pad = istate[I_RADIUS]
    upad = np.uint64(pad)
    side = 2 * pad + 1
    width = istate[I_WIDTH]
    height = istate[I_HEIGHT]
    horizon_us = istate[I_HORIZON]
    inv_tau_per_us = fstate[F_INV_TAU]
    omega = fstate[F_OMEGA]
    gain_per_cell = fstate[F_GAIN]
    floor_count = fstate[F_FLOOR]
    stationary_gain = fstate[F_STAT_GAIN]
    one = np.uint64(1)
    two = np.uint64(2)
    lo_bits = np.uint64(DECAY_LO_BITS)
    lo_mask = np.uint64(_LO_MASK)
    n_kept = np.uint64(0)
    n_off = 0
    # Scalars live in locals: LLVM cannot prove the state arrays do not alias cell_map, so
    # reading them through memory would reload them after every add.
    origin = istate[I_ORIGIN]
    total = fstate[F_SUM]
    one_minus_omega = 1.0 - omega
    for i in range(n):
        ui = np.uint64(i) * two
        ti = words[ui]
        w1 = words[ui + one]
        xi = (w1 << 48) >> 48  # the int16 x and y, sign-extended
        yi = (w1 << 32) >> 48
        if xi < 0 or xi >= width or yi < 0 or yi >= height:
            if write_keep:
                keep[i] = False
            n_off += 1
            continue
        if ti - origin > horizon_us:
            # move the scale origin to ti (every 16 tau): true values unchanged, scaled
            # ones shrink
            f = math.exp(-(ti - origin) * inv_tau_per_us)
            for j in range(flat.shape[0]):
                flat[j] *= f
            total *= f
            origin = ti
        d = ti - origin
        if d >= 0:
            ud = np.uint64(d)
            w = decay_hi[ud >> lo_bits] * decay_lo[ud & lo_mask]
        else:  # an event older than the origin (out-of-order input): off the tables
            w = math.exp(d * inv_tau_per_us)
        ux = np.uint64(xi)
        uy = np.uint64(yi + width)
        b = lut[uy, 0] + lut[ux, 0]  # flat index of the event's own cell
        # The window is read before the own cell is raised, so the loads do not wait for
        # that store; the event's own weight is then added to the sum.
        own = flat[b]
        if pad == 1:  # the default window, unrolled
            a = b - stride
            c = b + stride
            win = ((flat[a - one] + flat[a] + flat[a + one])
                   + (flat[b - one] + own + flat[b + one])
                   + (flat[c - one] + flat[c] + flat[c + one])) + w
        else:
            win = w
            o = b - upad * stride - upad
            for _ in range(side):
                for dc in range(side):
                    win += flat[o + np.uint64(dc)]
                o += stride
        flat[b] = own + w
        total += w * np.float64(lut[ux, 2] * lut[uy, 2])
        # D in scaled units: the scene term is already scaled, the per-cell terms are not.
        # The bar is the larger of two estimates of what this cell holds without a target:
        # the scene-wide level (+ floor) and the cell's own slow average. Summing them would
        # count uniform noise twice (the slow average of a noise cell is the scene level).
        expected = max(gain_per_cell * total + floor_count * w,
                       stationary_gain * sflat[lut[uy, 1] + lut[ux, 1]] * w)
        k = win * one_minus_omega > omega * expected
        if write_keep:
            keep[i] = k
        if compact:  # branch-free: every row is written, only a kept one is not overwritten
            o = n_kept * two
            out_words[o] = ti
            out_words[o + one] = w1
        n_kept += np.uint64(k)
    istate[I_ORIGIN] = origin
    if n:
        istate[I_LAST_T] = words[np.uint64(2 * n - 2)]
    fstate[F_SUM] = total
    return int(n_kept), n_off


@njit
def window_sums(cell_map: np.ndarray, radius_cells: int, row_sums: np.ndarray,
                out: np.ndarray) -> None:
    """``out[r, c]`` = sum of the padded own-cell ``cell_map`` over the (2R+1)^2 cells around
    real cell ``(r, c)``: the windowed (scaled) count W of every cell. Separable, so that
    LLVM vectorises both passes: ``row_sums`` (rows + 2R, cols) takes the sums along each
    row, then ``out`` their sums down each column."""
    rows, cols = out.shape
    side = 2 * radius_cells + 1
    if radius_cells == 1:  # the default window, unrolled (the generic loops do not vectorise)
        for r in range(rows + 2):
            src = cell_map[r]
            dst = row_sums[r]
            for c in range(cols):
                dst[c] = src[c] + src[c + 1] + src[c + 2]
        for r in range(rows):
            a, b, d = row_sums[r], row_sums[r + 1], row_sums[r + 2]
            o = out[r]
            for c in range(cols):
                o[c] = a[c] + b[c] + d[c]
        return
    for r in range(rows + side - 1):
        for c in range(cols):
            acc = 0.0
            for dc in range(side):
                acc += cell_map[r, c + dc]
            row_sums[r, c] = acc
    for r in range(rows):
        for c in range(cols):
            acc = 0.0
            for dr in range(side):
                acc += row_sums[r + dr, c]
            out[r, c] = acc


@njit
def update_stationary(windowed: np.ndarray, origin_us: np.ndarray, stationary: np.ndarray,
                      now_us: int, inv_tau_per_us: float, alpha: float, bar_s: np.ndarray,
                      scene_count: float, gain: float, keep_ratio: float,
                      salient_fraction: float) -> int:
    """``stationary <- (1 - a) * stationary + a * W(now)`` per cell (true units);
    ``windowed`` is W in scaled units (:func:`window_sums`). ``a = alpha``, except for a
    cell whose W is above the bar the filter applies, ``keep_ratio * max(scene_count,
    gain * bar_s)`` (``bar_s``: the slow average the filter reads), which learns at
    ``alpha * salient_fraction`` (selective update: what the filter keeps is learnt slowly,
    so an intruder that dwells is not absorbed into the background). The first sample
    (``alpha >= 1``) sets every cell. Returns the cells that learnt slowly."""
    f = math.exp(-(now_us - origin_us[0]) * inv_tau_per_us)
    rows, cols = stationary.shape
    slow = alpha * salient_fraction
    selective = salient_fraction < 1.0 and alpha < 1.0
    n = 0
    for r in range(rows):
        for c in range(cols):
            w = windowed[r, c] * f
            a = alpha
            if selective and w > keep_ratio * max(scene_count, gain * bar_s[r, c]):
                a = slow
                n += 1
            stationary[r, c] += a * (w - stationary[r, c])
    return n


# -- the slow average per ground cell (``payload.apm.ground``) ----------------------------
NO_CELL = -(2**62)  # tag of a ground slot that holds no cell yet


@njit
def gather_ground(slot: np.ndarray, key: np.ndarray, s_ground: np.ndarray, tag: np.ndarray,
                  fallback: np.ndarray, out: np.ndarray) -> int:
    """``out[k]`` = the larger of the slow average of the ground cell ``key[k]`` that image
    cell ``k`` (flat index) sees, held in slot ``slot[k]`` of the toroidal grid (flat), and
    ``fallback[k]`` (the image cell's own average): two estimates of what the place usually
    fires, the stricter one wins (as the bar takes the larger of its scene and stationary
    terms), so a young ground average or a poor pose never lets through what the image cell
    has learnt. ``fallback[k]`` alone when the ground cell has not been seen (its slot holds
    another cell or none) or the image cell sees no ground (``slot = -1``). Returns how many
    image cells saw a known ground cell."""
    n = 0
    for k in range(out.shape[0]):
        j = slot[k]
        if j >= 0 and tag[j] == key[k]:
            out[k] = max(s_ground[j], fallback[k])
            n += 1
        else:
            out[k] = fallback[k]
    return n


@njit
def update_ground(slot: np.ndarray, key: np.ndarray, windowed: np.ndarray, scale: float,
                  prior: np.ndarray, now_us: int, tau_us: int, min_tau_us: int,
                  s_ground: np.ndarray, tag: np.ndarray, t_first: np.ndarray,
                  t_last: np.ndarray, bar_s: np.ndarray, scene_count: float, gain: float,
                  keep_ratio: float, salient_fraction: float) -> int:
    """One sample of every seen ground cell's slow average: ``S += alpha (W - S)``,
    ``alpha = 1 - exp(-span / clip(age, min_tau, tau))`` with ``span`` the time since the
    cell's last sample and ``age`` since its first. A new cell starts from ``prior`` (the
    image cell's own average, true units), not from its first W: under ego-motion cells keep
    entering the view, and one that enters with an intruder in it would otherwise learn the
    intruder at once. ``windowed`` is W per image cell (flat) in scaled units (true = W *
    ``scale``); ``slot``/``key`` as :func:`gather_ground`. A slot that holds another cell is taken over (the camera has moved
    a whole grid away). Two image cells on one ground cell in one sample: the first one
    samples it. An image cell whose W is above the filter's bar (``keep_ratio *
    max(scene_count, gain * bar_s[k])``, ``bar_s`` the gathered slow average the filter
    read) samples its ground cell at ``alpha * salient_fraction``, as
    :func:`update_stationary`. Returns the slots taken over."""
    taken = 0
    # cells sampled together mostly share (span, tau): one expm1 for them, not one per cell
    last_span = -1
    last_tau = -1
    alpha = 0.0
    for k in range(windowed.shape[0]):
        j = slot[k]
        if j < 0:
            continue
        w = windowed[k] * scale
        if tag[j] != key[k]:
            if tag[j] != NO_CELL:
                taken += 1
            tag[j] = key[k]
            s_ground[j] = prior[k]
            t_first[j] = now_us
            t_last[j] = now_us
            continue
        span = now_us - t_last[j]
        if span <= 0:
            continue
        tau = min(tau_us, max(now_us - t_first[j], min_tau_us, span))
        if span != last_span or tau != last_tau:
            alpha = -math.expm1(-span / tau)
            last_span = span
            last_tau = tau
        a = alpha
        if salient_fraction < 1.0 and w > keep_ratio * max(scene_count, gain * bar_s[k]):
            a = alpha * salient_fraction
        s_ground[j] += a * (w - s_ground[j])
        t_last[j] = now_us
    return taken


@njit
def ground_cells(n_xy: np.ndarray, R: np.ndarray, east_m: float, north_m: float,
                 alt_m: float, cos_max: float, cell_m: float, ny_bits: int, nx_bits: int,
                 slot: np.ndarray, key: np.ndarray) -> int:
    """Ground cell of each normalised image point ``n_xy[k] = (xn, yn)`` seen from the camera
    at ``(east, north, alt)`` with rotation ``R`` (camera -> ENU), on the plane z = 0: the
    geolocator's ray model (``Geolocator.ground_point``). ``slot[k]`` = its flat slot in the
    ``2^ny_bits x 2^nx_bits`` toroidal grid (power-of-two sides: the wrap is a mask, no
    division), ``key[k]`` = ``x * 2^32 + y`` of cell ``(x, y) = floor(E / cell_m),
    floor(N / cell_m)``; ``slot = -1`` and ``key = NO_CELL`` where the ray is
    flatter than ``cos_max`` from nadir or does not descend. Returns the points on ground."""
    n_ok = 0
    inv_cell = 1.0 / cell_m
    mx = (1 << nx_bits) - 1
    my = (1 << ny_bits) - 1
    for k in range(n_xy.shape[0]):
        x = n_xy[k, 0]
        y = n_xy[k, 1]
        dx = R[0, 0] * x + R[0, 1] * y + R[0, 2]
        dy = R[1, 0] * x + R[1, 1] * y + R[1, 2]
        dz = R[2, 0] * x + R[2, 1] * y + R[2, 2]
        norm = math.sqrt(dx * dx + dy * dy + dz * dz)
        if -dz < cos_max * norm or dz >= 0.0:
            slot[k] = -1
            key[k] = NO_CELL
            continue
        s = -alt_m / dz
        if s <= 0.0:
            slot[k] = -1
            key[k] = NO_CELL
            continue
        gx = math.floor((east_m + s * dx) * inv_cell)
        gy = math.floor((north_m + s * dy) * inv_cell)
        slot[k] = ((gy & my) << nx_bits) | (gx & mx)
        key[k] = gx * 4294967296 + gy
        n_ok += 1
    return n_ok
