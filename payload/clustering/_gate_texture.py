"""The detection gate's texture rule: an intruder's texture moves with its box.

A walker or a car carries its corners along: the corner tracks inside its box move at the
box's speed. A light pool sweeping over the ground, a moving shadow's rim or a group whose
centroid slides as its clusters split and merge moves its *box*, but the corners under it
are the ground's own texture, fixed in place: their tracks are reborn at the same pixels
(static camera) or move only with the camera. Per corner track the gate keeps where and when
it was first seen (``TrackOrigins``, vectorised by track id) and so its mean speed; per
object it compares the median speed of the live tracks in its box with the speed of its
centroid, both summed with exponential decay (``TextureMotion``), and holds the object
back while the tracks move much slower than the box (``gate_static_texture``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from payload.clustering._gate_rules import PolarityCount


class TrackOrigins:
    """First sighting (t_us, x_px, y_px) of each corner track, by id.

    Corner-track ids only grow and a dead track never comes back, so the table holds the ids
    of the latest snapshot: each call registers new ids and forgets the others.
    """

    def __init__(self) -> None:
        self.ids = np.empty(0, np.int64)
        self._t0 = np.empty(0, np.int64)
        self._x0 = np.empty(0, np.float64)
        self._y0 = np.empty(0, np.float64)

    def __len__(self) -> int:
        return len(self.ids)

    def speeds_px_s(self, ids: np.ndarray, x_px: np.ndarray, y_px: np.ndarray,
                    t_last_us: np.ndarray, min_age_us: int) -> np.ndarray:
        """Register the snapshot ``ids`` (unique) and return each track's mean speed (px/s)
        since first seen; NaN for tracks younger than ``min_age_us`` (one corner's jitter
        is not a speed)."""
        order = np.argsort(np.asarray(ids, np.int64), kind="stable")
        sid = np.asarray(ids, np.int64)[order]
        t_now = np.asarray(t_last_us, np.int64)[order]
        x_now = np.asarray(x_px, np.float64)[order]
        y_now = np.asarray(y_px, np.float64)[order]
        n_old = len(self.ids)
        if n_old:
            pos = np.minimum(np.searchsorted(self.ids, sid), n_old - 1)
            known = self.ids[pos] == sid
            t0 = np.where(known, self._t0[pos], t_now)
            x0 = np.where(known, self._x0[pos], x_now)
            y0 = np.where(known, self._y0[pos], y_now)
        else:
            t0, x0, y0 = t_now, x_now, y_now
        self.ids, self._t0, self._x0, self._y0 = sid, t0, x0, y0
        age_us = t_now - t0
        old = age_us >= max(min_age_us, 1)
        sp = np.full(len(sid), np.nan)
        sp[old] = np.hypot(x_now - x0, y_now - y0)[old] / age_us[old] * 1e6
        out = np.empty(len(sid), np.float64)
        out[order] = sp
        return out


@dataclass
class TextureMotion:
    """An object's (tracks' median speed, centroid speed) sums, decayed with time constant
    ``decay_us`` (``PolarityCount``'s two decayed sums), and its sample count."""

    decay_us: int
    sums: PolarityCount = field(init=False)
    n: int = 0

    def __post_init__(self) -> None:
        self.sums = PolarityCount(self.decay_us)

    def add(self, track_px_s: float, centroid_px_s: float, t_us: int) -> None:
        self.sums.add(track_px_s, centroid_px_s, t_us)
        self.n += 1

    def static_texture(self, min_ratio: float, min_samples: int) -> bool:
        """After ``min_samples`` sightings, the tracks move slower than ``min_ratio`` of the
        centroid."""
        track, centroid = self.sums.on, self.sums.off
        return self.n >= min_samples and centroid > 0.0 and track < min_ratio * centroid
