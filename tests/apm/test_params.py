"""Invalid APM config values raise ConfigError naming the key."""

from __future__ import annotations

import pytest

from payload.apm import ApmFilter
from payload.config import load_config
from payload.config.schema import ApmConfig
from payload.errors import ConfigError
from payload.events import Sensor


@pytest.mark.parametrize("override", [
    "apm.omega=1.5", "apm.omega=-0.1", "apm.cell_px=0", "apm.window_cells=9",
    "apm.decay_us=10", "apm.background_gain=-1.0", "apm.floor_hz_per_px=-1.0",
    "apm.stationary_gain=-1", "apm.stationary_us=5", "apm.enabled=3", "apm.omegaa=0.5",
])
def test_bad_value_names_key(override):
    with pytest.raises(ConfigError) as err:
        load_config(overrides=[override])
    assert err.value.key == override.split("=")[0]


def test_cell_larger_than_sensor_is_refused():
    cfg = load_config(overrides=["apm.cell_px=64"]).apm
    with pytest.raises(ConfigError, match=r"apm\.cell_px"):
        ApmFilter(cfg, Sensor(32, 32))


def test_defaults_build():
    assert ApmFilter(ApmConfig(), Sensor(1280, 720)).floor_count > 0
