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


def _hover_then_step_east(cam, alt_m: float, step_m: float, t_step_us: int, t_end_us: int):
    """A nadir camera hovering at the origin, moving ``step_m`` east in 0.1 s from
    ``t_step_us``: its GroundFrame (50 Hz telemetry) and east position (m) at a time."""
    from payload.clustering.ground import GroundFrame
    from payload.config.schema import GeolocationConfig
    from payload.geodesy import enu_to_latlon
    from payload.geolocation import Geolocator, TelemetryHistory
    from payload.records import TelemetrySample

    origin = (37.0, -6.0)

    def east_at(t):
        return np.interp(t, [0, t_step_us, t_step_us + 100_000], [0.0, 0.0, step_m])

    tel = []
    for t in range(0, t_end_us + 20_001, 20_000):
        e = float(east_at(t))
        lat, lon = enu_to_latlon(e, 0.0, *origin)
        tel.append(TelemetrySample(t, lat, lon, alt_m, (e, 0.0, alt_m), (0.0, 0.0, 0.0), 0.0,
                                   0.0, 0.0))
    frame = GroundFrame(Geolocator(GeolocationConfig(), cam, origin), TelemetryHistory(tel))
    return frame, east_at


def test_priority_map_uses_the_ground_bar_the_kernel_applies():
    from payload.apm import ApmFilter
    from payload.config.schema import ApmConfig
    from payload.events import EventBatch, Sensor, make_events
    from payload.records import CameraModel

    # GIVEN a nadir camera at 20 m (1 px = 0.31 m, a 4 px cell = one 1.25 m ground cell)
    # over a static ground patch of 8x8 px firing 300 Hz/px, plus 1 Hz/px noise; after
    # 1.5 s of hover (both averages learn the patch) the camera steps 2.5 m east, so the
    # patch moves 8 px (2 cells) west in the image, into cells whose own average is low
    # while the patch's ground cells have learnt it
    w, h, alt, t_step, dur = 64, 48, 20.0, 1_500_000, 1_750_000
    cam = CameraModel(w, h, 64.0, 64.0, 31.0, 23.0)  # cells centred off the ground borders
    m_per_px = alt / 64.0
    frame, east_at = _hover_then_step_east(cam, alt, 8 * m_per_px, t_step, dur)
    rng = np.random.default_rng(3)
    n = int(300 * 64 * dur * 1e-6)
    t = np.sort(rng.integers(0, dur, n))
    x = 24 + rng.integers(0, 8, n) - np.rint(east_at(t) / m_per_px).astype(int)
    y = 16 + rng.integers(0, 8, n)
    nn = int(1.0 * w * h * dur * 1e-6)
    t = np.r_[t, rng.integers(0, dur, nn)]
    x = np.r_[x, rng.integers(0, w, nn)]
    y = np.r_[y, rng.integers(0, h, nn)]
    patch = np.r_[np.ones(n, bool), np.zeros(nn, bool)]
    o = np.argsort(t, kind="stable")
    ev, patch = make_events(t[o], x[o], y[o], np.zeros(t.size)), patch[o]
    sensor = Sensor(w, h)
    f = ApmFilter(ApmConfig(), sensor, frame)
    keep = []
    for b0 in range(0, dur, 10_000):
        sel = (ev["t"] >= b0) & (ev["t"] < b0 + 10_000)
        keep.append(f.mask(EventBatch(ev[sel], sensor, b0, b0 + 10_000)).copy())
    kept = np.concatenate(keep)
    # WHEN the priority map is read at the end
    pm = f.priority_map()
    # THEN the kernel drops the patch at its new place (its ground cells' average is the
    # bar there), and the map says the same: the patch's new cells (rows 4-5, column 4,
    # whose own windows never held the patch) are below omega, not salient as their
    # image-cell average alone would make them (0.83)
    assert f.on_ground
    late = (ev["t"] >= t_step + 200_000) & patch
    assert late.sum() > 500 and kept[late].mean() < 0.02
    assert f.stationary_map()[4:6, 4].max() < 0.2 * f.stationary_map()[4:6, 6].min()
    assert pm[4:6, 4].max() < ApmConfig().omega


def test_a_partial_last_cell_is_put_on_the_ground_at_its_pixels():
    from payload.apm.ground import GroundAnchor
    from payload.records import CameraModel

    # GIVEN a 346 px wide sensor (86.5 cells of 4 px: the last column of cells holds pixels
    # 344-345 only), nadir at 20 m, ground cells one cell's footprint (4 px) wide, the
    # principal point placed so that pixel 346 (the map's edge) and 345 (the centre of the
    # last cell's pixels) lie in different ground cells
    cam = CameraModel(346, 260, 324.0, 324.0, 173.5, 130.5)
    frame, _ = _hover_then_step_east(cam, 20.0, 0.0, 10**9, 100_000)
    anchor = GroundAnchor(frame, 65, 87, 4, 2.0, 346, 260)
    assert anchor.update_table(50_000)
    # THEN every image cell's ground cell is the one under the centre of its pixels on the
    # sensor: (4c + 2, 4r + 2) inside, u = 345 for the last column
    geo = frame.geolocator
    pose = frame.history.pose_at(50_000)
    u = np.minimum(np.arange(87) * 4 + 2.0, 345.0)
    v = np.arange(65) * 4 + 2.0
    for r in (0, 32, 64):
        for c in (0, 43, 85, 86):
            e, nn = geo.ground_point(u[c], v[r], pose, 0.0)
            gx, gy = int(np.floor(e / anchor.cell_m)), int(np.floor(nn / anchor.cell_m))
            assert anchor.key[r * 87 + c] == gx * 4294967296 + gy, (r, c)
