"""Invalid tracking / track_check / geolocation config values raise ConfigError naming the key."""

from __future__ import annotations

import pytest

from payload.config import load_config
from payload.config.schema import TrackingConfig
from payload.errors import ConfigError
from payload.tracking import MultiTargetTracker
from payload.tracking.association import gate_threshold
from payload.tracking.kalman import NoiseModel


@pytest.mark.parametrize("override, key", [
    ("tracking.q_accel_px_s2=0", "tracking.q_accel_px_s2"),
    ("tracking.r_floor_px=-1", "tracking.r_floor_px"),
    ("tracking.gate_probability=1.0", "tracking.gate_probability"),
    ("tracking.confirm_hits=0", "tracking.confirm_hits"),
    ("tracking.confirm_hits=26", "tracking.confirm_hits"),  # > confirm_window (25)
    ("tracking.confirm_min_displacement_px=-1", "tracking.confirm_min_displacement_px"),
    ("tracking.confirm_max_age_us=0", "tracking.confirm_max_age_us"),
    ("tracking.size_window_hits=0", "tracking.size_window_hits"),
    ("tracking.coast_after_us=2000000", "tracking.coast_after_us"),  # > coast_timeout_us
    ("tracking.max_tracks=0", "tracking.max_tracks"),
    ("tracking.merge_max_gap_px=-1", "tracking.merge_max_gap_px"),
    ("tracking.merge_max_gap_along_px=-1", "tracking.merge_max_gap_along_px"),
    ("tracking.merge_max_dv_fraction=-0.1", "tracking.merge_max_dv_fraction"),
    ("tracking.merge_grace_us=300000", "tracking.merge_grace_us"),  # > merge_after_us
    ("tracking.established_coast_after_us=10000", "tracking.established_coast_after_us"),
    ("tracking.established_hits=0", "tracking.established_hits"),
    ("tracking.birth_min_score=2", "tracking.birth_min_score"),
    ("tracking.confirm='yes'", "tracking.confirm"),
    ("track_check.min_ratio=1.5", "track_check.min_ratio"),
    ("track_check.rate_alpha=0", "track_check.rate_alpha"),
    ("track_check.margin_px=-1", "track_check.margin_px"),
    ("geolocation.attitude_sigma_deg=-0.1", "geolocation.attitude_sigma_deg"),
    ("geolocation.max_off_nadir_deg=90", "geolocation.max_off_nadir_deg"),
    ("geolocation.velocity_baseline_us=0", "geolocation.velocity_baseline_us"),
])
def test_invalid_value_names_key(override: str, key: str) -> None:
    with pytest.raises(ConfigError) as exc:
        load_config(overrides=[override])
    assert exc.value.key == key


def test_defaults_load() -> None:
    cfg = load_config()
    assert (cfg.tracking.confirm_hits, cfg.tracking.confirm_window) == (15, 25)
    assert gate_threshold(cfg.tracking.gate_probability) == pytest.approx(13.8155, abs=1e-3)


def test_constructor_validation_names_the_argument() -> None:
    with pytest.raises(TypeError, match="TrackingConfig"):
        MultiTargetTracker({"q_accel_px_s2": 1.0})  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="q_px_s2"):
        NoiseModel(0.0, 1.0, 0.1, 10.0)
    with pytest.raises(ValueError, match="r_box_fraction"):
        NoiseModel(1.0, 1.0, -0.1, 10.0)
    with pytest.raises(ValueError, match="gate probability"):
        gate_threshold(1.0)
    assert MultiTargetTracker(TrackingConfig()).tracks() == []
