"""Config sections of the inputs: run, source, simulator, live camera.

Part of the one config schema: ``payload.config.schema`` re-exports every name.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

from payload.config._loader import check_key_chunk, check_name, check_range, param
from payload.errors import ConfigError
from payload.records import Lighting, MotionLevel


class SourceKind(str, Enum):
    SIM = "sim"
    FILE = "file"
    CAMERA = "camera"


class HangupAction(str, Enum):
    """What ``payload run`` does when its terminal hangs up (SIGHUP: the SSH session to the
    companion computer dropped, the terminal was closed)."""

    STOP = "stop"  # as SIGTERM: stop cleanly, the log finalised
    CONTINUE = "continue"  # keep flying; output to the lost terminal stops


class Pacing(str, Enum):
    """How fast a recorded or simulated stream is delivered."""

    FAST = "fast"  # as fast as the consumer takes it
    REALTIME = "realtime"  # stream time follows wall time
    FACTOR = "factor"  # stream time = speed * wall time


class SliceMode(str, Enum):
    """OpenEB-style slicing of the stream into batches."""

    TIME = "time"  # fixed stream-time span per batch
    COUNT = "count"  # fixed event count per batch
    MIXED = "mixed"  # whichever limit is reached first


@dataclass(frozen=True)
class RunConfig:
    vehicle: str = param("uas1", doc="vehicle name used in zenoh keys and log names")
    duration_s: float = param(0.0, lo=0.0, hi=86400.0,
                              doc="stop after this much stream time; 0 = until the source ends")
    out_dir: str = param("logs", doc="directory for MCAP logs (created if missing)")
    on_hangup: HangupAction = param(
        HangupAction.STOP, doc="stop | continue when the terminal hangs up (SIGHUP); stop "
                               "finalises the log (before: killed, log left unfinished); a "
                               "flight config keeps detecting with continue")

    def __post_init__(self) -> None:
        # part of every zenoh key and of the log's file name: checked here, before anything
        # starts, rather than when the publisher opens
        check_name("run.vehicle", self.vehicle, "/\\*$?#")
        check_key_chunk("run.vehicle", self.vehicle)


@dataclass(frozen=True)
class SourceConfig:
    kind: SourceKind = param(SourceKind.SIM, doc="sim | file | camera")
    path: str = param("", doc="event file for kind=file")
    pacing: Pacing = param(Pacing.FAST, doc="fast for offline runs, realtime to emulate flight")
    speed: float = param(1.0, lo=0.01, hi=1000.0, doc="stream/wall time ratio for pacing=factor")
    slice_mode: SliceMode = param(SliceMode.MIXED, doc="how batches are cut from the stream")
    slice_span_us: int = param(2_000, lo=100, hi=10_000_000,
                               doc="source slice span: the granularity of closed-loop packaging")
    slice_count: int = param(50_000, lo=1, hi=50_000_000,
                             doc="slice event cap: 4 ms at the 12 Mev/s DAVIS346 peak")
    # hi: a TOML integer is int64, and the resolved config is written into the log as TOML
    start_us: int = param(0, lo=0, hi=2**63 - 1,
                          doc="skip events before this stream time (relative to first)")
    max_events: int = param(0, lo=0, hi=2**63 - 1,
                            doc="stop after the timestamp of this many events (the events "
                                "sharing the last one's microsecond are kept, so a batch holds "
                                "every event of its interval); 0 = no limit")
    max_gap_s: float = param(60.0, lo=0.0, hi=1e9,
                             doc="a file whose timestamps jump ahead by more than this is "
                                 "damaged there (a working sensor's noise alone fires "
                                 "thousands of events a second; real files gap <= 61 ms); "
                                 "0 = replay across any gap")
    sim_process: bool = param(True,
                              doc="render the simulator in a child process, so that a second "
                                  "core renders while this one detects (the same stream); "
                                  "false = in the run loop's thread")

    def __post_init__(self) -> None:
        if self.kind is SourceKind.FILE and not self.path:
            raise ConfigError("source.path", "required when source.kind = 'file'")
        if self.kind is SourceKind.CAMERA and self.pacing is Pacing.FACTOR:
            # the sensor sets the pace: held back to a slower factor its events queued
            # without bound (latency and memory growing all flight); rate control and the
            # packager scaled their budgets by a speed the camera does not run at
            raise ConfigError("source.pacing", "a live camera runs at the sensor's own pace: "
                                               "'realtime' or 'fast', not 'factor' (that is "
                                               "for file and simulator replays)")


_SIM_LIGHTINGS = (Lighting.DAY, Lighting.NIGHT, Lighting.DYNAMIC)
_SIM_MOTIONS = (MotionLevel.HOVER, MotionLevel.PATROL, MotionLevel.AGGRESSIVE)


@dataclass(frozen=True)
class SimConfig:
    """Simulated flight over a textured ground plane, with a DVS pixel model.

    Defaults describe a DAVIS346 (18.5 µm pixels) behind a 6 mm lens (fx ≈ 324 px, 56° HFOV)
    at 20 m: 6 cm per pixel, so a person is ~10 px and a car ~70 px across.
    """

    seed: int = param(1, lo=0, hi=2**31 - 1, doc="same seed, same stream")
    duration_s: float = param(10.0, lo=0.01, hi=3600.0, doc="length of the simulated flight")
    width_px: int = param(346, lo=32, hi=1280, doc="DAVIS346 width; up to 1280 (HD sensors)")
    height_px: int = param(260, lo=32, hi=720, doc="DAVIS346 height; up to 720")
    focal_px: float = param(324.0, lo=50.0, hi=5000.0, doc="6 mm lens / 18.5 µm pixel")
    altitude_m: float = param(20.0, lo=2.0, hi=200.0, doc="height above the ground plane")
    tilt_deg: float = param(0.0, lo=0.0, hi=60.0, doc="camera pitch from nadir, forward")
    lighting: Lighting = param(Lighting.DAY, choices=_SIM_LIGHTINGS, doc="day | night | dynamic")
    motion: MotionLevel = param(MotionLevel.HOVER, choices=_SIM_MOTIONS,
                                doc="hover | patrol | aggressive")
    hover_drift_m: float = param(0.3, lo=0.0, hi=10.0,
                                 doc="GPS-hold wander amplitude of a hovering multirotor")
    patrol_speed_mps: float = param(3.0, lo=0.0, hi=20.0, doc="ground speed in patrol motion")
    vibration_hz: float = param(25.0, lo=0.0, hi=400.0,
                                doc="airframe vibration frequency (props, flapping)")
    vibration_amp_deg: float = param(0.05, lo=0.0, hi=5.0,
                                     doc="angular vibration amplitude of the camera")
    n_people: int = param(2, lo=0, hi=6, doc="walking/running intruders")
    n_vehicles: int = param(1, lo=0, hi=6, doc="driving intruders")
    n_distractors: int = param(3, lo=0, hi=20, doc="swaying vegetation patches (not intruders)")
    contrast_on: float = param(0.25, lo=0.01, hi=2.0, doc="ON threshold in log units (DAVIS ~0.2-0.3)")
    contrast_off: float = param(0.25, lo=0.01, hi=2.0, doc="OFF threshold in log units")
    contrast_sigma: float = param(0.03, lo=0.0, hi=0.5,
                                  doc="pixel-to-pixel threshold mismatch (std, log units)")
    refractory_us: int = param(500, lo=0, hi=100_000, doc="per-pixel dead time after an event")
    leak_rate_hz: float = param(0.1, lo=0.0, hi=100.0,
                                doc="ON leak events per pixel (junction leakage)")
    shot_noise_hz: float = param(0.2, lo=0.0, hi=100.0,
                                 doc="day shot-noise events per pixel; night raises it")
    night_shot_noise_hz: float = param(3.5, lo=0.0, hi=100.0,
                                       doc="shot noise per pixel at night (>= 3 Hz measured)")
    hot_pixel_fraction: float = param(1e-4, lo=0.0, hi=0.01, doc="pixels that fire constantly")
    hot_pixel_rate_hz: float = param(200.0, lo=0.0, hi=10_000.0, doc="rate of a hot pixel")
    truth_period_us: int = param(10_000, lo=1_000, hi=1_000_000, doc="ground-truth sample period")
    telemetry_period_us: int = param(20_000, lo=1_000, hi=1_000_000,
                                     doc="telemetry sample period (50 Hz autopilot stream)")
    origin_lat_deg: float = param(37.4109, lo=-90.0, hi=90.0, doc="local ENU origin (Seville)")
    origin_lon_deg: float = param(-6.0016, lo=-180.0, hi=180.0, doc="local ENU origin")
    max_step_px: float = param(0.5, lo=0.05, hi=2.0,
                               doc="adaptive render step: max image motion between renders")
    min_step_us: int = param(200, lo=20, hi=5_000,
                             doc="shortest render step (bounds cost under violent motion)")
    max_step_us: int = param(5_000, lo=500, hi=20_000,
                             doc="longest render step = longest batch (1-5 ms natural span)")
    aggressive_speed_mps: float = param(8.0, lo=0.0, hi=30.0,
                                        doc="ground speed in aggressive motion (fast weave)")
    sun_elevation_deg: float = param(55.0, lo=10.0, hi=90.0,
                                     doc="sun height: a 1.7 m person casts a 1.2 m shadow")
    sun_azimuth_deg: float = param(135.0, lo=0.0, hi=360.0, doc="direction to the sun from North")
    sky_fraction: float = param(0.3, lo=0.05, hi=1.0,
                                doc="share of daylight from the sky: what is left in shadow")
    night_illum_ratio: float = param(1.0 / 300.0, lo=1e-4, hi=0.1,
                                     doc="night light / day light (100-1000x darker)")
    dark_level: float = param(5e-4, lo=0.0, hi=0.1,
                              doc="photodiode dark current, in units of day light on white: "
                                  "compresses log contrast at night (v2e)")
    cutoff_day_hz: float = param(1500.0, lo=1.0, hi=10_000.0,
                                 doc="photoreceptor bandwidth at mid-grey (0.3) in daylight "
                                     "(DVS: kHz at ~1 klux on chip); scales with photocurrent")
    cutoff_min_hz: float = param(3.0, lo=0.1, hi=1000.0,
                                 doc="bandwidth floor in the dark (source-follower limited)")
    flicker_hz: float = param(100.0, lo=1.0, hi=1000.0,
                              doc="lamp flicker: 100 Hz on 50 Hz mains (120 on 60 Hz)")
    flicker_depth: float = param(0.6, lo=0.0, hi=1.0,
                                 doc="flicker modulation depth (cheap LED/sodium lamps: 0.3-1)")
    n_searchlights: int = param(2, lo=0, hi=8, doc="sweeping light spots in dynamic lighting")
    n_flicker_lamps: int = param(1, lo=0, hi=8, doc="flickering lamp pools in dynamic lighting")
    visible_fraction: float = param(0.5, lo=0.01, hi=1.0,
                                    doc="truth visible flag: share of the box inside the image")
    occluded_fraction_max: float = param(0.5, lo=0.0, hi=1.0,
                                         doc="truth visible flag: at most this share of the "
                                             "target's top is hidden under a tree crown (a "
                                             "walker under a crown makes no events of its own)")
    ground_texel_m: float = param(0.04, lo=0.005, hi=0.5,
                                  doc="ground texture resolution: finer than the 6 cm pixel")
    ground_tile_px: int = param(2048, lo=256, hi=8192,
                                doc="ground tile side in texels (power of 2; 82 m at 4 cm)")
    imu_rate_hz: float = param(1000.0, lo=0.0, hi=10_000.0,
                               doc="camera IMU sample rate (DAVIS346's MPU-6500 at 1 kHz); "
                                   "0 = no IMU samples")
    imu_gyro_noise_rad_s: float = param(
        0.0039, lo=0.0, hi=1.0,
        doc="gyro white noise, std per sample: MPU-6500 0.01 °/s/√Hz x √(500 Hz, Nyquist "
            "at 1 kHz) = 0.22 °/s; scale by √(rate / 1 kHz) at another rate")
    imu_accel_noise_mps2: float = param(
        0.066, lo=0.0, hi=10.0,
        doc="accelerometer white noise, std per sample: MPU-6500 300 µg/√Hz x √(500 Hz) "
            "= 6.7 mg; scale by √(rate / 1 kHz) at another rate")
    imu_gyro_bias_rad_s: float = param(
        0.0087, lo=0.0, hi=1.0,
        doc="gyro bias per axis, constant, uniform in ± this, drawn once per seed: 0.5 °/s, "
            "an MPU-6500 after an at-rest calibration (uncalibrated zero-rate tolerance ±5 °/s)")

    def __post_init__(self) -> None:
        # The enums also label recordings that do not say ("unknown", a "static" camera),
        # which the simulator does not render: "unknown" lighting rendered a night and
        # "static" motion a hover, labelled otherwise in the log and the scores. A file or
        # --set is refused in build (the fields' choices); this is for SimConfig(...) in
        # code, whose text (SimConfig(lighting="dynamic"), docs/simulator.md) was kept as
        # is, and the scene, testing `is Lighting.DYNAMIC`, rendered a plain night.
        for name, rendered in (("lighting", _SIM_LIGHTINGS), ("motion", _SIM_MOTIONS)):
            value = getattr(self, name)
            if value not in rendered:
                raise ConfigError(f"sim.{name}", f"must be one of "
                                                 f"{[m.value for m in rendered]}, got {value!r}")
            object.__setattr__(self, name, type(rendered[0])(value))
        check_range("sim.n_people + sim.n_vehicles", self.n_people + self.n_vehicles, 0, 6)
        if self.ground_tile_px & (self.ground_tile_px - 1):
            raise ConfigError("sim.ground_tile_px", f"must be a power of 2, got {self.ground_tile_px}")
        if self.min_step_us > self.max_step_us:
            raise ConfigError("sim.min_step_us",
                              f"must be <= sim.max_step_us ({self.max_step_us}), "
                              f"got {self.min_step_us}")


class NoiseFilterKind(str, Enum):
    """Software noise filter applied to live camera events (dv-processing)."""

    NONE = "none"
    BACKGROUND_ACTIVITY = "background_activity"  # drop events with no recent neighbour
    FAST_DECAY = "fast_decay"  # neighbourhood activity with exponential decay


@dataclass(frozen=True)
class CameraConfig:
    """Live DAVIS346 / DVXplorer through dv-processing. Bias values of -1 keep the device
    default (libcaer's defaults suit indoor use; configs/davis346_drone.toml sets outdoor ones)."""

    serial: str = param("", doc="open this serial number; empty = first camera discovered")
    bias_diff_coarse: int = param(-1, lo=-1, hi=7, doc="DAVIS346 DiffBn coarse: contrast reference")
    bias_diff_fine: int = param(-1, lo=-1, hi=255, doc="DAVIS346 DiffBn fine")
    bias_on_coarse: int = param(-1, lo=-1, hi=7,
                                doc="DAVIS346 OnBn coarse: higher = fewer ON events (less noise)")
    bias_on_fine: int = param(-1, lo=-1, hi=255, doc="DAVIS346 OnBn fine")
    bias_off_coarse: int = param(-1, lo=-1, hi=7,
                                 doc="DAVIS346 OffBn coarse: lower = fewer OFF events")
    bias_off_fine: int = param(-1, lo=-1, hi=255, doc="DAVIS346 OffBn fine")
    bias_refr_coarse: int = param(-1, lo=-1, hi=7, doc="DAVIS346 RefrBp coarse: pixel dead time")
    bias_refr_fine: int = param(-1, lo=-1, hi=255, doc="DAVIS346 RefrBp fine")
    hw_background_activity_us: int = param(
        0, lo=0, hi=1_000_000,
        doc="DAVIS on-chip background-activity filter window (250 µs steps); 0 = leave "
            "the device's own setting (not set, so not necessarily off)")
    hw_refractory_us: int = param(
        0, lo=0, hi=1_000_000,
        doc="DAVIS on-chip refractory filter (250 µs steps); 0 = leave the device's own setting")
    dvx_contrast_on: int = param(-1, lo=-1, hi=255,
                                 doc="DVXplorer ON contrast threshold; -1 = device default")
    dvx_contrast_off: int = param(-1, lo=-1, hi=255,
                                  doc="DVXplorer OFF contrast threshold; -1 = device default")
    noise_filter: NoiseFilterKind = param(
        NoiseFilterKind.NONE, doc="software filter; the APM stage already rejects most noise")
    noise_filter_window_us: int = param(
        2_000, lo=100, hi=1_000_000,
        doc="background-activity window / fast-decay half-life (dv default 2 ms)")
    poll_sleep_s: float = param(0.0005, lo=0.0, hi=0.1,
                                doc="sleep when no packet is ready (USB packets come every ~1 ms)")
    stall_timeout_s: float = param(
        0.0, lo=0.0, hi=60.0,
        doc="no events for this long = disconnected; 0 = off (a dark, still scene is quiet)")
    idle_tick_s: float = param(
        0.02, lo=0.0, hi=1.0,
        doc="a camera giving no events (a still night scene, a lens cap, on-chip filters "
            "removing all) moves stream time on this often with an empty batch, so the last "
            "events' package closes, tracks coast and health ticks; 20 ms: not longer than "
            "the longest package (packaging.max_span_us, 33 ms) and more often than the "
            "zenoh lists (30 Hz) and MAVLink's image status (10 Hz); 0 = off")
    idle_margin_s: float = param(
        0.05, lo=0.0, hi=1.0,
        doc="those empty batches end this far behind the device's clock: a lone event reaches "
            "the host up to ~45 ms late (libcaer's 10 ms packets, a quiet sensor's 32.8 ms "
            "timestamp wraps, USB); one older than a batch's end is dropped (stale_after_idle)")
    reconnect_initial_s: float = param(0.5, lo=0.01, hi=60.0,
                                       doc="first re-open delay after a disconnect")
    reconnect_max_s: float = param(8.0, lo=0.01, hi=600.0,
                                   doc="back-off ceiling: doubling delays stop here")
    reconnect_max_attempts: int = param(0, lo=0, hi=1_000_000,
                                        doc="give up after this many failed re-opens; 0 = never")

    def __post_init__(self) -> None:
        # a DAVIS bias is one coarse/fine pair: half of it cannot be set, and the camera
        # then ran on the device default while the config said otherwise
        for name in ("diff", "on", "off", "refr"):
            coarse, fine = getattr(self, f"bias_{name}_coarse"), getattr(self, f"bias_{name}_fine")
            if (coarse < 0) != (fine < 0):
                unset = f"bias_{name}_fine" if fine < 0 else f"bias_{name}_coarse"
                raise ConfigError(f"camera.{unset}", "a bias is set as a coarse/fine pair: set "
                                  f"both camera.bias_{name}_coarse and camera.bias_{name}_fine, "
                                  "or neither (-1, the device default)")
        # the ceiling of the doubling delays: a first delay above it would wait longer
        if self.reconnect_initial_s > self.reconnect_max_s:
            raise ConfigError("camera.reconnect_initial_s",
                              f"must be <= camera.reconnect_max_s ({self.reconnect_max_s}), "
                              f"got {self.reconnect_initial_s}")
