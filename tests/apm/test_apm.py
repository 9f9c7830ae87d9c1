"""APM filter on constructed scenes with known content."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from payload.apm import ApmFilter
from payload.config.schema import ApmConfig
from payload.events import EventBatch, Sensor, make_events
from tests.scenes import as_batches, dvs_events, vibrating_scene

W, H = 346, 260
WARMUP_US = 100_000  # ~3 tau for the window counts to reach their level


def _keep(cfg: ApmConfig, ev: np.ndarray, sensor: Sensor, span_us: int = 10_000) -> np.ndarray:
    f = ApmFilter(cfg, sensor)
    return np.concatenate([f.mask(b).copy() for b in as_batches(ev, sensor, span_us)])


@pytest.fixture(scope="module")
def static_scene():
    return dvs_events(vibrating_scene(W, H, amp_px=1.0), W, H, 400_000, seed=1)


@pytest.fixture(scope="module")
def static_scene_sim_vibration():
    # 2x the simulator's default (0.05 deg at 324 px focal = 0.28 px, which barely makes
    # this smooth texture fire at all)
    return dvs_events(vibrating_scene(W, H, amp_px=0.6), W, H, 400_000, seed=1)


@pytest.fixture(scope="module")
def blob_scene():
    return dvs_events(vibrating_scene(W, H, amp_px=1.0, blob=(60, 130, 120.0)), W, H, 400_000,
                      seed=2)


def test_vibrating_static_texture_keeps_almost_nothing(static_scene_sim_vibration):
    # GIVEN a textured ground vibrating by 0.6 px at 25 Hz, plus day noise
    ev, labels = static_scene_sim_vibration
    assert (labels == 0).sum() > 1_000  # the background does fire
    # WHEN it goes through the APM, THEN (after warm-up) almost nothing survives (2.6 %)
    keep = _keep(ApmConfig(), ev, Sensor(W, H))
    assert keep[ev["t"] > WARMUP_US].mean() < 0.04


def test_strong_vibration_is_mostly_rejected(static_scene):
    # 1 px vibration (3.5x the simulator's): measured 8 % kept with the defaults, against
    # 40-50 % for the scene-mean normalisation alone (stationary_gain = 0)
    ev, labels = static_scene
    assert (labels == 0).sum() > 20_000
    keep = _keep(ApmConfig(), ev, Sensor(W, H))
    no_stat = _keep(dataclasses.replace(ApmConfig(), stationary_gain=0.0), ev, Sensor(W, H))
    late = ev["t"] > WARMUP_US
    assert keep[late].mean() < 0.12
    assert no_stat[late].mean() > 3 * keep[late].mean()


def test_moving_blob_survives_on_vibrating_texture(blob_scene):
    ev, labels = blob_scene
    keep = _keep(ApmConfig(), ev, Sensor(W, H))
    late = ev["t"] > WARMUP_US
    assert keep[late & (labels == 1)].mean() > 0.9
    assert keep[late & (labels == -1)].mean() < 0.02
    assert keep[late & (labels == 0)].mean() < 0.2  # mostly texture the blob uncovers


def test_map_maximum_is_not_the_normaliser(static_scene_sim_vibration):
    # GIVEN no target at all, WHEN the priority map is read, THEN no cell is near 1 (a
    # max-normalised map would put its busiest background cell at exactly 1)
    ev, _ = static_scene_sim_vibration
    f = ApmFilter(ApmConfig(), Sensor(W, H))
    for b in as_batches(ev, Sensor(W, H), 10_000):
        f.process(b)
    pm = f.priority_map()
    assert pm.max() < 0.7  # measured 0.56
    assert (pm > ApmConfig().omega).mean() < 0.005


@pytest.mark.parametrize(("width", "height", "rate_hz"), [(346, 260, 3.5), (1280, 720, 3.5),
                                                          (346, 260, 0.3)])
def test_uniform_noise_is_rejected_at_any_size(width, height, rate_hz):
    # GIVEN pure shot noise at night (3.5 Hz/px) or day rate, on a small or an HD sensor
    rng = np.random.default_rng(4)
    n = int(rate_hz * width * height * 0.3)
    t = np.sort(rng.integers(0, 300_000, n))
    ev = make_events(t, rng.integers(0, width, n), rng.integers(0, height, n), rng.integers(0, 2, n))
    keep = _keep(ApmConfig(), ev, Sensor(width, height))
    assert keep[t > WARMUP_US].mean() < 0.01


def test_dense_target_in_noise_survives_at_hd():
    # GIVEN an HD sensor with night noise (3.5 Hz/px) and, after 1 s (the slow stationary
    # average has learnt the scene by then), a 30 px patch firing 40 Hz/px at 200 px/s
    rng = np.random.default_rng(5)
    width, height, dur, t_in = 1280, 720, 1_300_000, 1_000_000
    n_noise = int(3.5 * width * height * dur * 1e-6)
    n_tgt = int(40 * 30 * 30 * (dur - t_in) * 1e-6)
    tt = rng.integers(t_in, dur, n_tgt)
    tx = 200 + (tt - t_in) * 2e-4 + rng.integers(0, 30, n_tgt)
    ty = 300 + rng.integers(0, 30, n_tgt)
    tn = rng.integers(0, dur, n_noise)
    t = np.r_[tt, tn]
    lab = np.r_[np.ones(n_tgt), np.zeros(n_noise)]
    o = np.argsort(t, kind="stable")
    ev = make_events(t[o], np.r_[tx, rng.integers(0, width, n_noise)].astype(int)[o],
                     np.r_[ty, rng.integers(0, height, n_noise)][o], np.zeros(t.size))
    # WHEN filtered, THEN the patch (after its own 30 ms build-up) passes and noise does not
    keep = _keep(ApmConfig(), ev, Sensor(width, height))
    late = ev["t"] > t_in + 30_000
    assert keep[late & (lab[o] == 1)].mean() > 0.8  # the patch rim has half a window
    assert keep[ev["t"] > WARMUP_US][lab[o][ev["t"] > WARMUP_US] == 0].mean() < 0.01


def test_packaging_does_not_change_the_answer_much(blob_scene):
    # The map decays exactly per event; only the once-per-package stationary average
    # depends on the package span.
    ev, _ = blob_scene
    a = _keep(ApmConfig(), ev, Sensor(W, H), 2_000)
    b = _keep(ApmConfig(), ev, Sensor(W, H), 20_000)
    assert (a != b).mean() < 0.05  # measured 2.7 % between 2 ms and 20 ms packages


def test_disabled_passes_everything_and_stats_count_drops(blob_scene):
    ev, _ = blob_scene
    batch = EventBatch(ev[:5000], Sensor(W, H), 0, int(ev["t"][4999]) + 1)
    off = ApmFilter(dataclasses.replace(ApmConfig(), enabled=False), Sensor(W, H))
    assert len(off.process(batch)) == 5000
    on = ApmFilter(ApmConfig(), Sensor(W, H))
    out = on.process(batch)
    assert on.stats.events_in == 5000
    assert on.stats.events_out == len(out)
    assert on.stats.dropped["apm_low_priority"] == 5000 - len(out)


def test_sparse_stationary_sampling_changes_under_one_percent(blob_scene):
    # GIVEN 2 ms packages, the slow average sampled every package vs every 10 ms (default)
    ev, _ = blob_scene
    every = _keep(dataclasses.replace(ApmConfig(), stationary_update_us=0), ev, Sensor(W, H),
                  2_000)
    lazy = _keep(ApmConfig(), ev, Sensor(W, H), 2_000)
    # THEN the decisions barely move (the weights follow the elapsed time)
    assert (every != lazy).mean() < 0.01  # measured 0.1-0.6 % on simulated day/night/dynamic


def test_process_returns_exactly_the_masked_events(blob_scene):
    ev, _ = blob_scene
    sensor = Sensor(W, H)
    by_mask, by_process = ApmFilter(ApmConfig(), sensor), ApmFilter(ApmConfig(), sensor)
    for b in as_batches(ev[:60_000], sensor, 5_000):
        want = b.events[by_mask.mask(b)]
        got = by_process.process(b).events
        for f in ("t", "x", "y", "p"):
            np.testing.assert_array_equal(got[f], want[f])
    assert by_process.stats.events_out < by_process.stats.events_in


def test_events_off_the_sensor_are_counted_not_kept():
    sensor = Sensor(32, 24)
    ev = make_events(np.arange(4), [1, 32, 5, 3], [1, 2, -1, 23], np.zeros(4))
    f = ApmFilter(dataclasses.replace(ApmConfig(), omega=0.0), sensor)
    out = f.process(EventBatch(ev, sensor, 0, 10))
    assert out.events["x"].tolist() == [1, 3]
    assert f.stats.dropped["apm_off_sensor"] == 2
    assert f.stats.dropped["apm_low_priority"] == 0


def test_selective_learning_keeps_a_dwelling_target():
    # GIVEN 1 s of day-level noise, then a 12 px patch firing 30 Hz/px that stands in place
    # for 3 s (a walker dwelling in one window, longer than tau ln 2 = 1.4 s)
    rng = np.random.default_rng(11)
    width, height, t_in, dur = 120, 80, 1_000_000, 4_000_000
    n_noise = int(1.0 * width * height * dur * 1e-6)
    n_tgt = int(30 * 12 * 12 * (dur - t_in) * 1e-6)
    t = np.r_[rng.integers(t_in, dur, n_tgt), rng.integers(0, dur, n_noise)]
    x = np.r_[60 + rng.integers(0, 12, n_tgt), rng.integers(0, width, n_noise)]
    y = np.r_[40 + rng.integers(0, 12, n_tgt), rng.integers(0, height, n_noise)]
    lab = np.r_[np.ones(n_tgt), np.zeros(n_noise)]
    o = np.argsort(t, kind="stable")
    ev = make_events(t[o], x[o], y[o], np.zeros(t.size))
    lab = lab[o]
    sensor = Sensor(width, height)
    late = (ev["t"] > t_in + 2_500_000) & (lab == 1)
    # WHEN filtered with every cell learning at the full rate, and with cells above the bar
    # learning at a quarter of it
    full = _keep(ApmConfig(), ev, sensor)
    selective = _keep(dataclasses.replace(ApmConfig(), salient_learn_fraction=0.25), ev, sensor)
    # THEN the full rate has absorbed the patch by its last half second, the selective
    # update still keeps most of it, and noise away from the patch's windows stays out
    assert full[late].mean() < 0.2
    assert selective[late].mean() > 0.6
    away = ((ev["x"] < 48) | (ev["x"] >= 84) | (ev["y"] < 28) | (ev["y"] >= 64)) & (lab == 0)
    assert selective[(ev["t"] > WARMUP_US) & away].mean() < 0.01
