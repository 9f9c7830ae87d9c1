"""The corner-track stage: noisy corners removed, continuous ones tracked (grvc_ef_tracker)."""

from __future__ import annotations

from typing import Any

import numpy as np

from payload.config.schema import CornerTrackConfig
from payload.cornertracks import _kernels
from payload.events import EventBatch, Sensor
from payload.stage import StageStats

TRACK_DTYPE: np.dtype[Any] = np.dtype([
    ("id", "<i8"), ("x", "<i2"), ("y", "<i2"), ("t_last_us", "<i8"), ("n_updates", "<i4"),
    ("polarity", "u1"),
])
"""One corner track: stable id, last position (px), last update (µs), updates, polarity
(1 ON / 0 OFF; 0 for every track when polarities are not split)."""

_EMPTY_US = -(2**62)


class CornerTracker:
    """Corner tracks of seed 002 IV-C as grvc_ef_tracker builds them.

    :param cfg: the ``corner_tracks`` config section.
    :param sensor: geometry (the corner SAE has the sensor's size).

    ``process(corners)`` takes the corner events of one package (the output of a
    ``payload.corners`` detector, time-ordered) and returns the current track list, which
    ``tracks_snapshot()`` also returns until the next ``process``. The list is a
    ``TRACK_DTYPE`` structured array sorted by ``id``: ``id`` (int64, stable while the track
    lives; never reused), ``x``, ``y`` (px, last kept corner), ``t_last_us``, ``n_updates``
    (kept corners it absorbed, 1 for a new track), ``polarity``. Tracks not updated for
    ``max_age_us`` before the package end are expired. Corners that fail the 3x3 filter are
    counted as ``stats.dropped["corner_noisy"]``; ``events_out`` counts kept corners.
    """

    name = "corner_tracks"

    def __init__(self, cfg: CornerTrackConfig, sensor: Sensor) -> None:
        self.cfg = cfg
        self.sensor = sensor
        self.stats = StageStats(self.name)
        slots = 2 if cfg.split_polarity else 1
        cap = cfg.buffer_size + 1
        self._csae = np.full((slots, sensor.height_px, sensor.width_px), _EMPTY_US, np.int64)
        self._fifo = np.full((slots, cfg.buffer_size), _EMPTY_US, np.int64)
        self._fifo_pos = np.zeros((slots, 2), np.int64)
        self._tid = np.zeros((slots, cap), np.int64)
        self._tx = np.zeros((slots, cap), np.int32)
        self._ty = np.zeros((slots, cap), np.int32)
        self._tt = np.zeros((slots, cap), np.int64)
        self._tn = np.zeros((slots, cap), np.int32)
        self._alive = np.zeros((slots, cap), np.bool_)
        self._next_id = np.ones(1, np.int64)
        self._kept = np.empty(0, np.bool_)
        self._snapshot = np.empty(0, TRACK_DTYPE)
        self._snap_buf = np.empty(slots * cap, TRACK_DTYPE)

    def process(self, corners: EventBatch) -> np.ndarray:
        with self.stats.timed() as io:
            ev = corners.events
            n = len(ev)
            if self._kept.shape[0] < n:
                self._kept = np.empty(max(n, 2 * self._kept.shape[0]), np.bool_)
            n_kept = 0
            if n:
                n_kept = _kernels.track_corners(
                    np.ascontiguousarray(ev["t"]), np.ascontiguousarray(ev["x"]),
                    np.ascontiguousarray(ev["y"]), np.ascontiguousarray(ev["p"]),
                    self.cfg.split_polarity, self._csae, self._fifo, self._fifo_pos,
                    self._tid, self._tx, self._ty, self._tt, self._tn, self._alive,
                    self._next_id, self.cfg.min_neighbours, self.cfg.window_px // 2,
                    self._kept[:n])
            n_live, n_stale = _kernels.expire_and_snapshot(
                self._tid, self._tx, self._ty, self._tt, self._tn, self._alive,
                self.cfg.split_polarity, corners.t_end_us - self.cfg.max_age_us,
                self._snap_buf)
            # a copy: a consumer may keep the previous package's list
            self._snapshot = self._snap_buf[:n_live].copy()
            io[:] = [n, n_kept]
        self.stats.drop("corner_noisy", n - n_kept)
        self.stats.drop("track_expired", n_stale)
        self.stats.gauges["corner_tracks"] = len(self._snapshot)
        return self._snapshot

    def kept_mask(self, n: int) -> np.ndarray:
        """Bool mask of the corners of the last ``process`` that passed the filter."""
        return self._kept[:n].copy()

    def tracks_snapshot(self) -> np.ndarray:
        """The current track list (``TRACK_DTYPE``, sorted by id); see the class docstring."""
        return self._snapshot
