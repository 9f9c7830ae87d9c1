"""The APM's slow average per ground cell (payload.apm.ground) on simulated flights."""

from __future__ import annotations

import numpy as np
import pytest

from payload.campaign import case_config
from payload.pipeline import build_pipeline
from payload.sources.sim import SimSource


def _kept_fractions(motion: str, frame: str, seconds: float = 2.0) -> dict[str, float]:
    cfg = case_config("day", 1, seconds, motion, [f"apm.stationary_frame={frame}"])
    src = SimSource(cfg.sim)
    pipe = build_pipeline(cfg, src.sensor, src.info)
    kept = {"target": [0, 0], "background": [0, 0]}
    for batch, lab in src.iter_labelled():
        if batch.t_begin_us < 1_000_000:  # after the first second: both averages have learnt
            pipe.tracking.feed_package_telemetry(batch)
            pipe.apm.mask(pipe.noise_filter.process(batch))
            continue
        pipe.tracking.feed_package_telemetry(batch)
        quiet_mask = pipe.noise_filter.mask(batch)
        m = np.zeros(len(batch), bool)
        m[quiet_mask] = pipe.apm.mask(batch.with_events(batch.events[quiet_mask]))
        for name, sel in (("target", lab > 0), ("background", lab == 0)):
            kept[name][0] += int(np.count_nonzero(m & sel))
            kept[name][1] += int(np.count_nonzero(sel))
    out = {k: v[0] / max(v[1], 1) for k, v in kept.items()}
    out["on_ground"] = float(pipe.apm.on_ground)
    return out


@pytest.mark.slow
@pytest.mark.parametrize("motion", ["patrol", "hover"])
def test_ground_average_learns_the_background_the_camera_moves_over(motion):
    # GIVEN a simulated day flight with telemetry, the APM's slow average per image cell
    # and per ground cell
    image = _kept_fractions(motion, "image")
    ground = _kept_fractions(motion, "ground")
    # THEN per ground cell the moving background is learnt: far less of it is kept, and
    # the intruders stand out much better against it (walkers move on into cells learnt
    # as bare ground; under patrol young cells learn fast, so some target events go too)
    assert ground["on_ground"] == 1.0 and image["on_ground"] == 0.0
    assert ground["background"] < 0.5 * image["background"]
    assert ground["target"] > 0.55
    selectivity = {k: v["target"] / v["background"] for k, v in (("image", image),
                                                                   ("ground", ground))}
    assert selectivity["ground"] > 2.0 * selectivity["image"]


def test_without_telemetry_the_image_cells_serve():
    # GIVEN the same flight but no camera model (a recording without telemetry)
    cfg = case_config("day", 1, 0.3, "hover")
    src = SimSource(cfg.sim)
    pipe = build_pipeline(cfg, src.sensor)  # no RecordingInfo: no geolocator, no ground
    for batch in src:
        pipe.apm.process(batch)
    # THEN the APM runs on its image-cell average and says so
    assert not pipe.apm.on_ground and "apm_ground_frame" not in pipe.apm.stats.gauges


def test_ground_cells_follow_the_height_and_wait_for_take_off():
    from payload.apm.ground import GroundAnchor
    from payload.clustering.ground import GroundFrame
    from payload.config.schema import GeolocationConfig
    from payload.geolocation import Geolocator, TelemetryHistory
    from payload.records import CameraModel, TelemetrySample

    cam = CameraModel(346, 260, 324.0, 324.0, 173.0, 130.0, (0.0,) * 5, (0.0, 0.0, 0.0))
    # GIVEN a vehicle on the ground, then climbing to 20 m, then to 45 m
    # (50 Hz telemetry: 1 s apart, the middle of each interval would be a stale dropout)
    knots_t, knots_alt = [0, 1_000_000, 2_000_000, 3_000_000, 4_000_000], [0.3, 0.3, 20, 20, 45]
    hist = TelemetryHistory([TelemetrySample(t, 37.0, -6.0, float(np.interp(t, knots_t, knots_alt)),
                                             (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0, 0.0, 0.0)
                             for t in range(0, 4_000_001, 20_000)])
    anchor = GroundAnchor(GroundFrame(Geolocator(GeolocationConfig(), cam, (37.0, -6.0)), hist),
                          65, 87, 4, 2.0)
    # THEN on the ground the image cells serve; in the air the cells are one image cell's
    # footprint at the current height, resized after a large climb
    assert not anchor.update_table(500_000)
    assert anchor.update_table(2_500_000)
    assert abs(anchor.cell_m - 4 * 20.0 / 324.0) < 1e-9 and anchor.resizes == 1
    assert anchor.update_table(4_000_000)
    assert abs(anchor.cell_m - 4 * 45.0 / 324.0) < 1e-9 and anchor.resizes == 2
