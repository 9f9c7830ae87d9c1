"""THE configuration schema: one frozen dataclass per section, validated on construction.

Every threshold lives here with the reason for its default (``doc=``). ``configs/*.toml``
files give only the values that differ from these defaults; the resolved tree is written into
every MCAP log. Later stages add their section here and to :class:`PayloadConfig`.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

from payload.config._loader import check_range, param, section
from payload.errors import ConfigError
from payload.records import Lighting, MotionLevel


class SourceKind(str, Enum):
    SIM = "sim"
    FILE = "file"
    CAMERA = "camera"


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


class Compression(str, Enum):
    NONE = "none"
    LZ4 = "lz4"
    ZSTD = "zstd"


class FrameFormat(str, Enum):
    """How the recorder stores event frames handed over as arrays."""

    JPEG = "jpeg"  # foxglove.CompressedImage
    PNG = "png"  # foxglove.CompressedImage, lossless
    RAW = "raw"  # foxglove.RawImage rgb8/mono8


@dataclass(frozen=True)
class RunConfig:
    vehicle: str = param("uas1", doc="vehicle name used in zenoh keys and log names")
    duration_s: float = param(0.0, lo=0.0, hi=86400.0,
                              doc="stop after this much stream time; 0 = until the source ends")
    out_dir: str = param("logs", doc="directory for MCAP logs (created if missing)")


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
    start_us: int = param(0, lo=0, doc="skip events before this stream time (relative to first)")
    max_events: int = param(0, lo=0, doc="stop after this many events; 0 = no limit")

    def __post_init__(self) -> None:
        if self.kind is SourceKind.FILE and not self.path:
            raise ConfigError("source.path", "required when source.kind = 'file'")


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
    lighting: Lighting = param(Lighting.DAY, doc="day | night | dynamic")
    motion: MotionLevel = param(MotionLevel.HOVER, doc="hover | patrol | aggressive")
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
    ground_texel_m: float = param(0.04, lo=0.005, hi=0.5,
                                  doc="ground texture resolution: finer than the 6 cm pixel")
    ground_tile_px: int = param(2048, lo=256, hi=8192,
                                doc="ground tile side in texels (power of 2; 82 m at 4 cm)")

    def __post_init__(self) -> None:
        check_range("sim.n_people + sim.n_vehicles", self.n_people + self.n_vehicles, 0, 6)
        if self.ground_tile_px & (self.ground_tile_px - 1):
            raise ConfigError("sim.ground_tile_px", f"must be a power of 2, got {self.ground_tile_px}")
        if self.min_step_us > self.max_step_us:
            raise ConfigError("sim.min_step_us", "must not exceed sim.max_step_us")


@dataclass(frozen=True)
class RateConfig:
    """Event rate computation and control (paper IV-A)."""

    window_us: int = param(100_000, lo=1_000, hi=10_000_000,
                           doc="sliding window of the rate meter; 100 ms follows bursts")
    control: bool = param(True, doc="random discard when a deadline exists (live/paced)")
    target_load: float = param(0.8, lo=0.05, hi=1.0,
                               doc="CPU share of real time the pipeline may use; 20 % headroom "
                                   "absorbs bursts and the sinks")
    max_discard: float = param(0.9, lo=0.0, hi=0.99,
                               doc="never discard more; beyond 0.2 accuracy drops (paper), "
                                   "so > 0.2 is flagged degraded in health")
    smoothing: float = param(0.3, lo=0.01, hi=1.0, doc="EMA weight of the newest package")
    discard_seed: int = param(12345, lo=0, doc="discard RNG seed: reproducible replays")


class PackagingMode(str, Enum):
    CLOSED_LOOP = "closed_loop"  # span follows the time spent on the last packages (paper)
    FIXED = "fixed"  # constant span: deterministic offline runs and tests


@dataclass(frozen=True)
class PackagingConfig:
    """Closed-loop event packaging (paper IV-A)."""

    mode: PackagingMode = param(PackagingMode.CLOSED_LOOP, doc="closed_loop | fixed")
    fixed_span_us: int = param(10_000, lo=100, hi=1_000_000, doc="span in fixed mode")
    min_span_us: int = param(2_000, lo=100, hi=1_000_000,
                             doc="floor: per-package overhead dominates below ~2 ms")
    max_span_us: int = param(33_000, lo=1_000, hi=1_000_000,
                             doc="ceiling: one 30 fps operator frame; bounds detection latency")
    max_events: int = param(400_000, lo=1_000, hi=50_000_000,
                            doc="count ceiling: 33 ms at the 12 Mev/s DAVIS346 peak")
    history: int = param(4, lo=1, hi=100, doc="packages averaged for the span (the 'last packages')")

    def __post_init__(self) -> None:
        if self.min_span_us > self.max_span_us:
            raise ConfigError("packaging.min_span_us",
                              f"must be <= packaging.max_span_us ({self.max_span_us})")


@dataclass(frozen=True)
class RecorderConfig:
    enabled: bool = param(True, doc="write an MCAP log")
    record_events: bool = param(True, doc="log raw events (big: 8 B/event)")
    compression: Compression = param(Compression.LZ4, doc="lz4 keeps up with 12 Mev/s; zstd is smaller")
    zstd_level: int = param(1, lo=1, hi=19,
                            doc="zstd level 1 compresses ~95 Mev/s for 2 % more bytes than "
                                "the library's level 3 (~30 Mev/s, below the 25 Mev/s budget)")
    chunk_size_bytes: int = param(4 * 1024 * 1024, lo=64 * 1024, hi=256 * 1024 * 1024,
                                  doc="MCAP chunk size; a crash loses at most one chunk")
    queue_max_items: int = param(256, lo=1, hi=100_000,
                                 doc="bounded queue to the writer thread; full = counted drop")
    stats_period_s: float = param(1.0, lo=0.1, hi=60.0, doc="stage counters period")
    flush_period_s: float = param(0.5, lo=0.05, hi=60.0,
                                  doc="close the chunk being built at least this often (wall "
                                      "s): a kill -9 then loses at most this much plus the "
                                      "queue; 0.5 s keeps the promised 1 s with margin")
    rotate_bytes: int = param(0, lo=0, hi=2**50,
                              doc="start the next file <stem>_NNN.mcap once the current one "
                                  "holds this many bytes (0 = off); FAT32 cards stop at 4 GiB")
    rotate_s: float = param(0.0, lo=0.0, hi=86_400.0,
                            doc="start the next file after this much stream time (0 = off), "
                                "so a long flight gives files one can copy and open quickly")
    frame_format: FrameFormat = param(FrameFormat.JPEG,
                                      doc="event frames given as arrays: jpeg (~15 kB at 346x260),"
                                          " png (lossless) or raw rgb8 (270 kB, ~8 MB/s at 30 fps)")
    frame_jpeg_quality: int = param(80, lo=10, hi=100,
                                    doc="JPEG quality of event frames; 80 keeps 1-px events visible")

    def __post_init__(self) -> None:
        if self.rotate_bytes and self.rotate_bytes < self.chunk_size_bytes:
            raise ConfigError("recorder.rotate_bytes", f"must be 0 (off) or at least "
                              f"recorder.chunk_size_bytes ({self.chunk_size_bytes})")


@dataclass(frozen=True)
class ClusterConfig:
    """Event clustering (grvc_e_clustering, seed 002 IV-C) and the detections it publishes.

    Pixel sizes are for the default DAVIS346 behind a 6 mm lens at 20-30 m (6-9 cm/px): a
    person is ~10 px, a car ~70 px. Scale the ``*_px`` values with the focal length.
    """

    window_events: int = param(800, lo=16, hi=200_000,
                               doc="count window of the reference code: the last N events are members")
    window_span_us: int = param(100_000, lo=1_000, hi=10_000_000,
                                doc="members also leave after this age: a walker (25 px/s) smears 2.5 px")
    radius_px: float = param(20.0, lo=1.0, hi=500.0,
                             doc="Manhattan join radius (reference 20 px: two person widths)")
    kappa: int = param(1, lo=0, hi=64,
                       doc="random member events tested when the centre is too far (reference 1)")
    sample_size: int = param(16, lo=1, hi=1024,
                             doc="recent members per cluster that kappa samples are drawn from")
    centre_alpha: float = param(0.9, lo=0.0, hi=1.0,
                                doc="weight the old centre keeps: mu <- a mu + (1-a) x, ~10-event mean")
    cluster_timeout_us: int = param(50_000, lo=1_000, hi=10_000_000,
                                    doc="a moving target fires every few ms even at night; 50 ms of "
                                        "silence means it stopped or left, so the cluster expires")
    max_clusters: int = param(256, lo=4, hi=65_536,
                              doc="fixed capacity; events that would open one more are counted drops")
    min_events: int = param(15, lo=1, hi=100_000,
                            doc="members needed to publish (reference 15; a 10 px person gives more)")
    min_corner_tracks: int = param(1, lo=0, hi=1_000,
                                   doc="the paper drops clusters with too few corner tracks; 0 = off")
    corner_margin_px: float = param(5.0, lo=0.0, hi=200.0,
                                    doc="corner tracks count if inside the box dilated by this much")
    corner_max_age_us: int = param(100_000, lo=1_000, hi=10_000_000,
                                   doc="a corner track older than this no longer supports a cluster")


@dataclass(frozen=True)
class DetectionGateConfig:
    """Clusters -> merged, persistent detections (seed 002 IV-C/D); ``payload.clustering.gate``.

    Sizes in px for the default DAVIS346 behind a 6 mm lens at 20 m (6 cm/px); times in µs.
    """

    merge_gap_px: float = param(4.0, lo=0.0, hi=200.0,
                                doc="cluster boxes closer than this are one object: the 20 px "
                                    "join radius splits a 70 px car along its contour")
    min_corner_tracks: int = param(3, lo=0, hi=1_000,
                                   doc="an object's contour holds several corners (median 6 on "
                                       "simulated intruders), a noise blob or leaf edge 1-2")
    corner_margin_px: float = param(5.0, lo=0.0, hi=200.0,
                                    doc="corner tracks count if inside the box dilated by this")
    corner_max_age_us: int = param(100_000, lo=1_000, hi=10_000_000,
                                   doc="an older corner track no longer supports an object")
    assoc_margin_px: float = param(8.0, lo=0.0, hi=200.0,
                                   doc="image motion allowed between packages: a 12 m/s car "
                                       "moves 6.6 px in 33 ms at 6 cm/px")
    object_timeout_us: int = param(150_000, lo=1_000, hi=10_000_000,
                                   doc="an object unseen this long is forgotten (a slow walker "
                                       "at night fires every few tens of ms)")
    min_persistence_us: int = param(100_000, lo=0, hi=10_000_000,
                                    doc="seen this long before it is reported: noise, flicker "
                                        "and vibration clusters live for tens of ms")
    min_hits: int = param(3, lo=1, hi=10_000, doc="packages that saw the object before it is reported")
    support_window_us: int = param(0, lo=0, hi=10_000_000,
                                   doc="corner tracks and events accumulated over the object's "
                                       "last this-much history (0 = per package): a 7x9 px person "
                                       "holds < 3 live tracks per package but more over 200-300 "
                                       "ms; off: vegetation accumulates as fast (docs/detection.md)")
    min_support_events: int = param(0, lo=0, hi=10_000_000,
                                    doc="events accumulated over support_window_us needed as "
                                        "well (0 = off): the clusterer's min_events already "
                                        "bounds each package")
    hold_us: int = param(0, lo=0, hi=10_000_000,
                         doc="a confirmed object without support is still reported (its "
                             "constant-velocity predicted box) this long, like a tracker "
                             "coasting (0 = off): 100 ms lifts night recall on 4 s but costs "
                             "day and night precision on 10 s (docs/detection.md)")
    min_travel_px: float = param(0.0, lo=0.0, hi=1_000.0,
                                 doc="centroid travel from where first seen before it is "
                                     "reported: intruders translate, vegetation sways in place")
    max_size_m: float = param(6.0, lo=0.0, hi=1_000.0,
                              doc="larger box side on the ground above which a group is no "
                                  "intruder (a car is <= ~6 m with its shadow): light pools, "
                                  "flicker regions, swept texture; 0 = off")
    altitude_m: float = param(20.0, lo=1.0, hi=1_000.0,
                              doc="mission height above ground, with focal_px it converts "
                                  "max_size_m to pixels (nadir camera)")
    focal_px: float = param(324.0, lo=10.0, hi=10_000.0,
                            doc="lens focal length in pixels (DAVIS346 + 6 mm: 324)")


@dataclass(frozen=True)
class ScoringConfig:
    """Offline detection scoring in fixed windows (docs/scoring.md states the rule)."""

    window_us: int = param(33_000, lo=1_000, hi=10_000_000,
                           doc="one window per 30 fps frame, as in seed 000's evaluation")
    iou_min: float = param(0.3, lo=0.0, hi=1.0,
                           doc="event boxes hug contours, so a loose IoU; centre rule covers the rest")
    centre_margin_px: float = param(5.0, lo=0.0, hi=200.0,
                                    doc="a detection centre inside the truth box dilated by this matches")
    visible_fraction_min: float = param(0.5, lo=0.0, hi=1.0,
                                        doc="a target must be visible in this fraction of a window's "
                                            "truth samples to be scored; otherwise don't-care")
    dedup_cluster_id: bool = param(True,
                                   doc="keep only the latest detection per cluster id in a window")


@dataclass(frozen=True)
class EvaluationConfig:
    """Offline evaluation beyond detection counts (``payload.evaluation``, docs/evaluation/)."""

    track_max_lag_us: int = param(50_000, lo=0, hi=10_000_000,
                                  doc="a track list older than this at a truth time counts as no "
                                      "output: 5 packages of 10 ms, tracks are logged per package")
    mot_min_iou: float = param(0.3, lo=0.01, hi=1.0,
                               doc="MOTA/IDF1 match threshold; same loose IoU as detection scoring "
                                   "since event boxes hug moving contours")
    error_bound_m: float = param(1.0, lo=0.01, hi=100.0,
                                 doc="seed 000's 'tracking accuracy under a physical bound': a "
                                     "geolocated track within 1 m (a person's stride) is accurate")
    pr_steps: int = param(20, lo=2, hi=200,
                          doc="detection-score thresholds of the precision-recall curve (0..1)")


@dataclass(frozen=True)
class NoiseFilterConfig:
    """Background-activity noise filter ahead of the APM (``payload.noisefilter``)."""

    enabled: bool = param(True, doc="false passes every event (ablation; issue 7 baseline off)")
    window_us: int = param(10_000, lo=100, hi=1_000_000,
                           doc="shot noise at 3.5 Hz/px (night) has a 3x3 neighbour within 10 ms "
                               "with p ~ 0.24 (measured 0.3), a night walker's sparse edge "
                               "keeps 76-82 % (5 ms: 55-61 %)")
    min_support: int = param(1, lo=1, hi=8,
                             doc="neighbours (of 8) that must have fired within window_us")


@dataclass(frozen=True)
class ApmConfig:
    """Attention priority map filter (seed 002 IV-B); docs/detection.md states the model.

    Omega is a decayed event count over a (2r+1)^2-cell window, normalised against the scene-wide
    mean and an absolute noise floor: ``W / (W + gain * mean(W) + floor)`` in [0, 1).
    """

    enabled: bool = param(True, doc="false passes every event (for ablation runs)")
    cell_px: int = param(4, lo=1, hi=64,
                         doc="coarse map cell; 4 px keeps a 10 px person in >= 2x2 cells")
    window_cells: int = param(1, lo=0, hi=8,
                              doc="window radius in cells: 3x3 cells = 12 px, a person's size")
    decay_us: int = param(30_000, lo=1_000, hi=2_000_000,
                          doc="exponential memory; 30 ms spans one 25-40 Hz vibration cycle")
    omega: float = param(0.5, lo=0.0, hi=1.0,
                         doc="keep when Omega > omega; 0.5 = window count above the expected count")
    background_gain: float = param(1.5, lo=0.0, hi=1000.0,
                                   doc="ego-motion background fires everywhere; a target must be "
                                       "this many times denser than the scene mean")
    floor_hz_per_px: float = param(1.0, lo=0.0, hi=10_000.0,
                                   doc="absolute floor so a quiet scene's noise (0.3 Hz/px day, "
                                       "3.5 night) never passes just because nothing else fires")
    stationary_gain: float = param(2.0, lo=0.0, hi=1000.0,
                                   doc="vibration/hover fire the same texture edges again and "
                                       "again: a cell must beat this times its own slow average "
                                       "(the bar is the larger of this and the scene term)")
    stationary_us: int = param(2_000_000, lo=10_000, hi=100_000_000,
                               doc="slow average time constant; >> a walker's 0.5-1 s dwell "
                                   "in one window, so intruders are not learnt as background")


class CornerMethod(str, Enum):
    EFAST = "efast"  # Mueggler et al. 2017, the paper's choice
    ARC_STAR = "arc_star"  # Alzugaray & Chli 2018, ~6x cheaper


@dataclass(frozen=True)
class CornerConfig:
    """Event corner detection on the APM-kept events (seed 002 IV-C)."""

    method: CornerMethod = param(CornerMethod.EFAST, doc="efast | arc_star")
    refractory_us: int = param(50_000, lo=0, hi=1_000_000,
                               doc="Arc* filter: repeated same-polarity spikes within 50 ms "
                                   "(reference value) do not update the SAE; µs, not px")
    accept_majority_arcs: bool = param(True,
                                       doc="Arc* also accepts newest arcs of 10-13/12-16 elements "
                                           "(reference default): better repeatability")


@dataclass(frozen=True)
class CornerTrackConfig:
    """Corner tracks as in grvc_ef_tracker (seed 002 IV-C): noisy corners removed."""

    buffer_size: int = param(200, lo=2, hi=100_000,
                             doc="FIFO of the last N corners; its oldest time is the 'recent' limit")
    min_neighbours: int = param(1, lo=0, hi=8,
                                doc="a corner is kept when more than this many other pixels of its "
                                    "3x3 patch had a corner since the oldest buffered one (ref 1)")
    window_px: int = param(10, lo=1, hi=200,
                           doc="search window: tracks within window_px/2 (Euclidean) match")
    split_polarity: bool = param(True, doc="track ON and OFF corners separately, as the paper does")
    max_age_us: int = param(200_000, lo=1_000, hi=100_000_000,
                            doc="tracks not updated for this long are expired at batch end (the "
                                "reference keeps them until the next accepted corner)")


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
        doc="DAVIS on-chip background-activity filter window (250 µs steps); 0 = off")
    hw_refractory_us: int = param(
        0, lo=0, hi=1_000_000, doc="DAVIS on-chip refractory filter (250 µs steps); 0 = off")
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
    reconnect_initial_s: float = param(0.5, lo=0.01, hi=60.0,
                                       doc="first re-open delay after a disconnect")
    reconnect_max_s: float = param(8.0, lo=0.01, hi=600.0,
                                   doc="back-off ceiling: doubling delays stop here")
    reconnect_max_attempts: int = param(0, lo=0, hi=1_000_000,
                                        doc="give up after this many failed re-opens; 0 = never")


@dataclass(frozen=True)
class TrackingConfig:
    """Multi-target Kalman tracker (issue 5): noise model, gating, lifecycle.

    Pixel values are for the default DAVIS346 + 6 mm lens at 20-30 m (6-9 cm/px): a walker
    moves ~25 px/s, a car up to ~150 px/s. "Updates" are tracker calls (one per package).
    """

    q_accel_px_s2: float = param(100.0, lo=0.1, hi=100_000.0,
                                 doc="white-acceleration std: a walker's 1-2 m/s^2 turns are "
                                     "16-33 px/s^2, plus image acceleration from patrol turns "
                                     "and vibration the CV model cannot separate")
    r_floor_px: float = param(1.0, lo=0.01, hi=100.0,
                              doc="centroid noise floor: pixel quantisation of a few-px cluster")
    r_box_fraction: float = param(0.15, lo=0.0, hi=2.0,
                                  doc="centroid wanders by ~1/6 of the box as parts of the "
                                      "target fire (legs, shadow edge)")
    init_speed_sigma_px_s: float = param(100.0, lo=0.1, hi=10_000.0,
                                         doc="unknown initial speed: a car at 6 m/s is "
                                             "~100 px/s at 6 cm/px")
    gate_probability: float = param(0.999, lo=0.5, hi=0.999999,
                                    doc="chi-square(2) gate keeps a true detection this often "
                                        "(0.999 -> d2 <= 13.8)")
    confirm_hits: int = param(5, lo=1, hi=100,
                              doc="M of N: with 5 random detections per update over a DAVIS346 "
                                  "image a clutter hit in one fresh gate has p ~ 2 %, so 5 of 8 "
                                  "confirms clutter with p ~ 1e-5 per tentative track")
    confirm_window: int = param(8, lo=1, hi=1000,
                                doc="N updates a tentative track has to collect its M hits; "
                                    "then it is deleted (tentative_expired)")
    coast_after_us: int = param(100_000, lo=1_000, hi=10_000_000,
                                doc="a confirmed track without a hit for this long coasts; "
                                    "the clusterer republishes a live target every package")
    coast_timeout_us: int = param(1_000_000, lo=10_000, hi=60_000_000,
                                  doc="coasting tracks are deleted after this long unsupported: "
                                      "a walker hidden 1 s moves ~1.5 m, the predicted gate "
                                      "(q t^2/2 = 50 px) still separates most targets")
    exit_margin_px: float = param(0.0, lo=-100.0, hi=1000.0,
                                  doc="delete a track whose predicted centre is this far "
                                      "outside the image (left_image)")
    max_tracks: int = param(64, lo=1, hi=10_000,
                            doc="capacity; births beyond it are counted drops (track_capacity)")
    birth_min_score: float = param(0.0, lo=0.0, hi=1.0,
                                   doc="detections below this score update tracks but never "
                                       "start one")

    def __post_init__(self) -> None:
        if self.confirm_hits > self.confirm_window:
            raise ConfigError("tracking.confirm_hits",
                              f"must be <= tracking.confirm_window ({self.confirm_window})")
        if self.coast_after_us > self.coast_timeout_us:
            raise ConfigError("tracking.coast_after_us",
                              f"must be <= tracking.coast_timeout_us ({self.coast_timeout_us})")


@dataclass(frozen=True)
class TrackCheckConfig:
    """Tracking checker (seed 000): event support of each confirmed track, every package."""

    enabled: bool = param(True, doc="false keeps every confirmed track healthy (ablation)")
    margin_px: float = param(4.0, lo=0.0, hi=200.0,
                             doc="count events in the predicted box dilated by this: the box "
                                 "lags the target by up to one package of motion")
    rate_alpha: float = param(0.1, lo=0.001, hi=1.0,
                              doc="EMA weight of the newest judged window in the expected "
                                  "event rate; ~10 windows of memory")
    min_ratio: float = param(0.2, lo=0.0, hi=1.0,
                             doc="fail when the window has fewer than this share of the "
                                 "expected events: a target at 1/5 of its own usual rate has "
                                 "stopped or was lost")
    min_expected_events: float = param(20.0, lo=1.0, hi=1e6,
                                       doc="accumulate packages until 20 events are expected: "
                                           "a Poisson count of 20 falls below 4 with p < 1e-4")
    warmup_us: int = param(50_000, lo=0, hi=10_000_000,
                           doc="learn the expected rate this long after confirmation before "
                               "judging")


@dataclass(frozen=True)
class GeolocationConfig:
    """Ray to ground plane geolocation and its 95 % horizontal accuracy (issue 5 item 4).

    Sigma defaults describe a small multirotor with GNSS (no RTK), EKF attitude and a
    factory-calibrated camera mount; simulator runs with exact telemetry can set them lower.
    """

    target_height_m: float = param(0.8, lo=0.0, hi=10.0,
                                   doc="height of the box centre above the ground: a 1.75 m "
                                       "person's is 0.88 m, a 1.5 m car's 0.75 m")
    target_height_sigma_m: float = param(0.4, lo=0.0, hi=10.0,
                                         doc="crouching people to vans: 0.4-1.2 m centres")
    pixel_sigma_floor_px: float = param(0.5, lo=0.0, hi=100.0,
                                        doc="added to the track's position std: box centre vs "
                                            "target centre offset of event boxes")
    attitude_sigma_deg: float = param(0.5, lo=0.0, hi=20.0,
                                      doc="roll/pitch: EKF attitude ~0.2 deg plus vibration the "
                                          "50 Hz telemetry does not resolve plus mount error")
    yaw_sigma_deg: float = param(2.0, lo=0.0, hi=45.0,
                                 doc="compass heading near motors and power lines")
    position_sigma_m: float = param(1.0, lo=0.0, hi=100.0,
                                    doc="GNSS horizontal 1-sigma per axis without RTK")
    altitude_sigma_m: float = param(0.5, lo=0.0, hi=100.0,
                                    doc="height above ground: baro drift / rangefinder")
    velocity_baseline_us: int = param(200_000, lo=1_000, hi=10_000_000,
                                      doc="ground velocity from two fixes this far apart along "
                                          "the track's image velocity: averages vibration")
    max_off_nadir_deg: float = param(80.0, lo=1.0, hi=89.9,
                                     doc="rays flatter than this hit the ground too far away "
                                         "(error grows as 1/cos^2): no fix")
    max_telemetry_gap_us: int = param(200_000, lo=1_000, hi=10_000_000,
                                      doc="no fix when the pose must be extrapolated further "
                                          "than this beyond the telemetry (stale autopilot link)")


@dataclass(frozen=True)
class MavlinkConfig:
    """MAVLink camera component (payload.publish.mavlink); docs/mavlink.md states the messages."""

    enabled: bool = param(False, doc="off unless a flight config says where the autopilot is")
    connection: str = param("udpin:0.0.0.0:14550",
                            doc="pymavlink string: udpin:/udpout:/tcp:/tcpin:host:port or "
                                "serial '/dev/ttyACM0,57600'")
    system_id: int = param(0, lo=0, hi=255,
                           doc="0 = learn from the autopilot's heartbeat (silent until then)")
    component_id: int = param(100, lo=1, hi=255, doc="MAV_COMP_ID_CAMERA (100); 101-105 for more")
    heartbeat_hz: float = param(1.0, lo=0.1, hi=10.0,
                                doc="1 Hz: GCS drop a component after ~3-5 s without one")
    statustext_rate_hz: float = param(1.0, lo=0.01, hi=50.0,
                                      doc="alerts per second sustained: a 57600-baud radio "
                                          "carries ~100 STATUSTEXT/s shared with telemetry")
    statustext_burst: int = param(5, lo=1, hi=100,
                                  doc="token-bucket depth: several intruders may appear at once")
    alert_queue_max: int = param(64, lo=1, hi=10_000,
                                 doc="bounded alert queue to the MAVLink thread; full = drop")
    onboard_status_period_s: float = param(5.0, lo=0.0, hi=600.0,
                                           doc="ONBOARD_COMPUTER_STATUS period; 0 = off "
                                               "(slow-changing, ~240 B each)")
    image_status_interval_s: float = param(0.1, lo=0.01, hi=60.0,
                                           doc="CAMERA_TRACKING_IMAGE_STATUS interval used for a "
                                               "SET_MESSAGE_INTERVAL of 0 (default) and at start")
    geo_status_interval_s: float = param(0.5, lo=0.01, hi=60.0,
                                         doc="CAMERA_TRACKING_GEO_STATUS default interval: "
                                             "geolocation changes slower than the image")
    stream_at_start: bool = param(False,
                                  doc="stream tracking status before a GCS asks: off to save "
                                      "radio bandwidth; the demo config turns it on")
    pick_radius: float = param(0.05, lo=0.0, hi=1.0,
                               doc="TRACK_POINT: a track whose centre is within this normalised "
                                   "distance (or the command's radius) of the point is eligible")
    adsb_enabled: bool = param(False,
                               doc="ADSB_VEHICLE per geolocated confirmed track; off because "
                                   "autopilots with ADS-B avoidance may manoeuvre against them")
    adsb_period_s: float = param(1.0, lo=0.1, hi=60.0, doc="ADSB_VEHICLE period per track")
    adsb_icao_base: int = param(0xFAB000, lo=0, hi=0xFFFF00,
                                doc="synthetic ICAO address block: base + track_id % 256; agree "
                                    "a block with the fleet so it collides with no real aircraft")
    signing_key_path: str = param("", doc="file with the 32-byte MAVLink 2 signing key (raw or "
                                          "64 hex chars); empty = unsigned; never in the repo")
    telemetry_history: int = param(256, lo=1, hi=100_000,
                                   doc="telemetry samples kept for geolocation lookups "
                                       "(~10 s at 25 Hz)")
    track_list_period_s: float = param(1.0, lo=0.0, hi=60.0,
                                       doc="TUNNEL track-list period (docs/mavlink.md); 1 Hz "
                                           "costs ~150 B/s per 5 tracks; 0 = off")
    track_list_payload_type: int = param(50000, lo=32768, hi=65535,
                                         doc="TUNNEL payload_type of track lists: > 32767 is "
                                             "MAVLink's unregistered (local) range")
    track_list_max: int = param(20, lo=1, hi=255,
                                doc="tracks per list (5 per TUNNEL message); the youngest "
                                    "beyond it are left out (counted track_list_truncated)")


class ZenohMode(str, Enum):
    PEER = "peer"  # talks to peers directly (one payload + one ground app on a link)
    CLIENT = "client"  # goes through a zenoh router (fleet setups)


@dataclass(frozen=True)
class ZenohConfig:
    """zenoh publishing (issue 6): session, key prefix, sender queue and QoS.

    Defaults are loopback-only (listen on 127.0.0.1, no multicast scouting), so a test or the
    demo never talks to a network it did not ask for; a flight config lists the radio's
    address in ``listen`` or the ground router in ``connect``.
    """

    enabled: bool = param(True, doc="publish on zenoh; the loopback default is safe anywhere")
    mode: ZenohMode = param(ZenohMode.PEER, doc="peer (direct) | client (through a router)")
    listen: tuple[str, ...] = param(("tcp/127.0.0.1:7447",),
                                    doc="endpoints the session listens on; 7447 is zenoh's port")
    connect: tuple[str, ...] = param((), doc="endpoints to connect to (a router or ground peer)")
    multicast_scouting: bool = param(False,
                                     doc="UDP multicast discovery: off, it floods shared links "
                                         "and lets tests find each other")
    key_prefix: str = param("uas", doc="keys are <key_prefix>/<vehicle>/payload/<kind>")
    lease_ms: int = param(10_000, lo=500, hi=600_000,
                          doc="link lease: a silent peer is dropped (and its liveliness token "
                              "removed) after this; zenoh's default, shorter leases break "
                              "lossy radio links")
    queue_tracks: int = param(8, lo=1, hi=10_000,
                              doc="queued track lists; oldest dropped first (newest supersedes)")
    queue_detections: int = param(8, lo=1, hi=10_000, doc="queued detection lists")
    queue_health: int = param(4, lo=1, hi=1_000, doc="queued health reports (1 Hz)")
    queue_alerts: int = param(256, lo=1, hi=100_000,
                              doc="queued alerts: rare and rate-limited, so a large bound "
                                  "never fills unless the link is dead")
    queue_frames: int = param(2, lo=1, hi=1_000,
                              doc="queued frames: the biggest, least important messages; "
                                  "served last and dropped first")
    frame_max_hz: float = param(10.0, lo=0.1, hi=1000.0,
                                doc="frames published at most this often (a 346x260 JPEG is "
                                    "~10 kB: 100 kB/s fits a telemetry radio's video budget)")
    close_timeout_s: float = param(2.0, lo=0.0, hi=60.0,
                                   doc="close() waits this long for queued messages to go out")


@dataclass(frozen=True)
class FrameConfig:
    """Event frames for the operator view and the log (seed 000: 33 ms, 30 fps)."""

    enabled: bool = param(True, doc="render event frames")
    period_us: int = param(33_333, lo=1_000, hi=10_000_000,
                           doc="accumulation time per frame: 30 fps as in seed 000")
    saturation_events: int = param(2, lo=1, hi=65_535,
                                   doc="events per pixel and polarity for full colour; 2 shows "
                                       "single noise events at half brightness")
    max_empty_frames: int = param(30, lo=0, hi=100_000,
                                  doc="empty frames emitted across a gap in the stream (1 s at "
                                      "30 fps); longer gaps are skipped and counted")
    jpeg_quality: int = param(80, lo=1, hi=100,
                              doc="cv2 JPEG quality: ~10 kB at 346x260, sharp boxes and text")
    jpeg_max_width_px: int = param(640, lo=16, hi=4096,
                                   doc="operator JPEG downscaled to this width (DAVIS346 kept "
                                       "native, 1280-wide Prophesee sensors halved)")
    draw_tentative: bool = param(False, doc="draw unconfirmed tracks too (debugging)")


@dataclass(frozen=True)
class AlertConfig:
    """Alert rules (issue 6): which track and health transitions reach the operator."""

    discard_degraded: float = param(0.2, lo=0.0, hi=1.0,
                                    doc="rate control discarding more than this is degraded: the "
                                        "paper shows no accuracy loss up to 20 %")
    discard_recovered: float = param(0.15, lo=0.0, hi=1.0,
                                     doc="recovered below this (hysteresis against flapping)")
    hold_us: int = param(1_000_000, lo=0, hi=600_000_000,
                         doc="a health condition must persist this long before it is reported")
    min_repeat_us: int = param(10_000_000, lo=0, hi=3_600_000_000,
                               doc="one degraded/recovered alert per condition per 10 s; a "
                                   "flapping state is reported once it settles")
    absent_lost_us: int = param(3_000_000, lo=0, hi=600_000_000,
                                doc="an announced track missing from the lists this long is "
                                    "lost even without a DELETED report; 0 = only on DELETED")
    intruder_burst: int = param(5, lo=1, hi=1000,
                                doc="intruder alerts allowed at once (token bucket size)")
    intruder_per_s: float = param(1.0, lo=0.01, hi=1000.0,
                                  doc="intruder alert refill rate: a noise burst cannot flood "
                                      "the operator or the STATUSTEXT link")

    def __post_init__(self) -> None:
        if self.discard_recovered > self.discard_degraded:
            raise ConfigError("alerts.discard_recovered",
                              f"must be <= alerts.discard_degraded ({self.discard_degraded})")


@dataclass(frozen=True)
class PayloadConfig:
    """Root of the configuration tree."""

    run: RunConfig = section(RunConfig)
    source: SourceConfig = section(SourceConfig)
    sim: SimConfig = section(SimConfig)
    rate: RateConfig = section(RateConfig)
    packaging: PackagingConfig = section(PackagingConfig)
    recorder: RecorderConfig = section(RecorderConfig)
    noise_filter: NoiseFilterConfig = section(NoiseFilterConfig)
    apm: ApmConfig = section(ApmConfig)
    corners: CornerConfig = section(CornerConfig)
    corner_tracks: CornerTrackConfig = section(CornerTrackConfig)
    clustering: ClusterConfig = section(ClusterConfig)
    detection: DetectionGateConfig = section(DetectionGateConfig)
    scoring: ScoringConfig = section(ScoringConfig)
    evaluation: EvaluationConfig = section(EvaluationConfig)
    camera: CameraConfig = section(CameraConfig)
    tracking: TrackingConfig = section(TrackingConfig)
    track_check: TrackCheckConfig = section(TrackCheckConfig)
    geolocation: GeolocationConfig = section(GeolocationConfig)
    zenoh: ZenohConfig = section(ZenohConfig)
    frames: FrameConfig = section(FrameConfig)
    alerts: AlertConfig = section(AlertConfig)
    mavlink: MavlinkConfig = section(MavlinkConfig)
