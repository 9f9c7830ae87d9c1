"""Corner tracks: a continuously moving corner gives one long track, noise gives none."""

from __future__ import annotations

import numpy as np
import pytest

from payload.config import load_config
from payload.config.schema import CornerTrackConfig
from payload.cornertracks import TRACK_DTYPE, CornerTracker
from payload.errors import ConfigError
from payload.events import EventBatch, Sensor, make_events

W, H = 346, 260
T_US = 1_000_000


def _run(ev: np.ndarray, cfg: CornerTrackConfig | None = None):
    tr = CornerTracker(cfg or CornerTrackConfig(), Sensor(W, H))
    for t0 in range(0, T_US, 10_000):
        i0, i1 = np.searchsorted(ev["t"], [t0, t0 + 10_000])
        snap = tr.process(EventBatch(ev[i0:i1], Sensor(W, H), t0, t0 + 10_000))
    return tr, snap


def _moving_corner(rng, rate_per_ms: int = 2):
    t = np.repeat(np.arange(0, T_US, 1000), rate_per_ms) + rng.integers(0, 1000, rate_per_ms * T_US // 1000)
    x = np.round(50 + t * 1e-4 + rng.normal(0, 0.7, t.size)).astype(int)  # 100 px/s
    y = np.round(100 + t * 5e-5 + rng.normal(0, 0.7, t.size)).astype(int)
    return t, x, y


def _noise(rng, n: int):
    return rng.integers(0, T_US, n), rng.integers(0, W, n), rng.integers(0, H, n)


def _events(*parts):
    t = np.concatenate([p[0] for p in parts])
    o = np.argsort(t, kind="stable")
    return make_events(t[o], np.concatenate([p[1] for p in parts])[o],
                       np.concatenate([p[2] for p in parts])[o], np.ones(t.size))


def test_moving_corner_gives_one_long_track_among_noise():
    rng = np.random.default_rng(1)
    tr, snap = _run(_events(_moving_corner(rng), _noise(rng, 20_000)))
    assert snap.dtype == TRACK_DTYPE
    assert len(snap) == 1
    assert snap["n_updates"][0] > 1000
    assert abs(int(snap["x"][0]) - 150) <= 3 and abs(int(snap["y"][0]) - 150) <= 3
    assert tr.stats.dropped["corner_noisy"] > 19_000
    assert tr.tracks_snapshot() is snap


def test_noise_corners_give_no_lasting_tracks():
    rng = np.random.default_rng(2)
    tr, snap = _run(_events(_noise(rng, 30_000)))
    assert tr.stats.events_out < 0.01 * 30_000
    assert (snap["n_updates"] < 5).all() if len(snap) else True
    assert len(snap) <= 2


def test_track_expires_after_max_age():
    rng = np.random.default_rng(3)
    t, x, y = _moving_corner(rng)
    keep = t < 300_000
    tr, snap = _run(_events((t[keep], x[keep], y[keep])),
                    CornerTrackConfig(max_age_us=100_000))
    assert len(snap) == 0
    assert tr.stats.dropped["track_expired"] == 1


@pytest.mark.parametrize("override", ["corner_tracks.buffer_size=1", "corner_tracks.min_neighbours=9",
                                      "corner_tracks.window_px=0", "corner_tracks.max_age_us=0",
                                      "corner_tracks.split_polarity=2"])
def test_params(override):
    with pytest.raises(ConfigError) as err:
        load_config(overrides=[override])
    assert err.value.key == override.split("=")[0]
