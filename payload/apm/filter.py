"""The APM filter stage: keeps the events of regions that fire denser than the scene does."""

from __future__ import annotations

import math
import time

import numpy as np

from payload._buffers import GrowBuffer
from payload.apm import _kernels
from payload.apm.ground import GroundAnchor
from payload.clustering.ground import GroundFrame
from payload.config.schema import ApmConfig, StationaryFrame
from payload.errors import ConfigError
from payload.events import EVENT_DTYPE, EventArray, EventBatch, Sensor
from payload.stage import StageStats

# Rescale the scaled map once its scale reaches exp(16) ~ 9e6: far from float64 overflow and
# loss of precision (counts stay exact to ~1e-9), and rare (every 16 tau of stream time).
_HORIZON_TAUS = 16


class ApmFilter:
    """Attention priority map filter (seed 002 IV-B); the model is in ``payload.apm``'s docstring.

    :param cfg: the ``apm`` config section.
    :param sensor: geometry; the map has ``ceil(w / cell_px) x ceil(h / cell_px)`` cells.

    ``process(batch)`` returns the batch with only the kept events; the rest are counted as
    ``stats.dropped["apm_low_priority"]`` (events off the sensor as ``apm_off_sensor``).
    ``priority_map()`` gives the normalised map (for event-frame views and the log).
    """

    name = "apm"

    def __init__(self, cfg: ApmConfig, sensor: Sensor, ground: GroundFrame | None = None
                 ) -> None:
        if cfg.cell_px > max(sensor.width_px, sensor.height_px):
            raise ConfigError("apm.cell_px", f"{cfg.cell_px} px is larger than the sensor "
                                             f"{sensor.width_px}x{sensor.height_px}")
        self.cfg = cfg
        self.sensor = sensor
        self.stats = StageStats(self.name)
        rows = -(-sensor.height_px // cfg.cell_px)
        cols = -(-sensor.width_px // cfg.cell_px)
        pad = cfg.window_cells
        # Own-cell counts with a zero border of ``pad`` cells, so that the kernel reads each
        # event's window without clamping at the sensor edge; ``_windowed`` (W per real cell)
        # is computed from it when the slow average or the priority map needs it.
        self._padded = np.zeros((rows + 2 * pad, cols + 2 * pad), dtype=np.float64)
        self._row_sums = np.zeros((rows + 2 * pad, cols), dtype=np.float64)
        self._windowed = np.zeros((rows, cols), dtype=np.float64)
        self._stationary = np.zeros((rows, cols), dtype=np.float64)
        self._keep = GrowBuffer(np.bool_)
        self._no_keep = np.zeros(0, dtype=np.bool_)
        self._no_events = np.zeros(0, dtype=EVENT_DTYPE)
        self._lut = _kernels.window_lut(sensor.width_px, sensor.height_px, cfg.cell_px,
                                        cfg.window_cells)
        self._inv_tau = 1.0 / cfg.decay_us
        # W is kept when W / (W + D) > omega, i.e. W > D * omega / (1 - omega)
        self._keep_ratio = cfg.omega / (1.0 - cfg.omega) if cfg.omega < 1.0 else math.inf
        self._horizon_us = _HORIZON_TAUS * cfg.decay_us
        self._decay_hi, self._decay_lo = _kernels.decay_tables(self._inv_tau, self._horizon_us)
        self._gain_per_cell = cfg.background_gain / (rows * cols)
        side_px = (2 * cfg.window_cells + 1) * cfg.cell_px
        # Expected decayed count of the floor rate in one window: rate * tau * area.
        self._floor_count = cfg.floor_hz_per_px * cfg.decay_us * 1e-6 * side_px * side_px
        # the kernel's state and parameters (slots named by _kernels.I_* / F_*); the scale
        # origin and the map sum are read through one-element views
        self._istate = np.array([0, self._horizon_us, pad, sensor.width_px, sensor.height_px,
                                 0], dtype=np.int64)
        self._fstate = np.array([0.0, self._inv_tau, cfg.omega, self._gain_per_cell,
                                 self._floor_count, cfg.stationary_gain], dtype=np.float64)
        self._origin_us = self._istate[_kernels.I_ORIGIN:_kernels.I_ORIGIN + 1]
        self._sum = self._fstate[_kernels.F_SUM:_kernels.F_SUM + 1]
        self._t_first_us: int | None = None
        self._t_update_us = 0
        self._step_us = 0  # image-sample step at the last sample (the step only grows)
        # With a pose: the slow average per ground cell (payload.apm.ground); ``_bar`` is
        # what the kernel reads, gathered from the ground cells under the image cells.
        self._anchor = (GroundAnchor(ground, rows, cols, cfg.cell_px, cfg.ground_refresh_px,
                                     sensor.width_px, sensor.height_px)
                        if ground is not None and cfg.stationary_frame is StationaryFrame.GROUND
                        else None)
        self._bar = np.zeros((rows, cols), dtype=np.float64)
        self._on_ground = False
        self._t_ground_us = -(2**62)
        self._t_pose_us = -(2**62)
        if self._anchor is not None:
            self._ground_gauges()

    @property
    def floor_count(self) -> float:
        """Window count (events) the absolute floor stands for."""
        return self._floor_count

    def mask(self, batch: EventBatch) -> np.ndarray:
        """Update the map with ``batch`` and return the keep mask (bool per event)."""
        n = len(batch.events)
        if not self.cfg.enabled:
            return np.ones(n, dtype=np.bool_)
        keep = self._keep.take(n)
        self._run(batch, keep, self._no_events)
        return keep

    def _run(self, batch: EventBatch, keep: np.ndarray, out_events: EventArray
             ) -> tuple[int, int]:
        ev = batch.events
        n_kept = n_off = 0
        bar = self._stationary
        anchor = self._anchor
        if anchor is not None and (batch.t_end_us - self._t_pose_us >= self.cfg.ground_check_us
                                   or batch.t_end_us < self._t_pose_us):
            # the pose is looked up at most every ground_check_us of stream time: small
            # packages (fast replay, sparse streams) would otherwise pay it each time
            self._on_ground = anchor.update_table((batch.t_begin_us + batch.t_end_us) // 2)
            self._t_pose_us = batch.t_end_us
            self._ground_gauges()
        if self._on_ground:
            assert anchor is not None
            # re-gathered only after a change (a table refresh, a ground or an image sample:
            # the image-cell average is the floor of the bar), not every package
            if anchor.dirty:
                anchor.gather(self._stationary, self._bar)
            bar = self._bar
        if ev.shape[0]:
            if not ev.flags.c_contiguous:
                ev = np.ascontiguousarray(ev)
            n_kept, n_off = _kernels.apm_filter(ev, out_events, keep, self._padded, bar,
                                                self._lut, self._decay_hi, self._decay_lo,
                                                self._istate, self._fstate)
        now_us = batch.t_end_us
        # a cheap test first: no sample can be due before the last sample's step has passed
        if (now_us - self._t_update_us >= self._step_us or self._t_first_us is None
                or (self._on_ground and now_us - self._t_ground_us >= self.cfg.ground_update_us)):
            self._update_stationary(now_us)
        return n_kept, n_off

    def _update_stationary(self, now_us: int) -> None:
        """Sample the image cells' slow average and, with a pose, the ground cells' (each at
        its own cadence) from one window map."""
        alpha = self._image_alpha(now_us)
        ground_due = self._on_ground and now_us - self._t_ground_us >= self.cfg.ground_update_us
        if self.cfg.stationary_gain <= 0.0 or (alpha is None and not ground_due):
            return
        windowed = self._window_map()
        cfg = self.cfg
        # the bar this package's events met: a cell above it learns at salient_learn_fraction
        bar_s = self._bar if self._on_ground else self._stationary
        scene = self.expected_count(now_us)
        if alpha is not None:
            n_slow = _kernels.update_stationary(
                windowed, self._origin_us, self._stationary, now_us, self._inv_tau, alpha,
                bar_s, scene, cfg.stationary_gain, self._keep_ratio, cfg.salient_learn_fraction)
            self.stats.gauges["apm_salient_cells"] = float(n_slow)
            if self._anchor is not None:
                self._anchor.dirty = True  # the gathered bar takes this average as its floor
        if ground_due:
            assert self._anchor is not None
            self._anchor.sample(windowed, self._scale(now_us), self._stationary, now_us,
                                cfg.stationary_us, cfg.ground_min_tau_us, bar_s, scene,
                                cfg.stationary_gain, self._keep_ratio,
                                cfg.salient_learn_fraction)
            self._t_ground_us = now_us
            self._ground_gauges()

    def _image_alpha(self, now_us: int) -> float | None:
        """Weight of an image-cell sample at ``now_us``, or None when none is due."""
        # Exponential average of W with time constant stationary_us, bias-corrected during
        # the first stationary_us (a running mean) so that a scene is learnt from the start.
        # Sampled at most every stationary_update_us (the all-cell pass per package was the
        # APM's main fixed cost on sparse streams): a sample's weight follows the stream time
        # since the last one, so the time constant does not depend on the cadence. While the
        # average is young (the running mean) a 10 ms step would weigh the first, still empty
        # maps too much: the step grows with the age, age / 32, up to stationary_update_us.
        if self._t_first_us is None:
            self._t_first_us = now_us
            alpha = 1.0
        else:
            span_us = now_us - self._t_update_us
            step_us = min(self.cfg.stationary_update_us, (now_us - self._t_first_us) >> 5)
            if span_us < step_us or span_us <= 0:
                return None
            tau_us = min(self.cfg.stationary_us, max(now_us - self._t_first_us, span_us, 1))
            alpha = -math.expm1(-span_us / tau_us)
        self._t_update_us = now_us
        self._step_us = min(self.cfg.stationary_update_us, (now_us - self._t_first_us) >> 5)
        return alpha

    @property
    def on_ground(self) -> bool:
        """The last package's slow average came from ground cells (a pose was usable)."""
        return self._on_ground

    def _window_map(self) -> np.ndarray:
        """W per real cell, scaled units (a view of a buffer reused by the next call)."""
        _kernels.window_sums(self._padded, self.cfg.window_cells, self._row_sums,
                             self._windowed)
        return self._windowed

    def process(self, batch: EventBatch) -> EventBatch:
        # The stage's fixed cost per package is what sparse streams pay per event (~1500
        # events per package at night): plain counters instead of a timing context, the
        # ground gauges set where they change (``_ground_gauges``).
        t0_ns = time.perf_counter_ns()
        n_in = batch.events.shape[0]
        if not self.cfg.enabled:
            out, n_out, n_off = batch, n_in, 0
        else:
            # The kernel copies the kept rows itself (np.compress cost ~4 ns/event).
            kept = np.empty(n_in, dtype=EVENT_DTYPE)
            n_out, n_off = self._run(batch, self._no_keep, kept)
            out = batch.with_events(kept[:n_out])
        stats = self.stats
        stats.add(n_in, n_out, time.perf_counter_ns() - t0_ns)
        if n_in - n_out - n_off:
            stats.dropped["apm_low_priority"] += n_in - n_out - n_off
        if n_off:
            stats.dropped["apm_off_sensor"] += n_off
        gauges = stats.gauges
        if n_in:
            gauges["apm_keep_fraction"] = n_out / n_in
        gauges["apm_expected_count"] = self.expected_count()
        return out

    def _ground_gauges(self) -> None:
        a = self._anchor
        assert a is not None
        gauges = self.stats.gauges
        gauges["apm_ground_frame"] = float(self._on_ground)
        gauges["apm_ground_refreshes"] = float(a.refreshes)
        gauges["apm_ground_cells_taken_over"] = float(a.taken_over)
        gauges["apm_ground_no_pose"] = float(a.no_pose)
        gauges["apm_ground_resizes"] = float(a.resizes)

    @property
    def _last_t_us(self) -> int:
        """Time of the last event the map has taken (µs; 0 before any)."""
        return int(self._istate[_kernels.I_LAST_T])

    def _scale(self, now_us: int) -> float:
        return math.exp(-(now_us - int(self._origin_us[0])) * self._inv_tau)

    def expected_count(self, now_us: int | None = None) -> float:
        """Scene + floor part of the count a cell must beat (``omega = 0.5``), without the
        cell's own stationary term, at ``now_us`` (default: the last event)."""
        now = self._last_t_us if now_us is None else now_us
        scale = math.exp(-(now - int(self._istate[_kernels.I_ORIGIN])) * self._inv_tau)
        return self._gain_per_cell * float(self._fstate[_kernels.F_SUM]) * scale \
            + self._floor_count

    def stationary_map(self) -> np.ndarray:
        """Slow average of each cell's window count (events; rows x cols, a copy)."""
        return self._stationary.copy()

    def priority_map(self, now_us: int | None = None) -> np.ndarray:
        """Normalised Omega in [0, 1) per cell (float32, rows x cols) at ``now_us``, against
        the bar the kernel applies: on ground cells the gathered slow average, not the image
        cells' own."""
        now = self._last_t_us if now_us is None else now_us
        w = self._window_map() * self._scale(now)
        s = self._stationary
        if self._on_ground:
            assert self._anchor is not None
            if self._anchor.dirty:  # what the next package's kernel would gather
                self._anchor.gather(self._stationary, self._bar)
            s = self._bar
        d = np.maximum(self.expected_count(now), self.cfg.stationary_gain * s)
        return (w / (w + d)).astype(np.float32)
