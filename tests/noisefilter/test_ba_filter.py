"""Background-activity filter stage: known answers on constructed streams."""

from __future__ import annotations

import numpy as np

from payload.config.schema import NoiseFilterConfig
from payload.events import EventBatch, Sensor, make_events
from payload.noisefilter import BackgroundActivityFilter

SENSOR = Sensor(346, 260)


def _batch(t, x, y) -> EventBatch:
    ev = make_events(t, x, y, np.ones(len(t)))
    return EventBatch(ev, SENSOR, 0, int(max(t)) + 1 if len(t) else 0)


def test_isolated_event_dropped_neighbour_supported_kept() -> None:
    # GIVEN an event, a neighbour 2 ms later, a far pixel, and a neighbour too late
    f = BackgroundActivityFilter(NoiseFilterConfig(window_us=5_000), SENSOR)
    out = f.process(_batch([0, 2_000, 3_000, 20_000], [10, 11, 100, 12], [10, 10, 50, 10]))
    # THEN only the supported neighbour survives, and the three drops are counted
    assert out.events["t"].tolist() == [2_000]
    assert f.stats.dropped["ba_isolated"] == 3


def test_own_pixel_does_not_support_itself() -> None:
    # GIVEN a hot pixel firing every ms and nothing around it
    f = BackgroundActivityFilter(NoiseFilterConfig(), SENSOR)
    t = np.arange(0, 100_000, 1_000)
    out = f.process(_batch(t, np.full(t.size, 50), np.full(t.size, 50)))
    # THEN none of its events pass
    assert len(out) == 0


def test_night_shot_noise_mostly_removed_moving_edge_kept() -> None:
    # GIVEN 3.5 Hz/px Poisson noise over the sensor for 0.5 s plus a vertical edge moving
    # 1 px per ms (a 1 m/s walker is ~16 px/s; this is dense enough to be unambiguous)
    rng = np.random.default_rng(3)
    n_noise = rng.poisson(3.5 * 0.5 * SENSOR.width_px * SENSOR.height_px)
    tn = rng.integers(0, 500_000, n_noise)
    xn = rng.integers(0, SENSOR.width_px, n_noise)
    yn = rng.integers(0, SENSOR.height_px, n_noise)
    te = np.repeat(np.arange(0, 200_000, 1_000), 20)
    xe = 50 + te // 1_000
    ye = np.tile(np.arange(100, 120), te.size // 20)
    t = np.concatenate([tn, te])
    order = np.argsort(t, kind="stable")
    is_edge = np.r_[np.zeros(n_noise, bool), np.ones(te.size, bool)][order]
    f = BackgroundActivityFilter(NoiseFilterConfig(window_us=10_000), SENSOR)
    keep = f.mask(_batch(t[order], np.r_[xn, xe][order], np.r_[yn, ye][order])).copy()
    # THEN the noise keep rate is near 1 - exp(-8 * 3.5 Hz * 10 ms) = 0.24 and the edge's
    # events nearly all pass
    noise_keep = keep[~is_edge].mean()
    assert 0.18 < noise_keep < 0.30
    assert keep[is_edge].mean() > 0.95


def test_disabled_passes_everything() -> None:
    f = BackgroundActivityFilter(NoiseFilterConfig(enabled=False), SENSOR)
    b = _batch([0, 50_000], [1, 200], [1, 200])
    assert len(f.process(b)) == 2


def test_events_off_the_sensor_are_counted_and_support_nothing() -> None:
    # GIVEN an event just past the right edge (x = width) and one below the bottom edge,
    # then events on the sensor's last column / row next to where they would have stamped
    w, h = SENSOR.width_px, SENSOR.height_px
    f = BackgroundActivityFilter(NoiseFilterConfig(window_us=5_000), SENSOR)
    ev = make_events([0, 10, 1_000, 1_010], [w, 5, w - 1, 6], [7, h, 7, h - 1], np.ones(4))
    out = f.process(EventBatch(ev, SENSOR, 0, 2_000))
    # THEN the off-sensor events are dropped and counted as such, and the on-sensor ones
    # have no neighbour (the border did not fire): dropped as isolated
    assert len(out) == 0
    assert f.stats.dropped["ba_off_sensor"] == 2
    assert f.stats.dropped["ba_isolated"] == 2
