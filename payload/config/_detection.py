"""Config sections of the detection stages: rate control, packaging, noise filter, APM, corners, corner tracks, clustering, detection gate.

Part of the one config schema: ``payload.config.schema`` re-exports every name.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

from payload.config._loader import param
from payload.errors import ConfigError
from payload.imu import axes_matrix


@dataclass(frozen=True)
class RateConfig:
    """Event rate computation and control (paper IV-A)."""

    window_us: int = param(100_000, lo=1_000, hi=10_000_000,
                           doc="sliding window of the rate meter; 100 ms follows bursts")
    control: bool = param(True, doc="random discard when a deadline exists (live/paced)")
    target_load: float = param(0.8, lo=0.05, hi=1.0,
                               doc="CPU share of real time the pipeline may use before events "
                                   "are discarded; 20 % absorbs bursts and the sinks. The "
                                   "packager keeps the loop below it where the CPU allows "
                                   "(packaging.fixed_share), so this is the overload line, "
                                   "not the working point")
    max_discard: float = param(0.9, lo=0.0, hi=0.99,
                               doc="never discard more; beyond 0.2 accuracy drops (paper), "
                                   "so > 0.2 is flagged degraded in health")
    smoothing: float = param(0.3, lo=0.01, hi=1.0, doc="EMA weight of the newest package")
    cost_window_packages: int = param(32, lo=2, hi=10_000,
                                      doc="memory of the fixed + per-event cost fit; ~0.1-1 s "
                                          "of packages, long enough for sizes to vary")
    # hi: the RNG state is a uint64, and a TOML integer (the log's resolved config) int64
    discard_seed: int = param(12345, lo=0, hi=2**63 - 1,
                              doc="discard RNG seed: reproducible replays")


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
    headroom: float = param(1.25, lo=1.0, hi=10.0,
                            doc="span = busy time x this: 1.25 = 80 % load (rate.target_load); "
                                "1.0 is the paper's rule, at 100 % load with no slack. Larger "
                                "values make the span grow with the per-event load too (2.5-4 "
                                "gave 20-33 ms packages, 5-24 ms p50 at 2 Mev/s on a contended "
                                "core): fixed_share is what amortises the per-package cost")
    fixed_share: float = param(0.2, lo=0.0, hi=1.0,
                               doc="span >= fitted fixed CPU cost per package / this (up to "
                                   "fixed_floor_max_us): the ~1-2 ms of Python per package "
                                   "takes at most 20 % of real time. 2 Mev/s on the loaded "
                                   "2-core VM, A/B x3 against 0: ~9 ms packages instead of "
                                   "~5, rate-control discard 0.2-3 % instead of 12-19 %, loop "
                                   "CPU -15-25 %, package p50 3.4-4.3 ms (2.9-5.6), p99 "
                                   "40-67 ms (38-170; the VM's pauses set it). At the 12 "
                                   "Mev/s peak the headroom rule's span is larger. 0 = off")
    fixed_floor_max_us: int = param(8_000, lo=100, hi=1_000_000,
                                    doc="cap of the fixed_share floor: the per-package cost is "
                                        "concave in the size, so the intercept fitted over "
                                        "big packages grows and the floor fed on itself (3-4 "
                                        "ms fits, 17-33 ms packages, 8-10 ms p50 on the "
                                        "loaded VM); 8 ms is the floor of a 1.6 ms fixed cost")
    fit_packages: int = param(32, lo=2, hi=10_000,
                              doc="memory of the fixed + per-event cost fit behind fixed_share "
                                  "(~0.2-1 s of packages, long enough for sizes to vary)")
    fit_dither: float = param(0.2, lo=0.0, hi=0.9,
                              doc="while the packages' sizes spread by < 10 % (a steady "
                                  "stream) the span alternates by +- this share, so the cost "
                                  "fit can separate fixed and per-event cost: without it the "
                                  "12 Mev/s bench stream settled at ~3 or ~8 ms packages from "
                                  "run to run (28 / 34 Mev/s). 0 = off")

    def __post_init__(self) -> None:
        if self.min_span_us > self.max_span_us:
            raise ConfigError("packaging.min_span_us",
                              f"must be <= packaging.max_span_us ({self.max_span_us})")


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


class StationaryFrame(str, Enum):
    IMAGE = "image"  # the slow average per image cell (no telemetry needed)
    GROUND = "ground"  # per ground cell through the pose, when a camera model and pose exist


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
    salient_learn_fraction: float = param(
        1.0, lo=0.0, hi=1.0,
        doc="a cell whose window count is above the bar (its events are being kept) learns "
            "its slow average at this fraction of the rate (selective update, as background "
            "models do): a walker that dwells ~1.5-2 s in a window is otherwise absorbed "
            "after tau ln 2 = 1.4 s; 1 = every cell at the full rate")
    stationary_update_us: int = param(10_000, lo=0, hi=1_000_000,
                                      doc="sample the slow average at most this often (its "
                                          "weight follows the elapsed time); 10 ms << the 2 s "
                                          "time constant, and the per-package all-cell pass "
                                          "dominated sparse streams (0 = every package)")
    stationary_frame: StationaryFrame = param(
        StationaryFrame.GROUND,
        doc="ground: with a camera model and telemetry the slow average is kept per ground "
            "cell (each image cell through the pose onto the ground plane), so static texture "
            "and vegetation are learnt while the camera moves over them (patrol: the image-"
            "cell average keeps 16-32 % of the background, docs/detection.md); without a pose "
            "it falls back to image cells. image: always image cells")
    ground_update_us: int = param(30_000, lo=0, hi=1_000_000,
                                  doc="sample the ground cells' slow average at most this "
                                      "often: a ground cell stays in view for seconds even at "
                                      "5 m/s, so 30 ms samples it ~100 times per time constant "
                                      "at a third of the per-package cost of every 10 ms")
    ground_min_tau_us: int = param(0, lo=0, hi=100_000_000,
                                   doc="a ground cell's average has a time constant of its age "
                                       "(a running mean while young), at least this and at "
                                       "most stationary_us; a new cell starts from the image "
                                       "cell's average, not from its first count, which may hold "
                                       "an intruder. 0.25-0.5 s learns vegetation and texture too "
                                       "slowly under patrol (6 s patrol day P .82 -> .61-.66, "
                                       "docs/detection.md)")
    ground_check_us: int = param(5_000, lo=0, hi=1_000_000,
                                 doc="the pose is looked up (and the image-to-ground table "
                                     "refreshed if it moved by ground_refresh_px) at most this "
                                     "often: in 5 ms a 5 m/s patrol at 20 m moves the image by "
                                     "0.4 px, and a 25-40 Hz vibration is still sampled 5-8 "
                                     "times per period; packages of 1-2 ms paid ~60 us each")
    ground_refresh_px: float = param(2.0, lo=0.1, hi=100.0,
                                     doc="the image-to-ground cell table is recomputed when the "
                                         "pose has moved the image by this much (half a 4 px "
                                         "cell; vibration of ~1 px does not trigger it), so a "
                                         "hover costs almost nothing and a 5 m/s patrol one "
                                         "refresh per ~25 ms")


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
                                   doc="in image space (no camera model or telemetry), corner "
                                       "support is the gate's defence against vibration and "
                                       "flicker blobs: an object's contour holds several "
                                       "corners (median 6 on simulated intruders), a noise blob "
                                       "or leaf edge 1-2")
    min_corner_tracks_ground: int = param(0, lo=0, hi=1_000,
                                          doc="the same while the ground-motion check runs, "
                                              "which rejects what stays in place on the ground: "
                                              "a 7-16 px person (night, long range) carries 1 "
                                              "corner track, so 3 lost most of them (10 s "
                                              "hover: night R 0.18 -> 0.33, docs/detection.md); "
                                              "the clusterer's own >= 1 track still holds")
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
    ground_validation: bool = param(True,
                                    doc="with a camera model and telemetry, report an object "
                                        "only while its centroid translates on the ground "
                                        "(pose at each sighting's time cancels hover drift and "
                                        "vibration); without them the gate stays in image space")
    imu_to_camera: str = param(
        "auto",
        doc="without a pose, each sighting's centroid is turned by the camera IMU's integrated "
            "gyro before the image travel test (image_min_travel_m): a turning camera makes the "
            "scenery flow through the image (30 deg/s: 170 px/s at 324 px), an intruder still "
            "moves against it. The IMU's axes in camera axes: 'auto' = as the recording states "
            "them (simulator x,y,z; jAER DAVIS files x,-y,-z, measured on the real "
            "davis240c-imu-rotdisk by contrast maximisation), no derotation when it does not; "
            "'off'; or a signed mapping such as 'x,-y,-z' for a camera whose mounting is known")
    image_min_travel_m: float = param(
        0.2, lo=0.0, hi=100.0,
        doc="while the ground check cannot run (no camera model or no telemetry: a fixed "
            "camera, a replayed file), the object's centroid must travel this far in the "
            "image over ground_window_us (at altitude_m / focal_px m per px; 0.2 m = 3.2 px "
            "at 20 m), with min_travel_snr, before it is reported: intruders cross the view, "
            "a twinkling light or a swaying limb stays in place (real EVK4 night recording: "
            "931 -> 236 detections). Lower than the ground bar (0.3 m): in the image the "
            "centroid of a partial cluster scatters, and a new object took so long to net "
            "0.4 m that day recall fell .63 -> .54 on the simulator without telemetry "
            "(0.2 m: .63 -> .61; docs/detection.md round 7). 0 = off")
    max_ground_speed_mps: float = param(
        25.0, lo=0.0, hi=1_000.0,
        doc="an object whose net travel over its sightings (LSQ, as min_ground_travel_m) "
            "is faster than this is no ground intruder (gate_too_fast): people run at <= 10 "
            "m/s, a car on a road at 90 km/h is 25; background groups that hop from texture "
            "patch to texture patch under fast ego-motion 'travel' at 20-200 m/s (aggressive "
            "8 m/s flight). In the image check, at the mission altitude. 0 = off")
    still_camera_max_speed_mps: float = param(
        2.0, lo=0.0, hi=100.0,
        doc="the camera counts as moving while the ground under the image centre moves "
            "faster than this (m/s, netted over camera_speed_window_us; never without "
            "telemetry). Still: the texture rule runs (under ego-motion the ground's own "
            "texture moves in the image too, and in patrol the rule cost 3-8 % of true "
            "detections). Moving: the border rule runs (docs/detection.md rounds 8, 8b). Hover "
            "with vibration passes 1 m/s at times, a 3 m/s patrol is moving")
    camera_speed_window_us: int = param(
        500_000, lo=10_000, hi=10_000_000,
        doc="window of the camera's ground speed: vibration (tens of Hz) nets out, hover "
            "drift (0.3 m over seconds) stays below 2 m/s, a 3 m/s patrol does not")
    border_margin_px: float = param(
        6.0, lo=0.0, hi=100.0,
        doc="while the camera moves, a sighting whose box comes this close to the sensor's "
            "edge does not count towards the object's travel, and the object is not reported "
            "then unless it passed the motion check away from the edge (gate_at_border): a "
            "group cut by the edge has its centroid pinned there while the scene flows "
            "through it, so it travels with the camera over the ground (aggressive 8 m/s "
            "flight: most false positives). Always on, it cost 12-21 % of hover true "
            "detections (targets entering the view). The corner detector's ring never fires "
            "at the edge, so boxes stop 2-4 px short of it. 0 = off")
    ground_window_us: int = param(500_000, lo=10_000, hi=10_000_000,
                                  doc="ground travel is measured over the object's sightings "
                                      "in this last window: a 0.8 m/s walker covers 0.4 m, a "
                                      "swaying crown or shadow returns to its place (25-40 cm "
                                      "sway periods are 1-3 s, so half a period nets little)")
    min_ground_travel_m: float = param(0.3, lo=0.0, hi=100.0,
                                       doc="net ground travel (LSQ velocity x span) over "
                                           "ground_window_us before an object is reported: a "
                                           "walker at 0.6 m/s (a slow or creeping intruder; "
                                           "people walk at 0.6-1.5 m/s) passes after ~0.5 s, a "
                                           "car at 3 m/s in 0.1 s; vegetation and shadows "
                                           "oscillate by cm-dm about a fixed point, and "
                                           "min_travel_snr holds back their jumping centroids. "
                                           "0.4 (a 0.8 m/s bar) held back slow walkers whose "
                                           "centroids follow their line within 1-2 cm: F1 "
                                           "higher with 0.3 in all six hover / patrol cases "
                                           "(docs/detection.md round 10)")
    min_travel_snr: float = param(6.0, lo=0.0, hi=100.0,
                                  doc="net ground travel must also exceed this many standard "
                                      "errors (from the sightings' scatter about the fitted "
                                      "line; 0 = off): a walker follows its line, a vegetation "
                                      "group's centroid jumps by dm as its clusters split and "
                                      "merge (10 s hover without corner support: 4 -> 6 keeps "
                                      "day precision 0.47 -> 0.58)")
    clutter_min_deaths: int = param(0, lo=0, hi=10_000,
                                    doc="ground clutter map: objects that died without ever "
                                        "moving on the ground mark their ground cell; an "
                                        "object born where this many died (3x3 cells, "
                                        "clutter_memory_us) is not reported until it escapes "
                                        "(0 = off)")
    clutter_cell_m: float = param(1.0, lo=0.1, hi=100.0,
                                  doc="clutter map cell: a person's stride; a crown spans 3-8")
    clutter_memory_us: int = param(5_000_000, lo=100_000, hi=600_000_000,
                                   doc="how long a static death marks its cell")
    clutter_escape_m: float = param(2.0, lo=0.0, hi=100.0,
                                    doc="ground distance from its birth point after which an "
                                        "object born in clutter is reported: a crown sways "
                                        "by dm, its groups wander within its 3-8 m")
    max_polarity_imbalance: float = param(
        0.7, lo=0.0, hi=1.0,
        doc="an object is not reported while |ON - OFF| / (ON + OFF) of the APM-kept events "
            "in its boxes (decayed over polarity_window_us) exceeds this, significantly "
            "(polarity_min_z): an illumination edge (a light pool's rim, a moving shadow) "
            "changes each place's brightness one way, so one polarity, whereas a solid "
            "object has a leading and a trailing edge inside its box. 1 = off. Measured "
            "(docs/detection.md): 0.7 drops 60 % of dynamic-lighting false positives and "
            "< 1 % of true detections in every lighting; 0.5 costs 18 % of night ones")
    polarity_min_z: float = param(
        5.0, lo=0.0, hi=1000.0,
        doc="the imbalance must also be this many Poisson standard deviations "
            "(|ON - OFF| / sqrt(ON + OFF)): a night walker's 20-50 events are one-sided by "
            "chance, a light edge's hundreds are not")
    polarity_min_size_m: float = param(
        1.8, lo=0.0, hi=100.0,
        doc="the polarity check applies to objects whose box (geometric-mean side, on the "
            "ground at altitude_m) is at least this: in low light the photoreceptor is slow "
            "to darken, so a lit walker fires ON at its front and little OFF behind "
            "(measured: night walkers 85 % ON, boxes 11-16 px ~ 1 m), whereas the light-pool "
            "rims that pass the ground check are 2.5-4 m boxes (96 % above 30 px ~ 1.8 m)")
    polarity_window_us: int = param(
        1_000_000, lo=10_000, hi=100_000_000,
        doc="time constant (µs) of the objects' decayed ON / OFF counts: long enough to "
            "gather a sparse night object's events, short against a light pool's sweep")
    max_light_edge_share: float = param(
        0.5, lo=0.0, hi=1.0,
        doc="an object is not reported while more than this share of its APM-kept events "
            "(decayed over polarity_window_us) lie in light-edge cells: cells whose window "
            "(light_edge_window_cells) fires > (1 + light_edge_imbalance) / 2 of one polarity, "
            "a light pool's rim or a moving shadow's edge at any size. Measured "
            "(docs/detection.md round 7): false positives -17 to -38 % in day, night and "
            "dynamic, hover and patrol, held-out seeds too, at -0 to -3 true positives of "
            "400-1100; 0.4 and 0.6 within a few FPs of 0.5. 1 = off")
    light_edge_window_cells: int = param(
        5, lo=1, hi=32,
        doc="window radius in 4 px cells: 11x11 cells = 44 px holds a walker's or a car's "
            "leading and trailing edges, so an object's window is mixed")
    light_edge_imbalance: float = param(
        0.8, lo=0.0, hi=1.0,
        doc="|ON - OFF| / (ON + OFF) of a window above this (90 % one polarity) marks its "
            "cell as a light edge; on APM-kept events it marks 48 % of dynamic and 65 % of "
            "night background, 2.4 % / 0.8 % of target events (7x7 cells)")
    light_edge_min_events: float = param(
        10.0, lo=0.0, hi=1e6,
        doc="decayed events a window needs before its balance counts (sparse windows are "
            "never an edge)")
    light_edge_decay_us: int = param(
        30_000, lo=1_000, hi=10_000_000,
        doc="time constant of the cells' ON / OFF counts, as the APM's window")
    min_texture_speed_ratio: float = param(
        0.5, lo=0.0, hi=10.0,
        doc="an object is not reported while the live corner tracks in its box move (median "
            "speed since each track was first seen, decayed sums over texture_decay_us) "
            "slower than this fraction of its centroid: an intruder carries its corners "
            "along, a light pool or a shadow's rim sweeps over the ground's own texture, "
            "fixed in place (gate_static_texture). Measured (docs/detection.md round 8): "
            "hover dynamic false positives -39 % (s1-3) / -20 % (s4-6), night -21 % (s4-6), "
            "at -1 % of true ones on 10 s flights, -4-5 % on 30 s ones; 0.6 and 0.7 cost 3-7 % "
            "of night and dynamic true ones. 0 = off")
    texture_min_samples: int = param(
        10, lo=1, hi=100_000,
        doc="sightings with both speeds before the texture rule judges an object: a new "
            "object's first tracks are too young to have a speed")
    texture_min_track_age_us: int = param(
        20_000, lo=1_000, hi=10_000_000,
        doc="a corner track has a speed once it is this old: a walker (25 px/s) moves 0.5 "
            "px in 20 ms, below that a track's speed is its corner's 1 px jitter")
    texture_decay_us: int = param(
        1_000_000, lo=10_000, hi=100_000_000,
        doc="time constant of an object's decayed speed sums, as polarity_window_us")
    lockstep_gap_m: float = param(
        2.0, lo=0.0, hi=100.0,
        doc="reported objects closer than this on the ground (box gap at altitude_m) that "
            "move in lockstep are one object (0 = off): the clusterer splits a 4-5 m car "
            "into front and rear parts, and at night its headlight pool ahead of it is a "
            "second moving group; these duplicates were 2/3 of the simulator's false "
            "positives (docs/detection.md)")
    lockstep_min_speed_mps: float = param(
        2.5, lo=0.0, hi=100.0,
        doc="both objects must move at least this fast (over the ground when the ground "
            "check runs, else image speed at altitude_m): faster than a walker (0.5-2 m/s), "
            "so two people walking side by side stay two; on the ground because under "
            "ego-motion two walkers passing each other move fast and alike in the image")
    lockstep_max_dv: float = param(
        0.5, lo=0.0, hi=10.0,
        doc="their velocities (least squares over lockstep_window_us) may differ by at most "
            "this fraction of the faster one: parts of one rigid body move together, but a "
            "partial cluster's centroid slides along the body as its box grows and shrinks "
            "(measured 20-40 % on cars; 0.3 kept 1/3 of the duplicates that 0.5 merges)")
    lockstep_window_us: int = param(
        200_000, lo=10_000, hi=10_000_000,
        doc="image velocity of an object from its centroids over this window (endpoints; "
            ">= 50 ms of history needed): a car at 10 m/s moves ~30 px in it")
    ground_latch: bool = param(False,
                               doc="once an object passed the ground check it stays reported "
                                   "(an intruder that pauses or whose sightings thin out); "
                                   "measured in docs/detection.md")

    def __post_init__(self) -> None:
        if self.imu_to_camera not in ("auto", "off"):
            try:
                axes_matrix(self.imu_to_camera)
            except ValueError as exc:
                raise ConfigError("detection.imu_to_camera",
                                  f"'auto', 'off' or a signed axis mapping: {exc}") from None
