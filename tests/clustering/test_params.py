"""Invalid clustering / scoring config values raise ConfigError naming the dotted key."""

from __future__ import annotations

import pytest

from payload.config import load_config
from payload.errors import ConfigError


@pytest.mark.parametrize("override, key", [
    ("clustering.radius_px=0", "clustering.radius_px"),
    ("clustering.kappa=-1", "clustering.kappa"),
    ("clustering.window_events=3", "clustering.window_events"),
    ("clustering.centre_alpha=1.5", "clustering.centre_alpha"),
    ("clustering.min_events='many'", "clustering.min_events"),
    ("clustering.radius=3", "clustering.radius"),
    ("scoring.iou_min=1.5", "scoring.iou_min"),
    ("scoring.window_us=10", "scoring.window_us"),
    ("scoring.visible_fraction_min=-0.1", "scoring.visible_fraction_min"),
    ("scoring.dedup_cluster_id=3", "scoring.dedup_cluster_id"),
])
def test_invalid_value_names_key(override, key):
    with pytest.raises(ConfigError) as exc:
        load_config(overrides=[override])
    assert exc.value.key == key


def test_defaults_are_the_reference_values():
    c = load_config().clustering
    assert (c.window_events, c.radius_px, c.kappa, c.centre_alpha, c.min_events) == (
        800, 20.0, 1, 0.9, 15)
    assert load_config().scoring.window_us == 33_000
