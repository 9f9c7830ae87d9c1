"""Config sections of tracking, the tracking checker and geolocation.

Part of the one config schema: ``payload.config.schema`` re-exports every name.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from payload.config._loader import param
from payload.errors import ConfigError
from payload.records import CameraModel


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
    confirm_hits: int = param(15, lo=1, hi=100,
                              doc="M of N: with 5 random detections per update over a DAVIS346 "
                                  "image a clutter hit in one fresh gate has p ~ 2 %, so even 5 "
                                  "of 8 confirms random clutter with p ~ 1e-5; the clutter that "
                                  "remains is persistent (crowns, shadows, light edges), and "
                                  "15 of 25 (150 ms of a 10 ms-package stream) drops more of it "
                                  "than it delays real targets (sim 3 seeds x 6 s hover, with "
                                  "the other new defaults: MOTA day/night/dynamic .08/.11/-.02 "
                                  "at 5 of 8 -> .15/.13/.07, docs/tracking.md)")
    confirm_window: int = param(25, lo=1, hi=1000,
                                doc="N updates a tentative track has to collect its M hits; "
                                    "then it is deleted (tentative_expired)")
    confirm_min_displacement_px: float = param(
        4.0, lo=0.0, hi=1000.0,
        doc="a tentative track with its M hits confirms only once its filtered centre is this "
            "far from its birth centroid: swaying crowns and texture under vibration oscillate "
            "in place, a walker at 1 m/s (15 px/s) covers 4 px in ~0.3 s; 0 disables (sim: "
            "dynamic FP -20 %, MOTA dynamic +.03-.05, day/night +-.01)")
    confirm_max_age_us: int = param(500_000, lo=1_000, hi=60_000_000,
                                    doc="a tentative track that has its M hits but not the "
                                        "displacement is deleted this long after birth "
                                        "(no_motion): a 0.5 m/s walker has moved 4 px by then")
    size_window_hits: int = param(40, lo=1, hi=1000,
                                  doc="the track box size is the per-axis median of the last "
                                      "this many associated detection sizes: event boxes jump "
                                      "when a cluster briefly merges with a shadow or crown "
                                      "(sim: MOTA +.01-.06 in every condition vs the last "
                                      "detection's size; 1 = last size)")
    box_sigma: float = param(
        1.732, lo=0.0, hi=10.0,
        doc="a reported track's box has the per-axis median size (size_window_hits) of its "
            "detections' compact boxes: centroid +- this many standard deviations of the "
            "member events (plus half a pixel) within the members' bounds; 0 = the bounds. "
            "sqrt(3) gives back the width of evenly spread events; the bounds also hold the "
            "clusterer's 100 ms member trail and a walker's sun shadow (day boxes 3.4-4.3x "
            "the body's area; docs/tracking.md, 'Compact boxes'). The track-mode regions, "
            "the checker and the lockstep rule keep the bounds' size (extent_px)")
    coast_after_us: int = param(50_000, lo=1_000, hi=10_000_000,
                                doc="a confirmed track without a hit for this long coasts (is "
                                    "no longer reported): the clusterer republishes a live "
                                    "target every package, and a track left on vanished clutter "
                                    "counted false positives for 100 ms (sim: 100 -> 50 ms "
                                    "MOTA day +.05, dynamic +.05, night +.00)")
    established_hits: int = param(80, lo=1, hi=100_000,
                                  doc="a track with this many hits (0.8 s of support at 10 ms "
                                      "packages) coasts only after established_coast_after_us: "
                                      "the clutter that vanishes (light edges, crowns) is "
                                      "mostly younger than that, a real target is missed for "
                                      "100-300 ms under a crown or in a cluster dropout")
    established_coast_after_us: int = param(
        200_000, lo=1_000, hi=10_000_000,
        doc="an established track (established_hits) without a hit for this long coasts; "
            "until then its prediction is reported (the tracking checker still coasts it "
            "when its region has lost the events). Sim hover/patrol 6 s s1-3 replay: MOTA "
            "day +.02, night +.01, dynamic +-.005 vs 50 ms for every track; 200 ms for "
            "every track lost .01-.03 in dynamic lighting")
    coast_timeout_us: int = param(300_000, lo=10_000, hi=60_000_000,
                                  doc="coasting tracks are deleted after this long unsupported: "
                                      "bridges a night walker's 100-300 ms cluster dropouts; "
                                      "1 s coasts were mostly predictions that had left their "
                                      "target (sim, 3 seeds x 10 s hover: MOTA +0.23 day, "
                                      "+0.10 night, +0.29 dynamic with 0.3 s)")
    reid_window_us: int = param(1_500_000, lo=0, hi=60_000_000,
                                doc="a track deleted by the coast timeout gives its id to a new "
                                    "track that confirms inside its predicted gate within this "
                                    "long: in the sim every id switch was a walker re-found "
                                    "0.3-0.6 s after its track timed out; 0 disables")
    merge_after_us: int = param(200_000, lo=0, hi=10_000_000,
                                doc="two confirmed tracks in lockstep this long are "
                                    "parts of one object and are reported as one (older id, "
                                    "union box): the clusterer splits a 70-90 px car into two "
                                    "partial clusters whose tracks never reach IoU 0.3 alone; "
                                    "0.2 s is 20 packages of agreement, longer than two "
                                    "walkers passing stay side by side; 0 disables")
    merge_max_gap_px: float = param(15.0, lo=0.0, hi=200.0,
                                    doc="lockstep boxes are at most this far apart (Chebyshev "
                                        "gap): the two parts of a car are 0-6 px apart (sim)")
    merge_max_gap_along_px: float = param(
        40.0, lo=0.0, hi=500.0,
        doc="lockstep boxes further apart than merge_max_gap_px still pass when one follows "
            "the other along their mean velocity (across it within merge_max_gap_px) at most "
            "this far: a car moving along its length fires at its leading and trailing edges "
            "(its roof makes no events), 16-55 px apart on a 70-90 px car, about half its "
            "length (sim); replay hover s1-3 / s4-6 / patrol MOTA +-0 / day +.010, dynamic "
            "+.004 / night +.015, flat from 30 to 60 px; <= merge_max_gap_px disables")
    merge_max_dv_px_s: float = param(40.0, lo=0.0, hi=10_000.0,
                                     doc="lockstep velocities differ by at most this, on top of "
                                         "the chi-square gate on the filters' velocity "
                                         "covariance (a young track's passes any difference): "
                                         "car parts 8-40 px/s apart, tracks of two different "
                                         "targets side by side >= 60 px/s (sim)")
    merge_max_dv_fraction: float = param(
        0.5, lo=0.0, hi=10.0,
        doc="lockstep velocities differ by at most this fraction of their mean speed: two "
            "walkers passing each other differ by twice their speed, parts of a car at "
            "100-150 px/s by 0.05-0.3 of it (sim); still clutter never merges")
    merge_grace_us: int = param(50_000, lo=0, hi=10_000_000,
                                doc="a lockstep pair stays locked through failed tests this "
                                    "long: the part filters' velocities wander by 20-40 px/s "
                                    "for a few packages when one part's cluster changes shape "
                                    "(sim: the car parts passed 60-80 % of the packages)")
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
        if self.merge_after_us > 0 and self.merge_grace_us > self.merge_after_us:
            raise ConfigError("tracking.merge_grace_us",
                              f"must be <= tracking.merge_after_us ({self.merge_after_us})")
        if self.coast_after_us > self.coast_timeout_us:
            raise ConfigError("tracking.coast_after_us",
                              f"must be <= tracking.coast_timeout_us ({self.coast_timeout_us})")
        if not (self.coast_after_us <= self.established_coast_after_us
                <= self.coast_timeout_us):
            raise ConfigError("tracking.established_coast_after_us",
                              f"must be within [tracking.coast_after_us, "
                              f"tracking.coast_timeout_us] ([{self.coast_after_us}, "
                              f"{self.coast_timeout_us}])")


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
                                        doc="its square is added to the track's position "
                                            "variance: box centre vs target centre offset of "
                                            "event boxes")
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
class ModeConfig:
    """Detect mode and track mode (seed 000, issue 5 item 3).

    In track mode (some confirmed track passed the tracking checker at the previous package)
    the corner, corner-track and clustering stages see only the APM-kept events inside the
    live tracks' boxes, swept along their velocity over the package and dilated by
    ``roi_margin_px``; every ``detect_period_us`` one package runs on the full sensor to find
    new intruders.
    """

    enabled: bool = param(True, doc="on: measured (docs/tracking_modes.md) 10-40 % less time "
                                    "in corners + corner tracks + clustering; simulator F1 "
                                    "day same, night/dynamic +1-2 pt; day recall -2.5 pt")
    detect_period_us: int = param(100_000, lo=1_000, hi=10_000_000,
                                  doc="a full-sensor pass starts this often: a walker entering "
                                      "the view waits at most 0.1 s (~3 px of motion); 200 ms "
                                      "cost 25 % of the recall under dynamic lighting")
    detect_span_us: int = param(40_000, lo=0, hi=10_000_000,
                                doc="a full pass covers every package starting this soon after "
                                    "its start: a newcomer needs a few packages of corners and "
                                    "corner tracks before the gate reports it (one 10 ms "
                                    "package lost 10 % of the day recall)")
    roi_margin_px: float = param(12.0, lo=0.0, hi=500.0,
                                 doc="dilation of each track box: covers box-size error and "
                                     "the corner stage's 9x9 neighbourhood plus the clusterer's "
                                     "radius around the box edge")
    include_tentative: bool = param(True, doc="tentative tracks get a region too, so a target "
                                              "first seen at a full pass collects the M of N "
                                              "hits that confirm it")
    include_coasting: bool = param(True, doc="coasting tracks get a region too, so a briefly "
                                             "hidden target is recovered with its id")


@dataclass(frozen=True)
class CameraModelConfig:
    """The real camera's intrinsics, distortion and mount, for geolocation (issue 5).

    A live camera or a recording states none of it; without a camera model a flight is
    tracked in the image only. The simulator states its own, which is kept. Pixel convention:
    pixel ``i`` spans ``[i, i + 1)`` (centre ``i + 0.5``), so an OpenCV calibration's
    ``cx``, ``cy`` (pixel centres at integers) go in as ``cx + 0.5``, ``cy + 0.5``.
    """

    enabled: bool = param(False, doc="geolocate with this model when the source has none")
    fx_px: float = param(0.0, lo=0.0, hi=100_000.0,
                         doc="focal length in x (px): a DAVIS346 (18.5 µm) behind a 6 mm lens "
                             "is ~324; required when enabled")
    fy_px: float = param(0.0, lo=0.0, hi=100_000.0, doc="focal length in y (px); 0 = fx_px")
    cx_px: float = param(-1.0, lo=-1.0, hi=10_000.0,
                         doc="principal point x (px, this project's convention); -1 = width / 2")
    cy_px: float = param(-1.0, lo=-1.0, hi=10_000.0,
                         doc="principal point y (px); -1 = height / 2")
    dist_coeffs: tuple[float, ...] = param((0.0, 0.0, 0.0, 0.0, 0.0),
                                           doc="OpenCV k1, k2, p1, p2[, k3[, k4, k5, k6]]")
    mount_roll_deg: float = param(0.0, lo=-180.0, hi=180.0,
                                  doc="mount rotation from nadir (optical axis down, image x "
                                      "to the body's right), z-y-x in the body frame")
    mount_pitch_deg: float = param(0.0, lo=-180.0, hi=180.0,
                                   doc="positive turns the optical axis forward (a forward-"
                                       "looking camera is 90)")
    mount_yaw_deg: float = param(0.0, lo=-180.0, hi=180.0, doc="image x turned from body right")

    def __post_init__(self) -> None:
        if self.enabled and self.fx_px <= 0.0:
            raise ConfigError("camera_model.fx_px", "must be > 0 when camera_model.enabled "
                                                    "(the calibrated focal length in px)")
        if len(self.dist_coeffs) not in (4, 5, 8):
            raise ConfigError("camera_model.dist_coeffs",
                              f"needs 4, 5 or 8 values (OpenCV), got {len(self.dist_coeffs)}")

    def model(self, width_px: int, height_px: int) -> CameraModel:
        """The :class:`~payload.records.CameraModel` of this config on a sensor."""
        fy = self.fy_px if self.fy_px > 0.0 else self.fx_px
        cx = self.cx_px if self.cx_px >= 0.0 else width_px / 2.0
        cy = self.cy_px if self.cy_px >= 0.0 else height_px / 2.0
        return CameraModel(width_px, height_px, self.fx_px, fy, cx, cy,
                           tuple(float(v) for v in self.dist_coeffs),
                           (math.radians(self.mount_roll_deg), math.radians(self.mount_pitch_deg),
                            math.radians(self.mount_yaw_deg)))
