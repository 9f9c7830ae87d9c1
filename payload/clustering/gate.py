"""The detection gate: clusters -> merged objects -> persistent detections.

Seed 002 IV-C/D: "intruders create groups of events close to corners with consistent
motion", and "if a cluster is not updated consistently, it is filtered out". The
clusterer's join radius (person-sized, 20 px) splits a 70 px car into several clusters
along its contour, and sensor noise, vibration and flicker make short-lived clusters that
vanish within tens of ms. Per package (never per event) this stage:

1. **merges** the clusterer's detections whose boxes, dilated by ``merge_gap_px``, overlap
   (connected components): one object, one box, an event-weighted centroid (steps 1-2:
   ``payload/clustering/_gate_merge.py``);
2. drops groups larger than ``max_size_m`` on the ground (``max_size_m * focal_px /
   altitude_m`` px: sweeping light pools, flicker regions) and notes the live corner tracks
   (ids) inside each group's box; the support bar is ``min_corner_tracks`` in image space
   and ``min_corner_tracks_ground`` while the ground check (6) runs;
3. **associates** groups with the objects of earlier packages (box overlap, dilated by
   ``assoc_margin_px``, against each object's constant-velocity predicted box), opening new
   objects for the rest and forgetting objects without a *supported* sighting for
   ``object_timeout_us`` (confirmed objects: not before ``hold_us``);
4. **accumulates support** per object over its last ``support_window_us`` (0 = this
   package only, the default: docs/detection.md has the measurements): the distinct
   corner tracks seen in it and its events. A 7x9 px person carries fewer than
   ``min_corner_tracks`` live tracks in most packages but more over 200-300 ms, and a noise
   blob lives tens of ms (measured: swaying vegetation accumulates as fast, its tracks are
   reborn with new ids);
5. **confirms** an object once it is supported, its supported sightings span at least
   ``min_persistence_us`` of stream time in ``min_hits`` packages and its centroid has
   travelled at least ``min_travel_px`` (vegetation sways in place, intruders translate);
6. with a camera model and telemetry (``ground``: the tracking stage's geolocator and
   telemetry history), **checks motion on the ground**: each sighting's centroid is put on
   the ground with the pose at its time, and the object is reported only while its net
   ground travel over ``ground_window_us`` (LSQ velocity x span) reaches
   ``min_ground_travel_m`` and ``min_travel_snr`` standard errors (scatter about the line;
   ``payload/clustering/_gate_motion.py``).
   Hover drift and vibration cancel; vegetation and shadows sway about a fixed ground point.
   Faster than ``max_ground_speed_mps`` is no intruder (``gate_too_fast``: groups hopping
   between texture patches under fast ego-motion), and while the camera moves a group cut
   by the sensor's edge (``border_margin_px``) has its centroid pinned there: it is not
   reported unless it passed away from the edge (``gate_at_border``).
   Without camera model or telemetry (a fixed camera, real files) the same travel test runs
   on the centroid in the image, scaled to metres at the mission altitude
   against ``image_min_travel_m`` (``gate_static_image``): a twinkling light or a swaying
   limb stays in place; with the camera's IMU (``note_imu``, ``imu_to_camera``) each
   centroid is first derotated by the integrated gyro, so a turning camera's scenery stays
   in place too (``payload/clustering/_gate_gyro.py``). With
   ``clutter_min_deaths`` > 0, a ground clutter map also holds back objects born in a cell
   where static objects keep dying (swaying crowns respawn groups in place; a walker crosses
   a cell once) until they are ``clutter_escape_m`` from their birth point
   (``gate_ground_clutter``);
   With or without the ground check, an object larger than ``polarity_min_size_m`` whose
   APM-kept events in its boxes are significantly one-sided (``max_polarity_imbalance``,
   ``polarity_min_z``, decayed over ``polarity_window_us``) is not reported either: an
   illumination edge, not a solid object (``payload/clustering/_gate_rules.py``; it needs
   the events, ``process(..., events)``); and an object most of whose events
   (``max_light_edge_share``) lie in cells whose neighbourhood fires one polarity only is a
   light edge at any size (``gate_light_edge``, ``LightEdgeMap``); and an object whose
   corner tracks move slower than ``min_texture_speed_ratio`` of its centroid is a box
   sliding over the ground's own texture, a light pool or a shadow's rim
   (``gate_static_texture``, ``payload/clustering/_gate_texture.py``), judged only while the
   camera's ground footprint is nearly still (``still_camera_max_speed_mps``);
7. **reports** a confirmed object while it was supported within the last ``hold_us``: its
   measured box (with the members' spread, ``spread_px``, from which the tracker makes the
   object's compact box) when a group matched it in this package, else its predicted box
   (last box
   moved at the centroid velocity over the support window, cut at the sensor's edge; not
   reported once wholly off the sensor), like a tracker coasting. At
   night a walker's clusters drop out for 100-300 ms at a time (``hold_us`` = 0: off).
   Reports of objects that move in lockstep within ``lockstep_gap_m`` of each other, faster
   than a walker (over the ground when the ground check runs), are one report (the parts
   of a car, its headlight pool): the union box under the oldest id.

Published detections carry the object id as ``cluster_id`` (stable across packages, never
reused), which is what scoring's deduplication and the tracker want. Drops are counted in
``stats.dropped``: ``gate_merged`` (detections merged into another's group: the other
counters count groups), ``gate_few_corner_tracks`` (groups without accumulated support, not
held), ``gate_too_large``, ``gate_unconfirmed``, ``gate_static_ground`` (confirmed but not
translating on the ground), ``gate_static_image`` (the same in the image, no pose),
``gate_one_polarity`` (an illumination edge), ``gate_light_edge`` (its local version),
``gate_static_texture`` (static corners under a moving box), ``gate_too_fast``,
``gate_at_border``,
``gate_lockstep_merged`` (reports merged into another) (per package); ``stats.gauges["held"]``
counts the predicted (coasted) detections of the last package, ``held_total`` all of them,
so that ``events_in + held_total = events_out + sum(dropped)``.
"""

from __future__ import annotations

import math
from collections import Counter, deque
from dataclasses import dataclass, field

import numpy as np

from payload._imu_kernels import integrate_gyro
from payload.clustering._gate_gyro import GyroAttitude
from payload.clustering._gate_kernels import box_polarity_counts
from payload.clustering._gate_merge import Group, GroupMerger
from payload.clustering._gate_motion import MotionCheck, MotionState
from payload.clustering._gate_rules import (
    CentroidPath,
    LightEdgeMap,
    PolarityCount,
    merge_lockstep,
)
from payload.clustering._gate_texture import TextureMotion, TrackOrigins
from payload.clustering.clusterer import CornerInput
from payload.clustering.ground import GroundFrame, lsq_velocity
from payload.config.schema import DetectionGateConfig
from payload.detection import Detection
from payload.events import EventArray, Sensor
from payload.imu import ImuArray, axes_matrix
from payload.stage import StageStats

_EDGE_CELL_PX = 4  # the light-edge map's cell, as the APM's map
_CAMERA_SPEED_STEP_US = 50_000


@dataclass
class _Object:
    oid: int
    box: tuple[float, float, float, float]
    t_first_us: int
    t_last_us: int
    c0: tuple[float, float]
    hits: int = 1
    travel_px: float = 0.0
    confirmed: bool = False
    t_supported_us: int = -(2**62)
    """last package end at which the accumulated support passed (µs)."""
    t_first_supported_us: int = -1
    """first group time (µs) with support: persistence counts from here."""
    supported_hits: int = 0
    t_alive_us: int = 0
    """time (µs) of the first sighting or of the last supported one: the timeout counts
    from here, so unsupported blobs next to an object do not keep it alive."""
    last: Detection | None = None
    """last matched group (the box that predictions start from)."""
    vel_px_per_us: tuple[float, float] = (0.0, 0.0)
    hist: deque[tuple[int, np.ndarray, int, tuple[float, float]]] = field(default_factory=deque)
    """(t_us, corner-track ids, events, centroid px) of the matched groups in the window."""
    motion: MotionState = field(default_factory=MotionState)
    """sightings and verdict of the motion check (``_gate_motion``)."""
    polarity: PolarityCount | None = None
    """ON / OFF events in the matched boxes, decayed over ``polarity_window_us``."""
    edge: PolarityCount | None = None
    """(light-edge, other) events of the matched boxes' cells, decayed likewise."""
    path: CentroidPath | None = None
    """centroids of the matched groups in ``lockstep_window_us``."""
    texture: TextureMotion | None = None
    """decayed (tracks' speed, centroid speed) of the sightings, for the texture rule."""

    def predicted_box(self, t_us: int) -> tuple[float, float, float, float]:
        dt = t_us - self.t_last_us
        dx, dy = self.vel_px_per_us[0] * dt, self.vel_px_per_us[1] * dt
        x0, y0, x1, y1 = self.box
        return (x0 + dx, y0 + dy, x1 + dx, y1 + dy)


def compile_kernels() -> None:
    """Compile (or load) the polarity kernel: it runs only for groups larger than a person,
    which the warm-up scene (``payload.warmup``) does not make; and the gyro integration,
    which only a replay with IMU samples and no pose runs (not at its first package)."""
    box_polarity_counts(np.zeros((1, 8), np.int16), np.zeros((1, 4)), np.zeros((1, 2), np.int64))
    integrate_gyro(np.zeros(1, np.int64), np.zeros((1, 3)), np.eye(3), 0, np.empty((1, 3, 3)))


class DetectionGate:
    """Stage ``detection_gate``: ``process(detections, corner_tracks, t_end_us) -> list``.

    :param cfg: the ``detection`` config section.
    :param sensor: geometry (kept for the stage contract; all sizes are in px).
    :param ground: the tracking stage's geolocator + telemetry (``TrackingStage.ground_frame``)
        for the ground-motion check; ``None`` (no camera model) keeps the gate in image space.
    """

    name = "detection_gate"

    def __init__(self, cfg: DetectionGateConfig, sensor: Sensor,
                 ground: GroundFrame | None = None, imu_axes: str | None = None) -> None:
        self.cfg = cfg
        # the IMU's axes in camera axes: the config's, or with 'auto' the recording's own
        # statement (``imu_axes``, RecordingInfo.extra['imu_to_camera']); None: no derotation
        spec = imu_axes if cfg.imu_to_camera == "auto" else cfg.imu_to_camera
        self._imu_axes = None if spec in (None, "off") else axes_matrix(spec)
        self.ground = ground if cfg.ground_validation else None
        self.sensor = sensor
        self.stats = StageStats(self.name)
        self._held_total = 0  # coasted reports since built (gauge ``held_total``)
        self._objects: list[_Object] = []
        # per group of the last package: its box, what the gate did with it ("reported" or
        # the drop reason) and its object's motion state, for diagnostics
        # (scripts/diagnose_detection.py)
        self.last_verdicts: list[tuple[tuple[float, float, float, float], str, MotionState]] = []
        self._next_id = 0
        # ground size -> px for a nadir camera at the mission altitude
        self._max_size_px = cfg.max_size_m * cfg.focal_px / cfg.altitude_m
        self._polarity_min_px = cfg.polarity_min_size_m * cfg.focal_px / cfg.altitude_m
        self._lockstep_gap_px = cfg.lockstep_gap_m * cfg.focal_px / cfg.altitude_m
        self._m_per_px = cfg.altitude_m / cfg.focal_px
        self._motion = MotionCheck(cfg, self.ground, self._m_per_px)
        self._edges = (LightEdgeMap(sensor.width_px, sensor.height_px, _EDGE_CELL_PX,
                                    cfg.light_edge_window_cells, cfg.light_edge_decay_us,
                                    cfg.light_edge_imbalance, cfg.light_edge_min_events)
                       if cfg.max_light_edge_share < 1.0 else None)
        self._origins = TrackOrigins() if cfg.min_texture_speed_ratio > 0 else None
        self._texture_live = False
        self._moving, self._moving_t_us = False, -(2**62)
        self._gyro: GyroAttitude | None = None
        self._merger = GroupMerger(cfg, self._max_size_px, self._polarity_min_px,
                                   self._origins, self.stats)

    def note_imu(self, imu: ImuArray) -> None:
        """The package's camera IMU samples: integrated for the image-frame check's
        derotation (``imu_to_camera``; ``_gate_gyro``)."""
        if not len(imu) or self._imu_axes is None or self._motion.on_ground:
            return  # (with a pose the ground check runs; a new orientation history starts
            # when the pose goes away, as the objects' samples restart then anyway)
        if self._gyro is None:
            self._gyro = GyroAttitude(self.cfg.focal_px, self.sensor.width_px / 2,
                                      self.sensor.height_px / 2,
                                      2 * self.cfg.ground_window_us + 100_000,
                                      self._imu_axes)
            self._motion.gyro = self._gyro
        self._gyro.add(imu)
        self.stats.gauges["imu_samples"] = float(self._gyro.samples)
        if self._gyro.skipped:
            self.stats.gauges["imu_nonfinite_skipped"] = float(self._gyro.skipped)

    @property
    def n_objects(self) -> int:
        return len(self._objects)

    def process(self, dets: list[Detection], corner_tracks: CornerInput, t_end_us: int,
                events: EventArray | None = None) -> list[Detection]:
        """``events``: the package's APM-kept events, for the polarity check (without them
        the check is off)."""
        with self.stats.timed() as io:
            groups = self._merger.merge(dets, corner_tracks, t_end_us)
            if events is not None and groups and self.cfg.max_polarity_imbalance < 1.0:
                self._merger.count_polarity(groups, events)
            if events is not None and self._edges is not None:
                # every package, groups or not: the cells' counts decay and refill
                self._edges.update(events["x"], events["y"], events["p"], t_end_us)
                for g in groups:
                    g.edge, g.cell_events = self._edges.edge_counts(g.det.box_px)
            out = self._persist(groups, t_end_us)
            io[:] = [len(dets), len(out)]
        self.stats.gauges["objects"] = float(len(self._objects))
        # 1: the motion check runs on the ground (a camera model and telemetry), 0: in the image
        self.stats.gauges["ground_frame"] = float(self._motion.on_ground)
        return out

    def _velocity_mps(self, o: _Object) -> tuple[float, float] | None:
        """The object's velocity for the lockstep rule, m/s: over the ground when the ground
        check runs (under ego-motion two walkers passing each other move fast and alike in
        the image), else its image velocity at the mission altitude (nadir camera)."""
        on_ground = o.motion.ground_samples
        if self._motion.on_ground and on_ground is not None:
            return lsq_velocity(on_ground)
        v = None if o.path is None else o.path.velocity_px_s()
        return None if v is None else (v[0] * self._m_per_px, v[1] * self._m_per_px)

    def _one_polarity(self, o: _Object) -> bool:
        """The object is larger than a person and its events are significantly one-sided:
        an illumination edge (``_gate_rules``). In low light the photoreceptor is slow to
        darken, so a lit walker fires ON at its front and little OFF behind: person-sized
        objects are exempt."""
        x0, y0, x1, y1 = o.box
        if o.polarity is None or (x1 - x0) * (y1 - y0) < self._polarity_min_px ** 2:
            return False
        return o.polarity.one_sided(self.cfg.max_polarity_imbalance, self.cfg.polarity_min_z)

    def _light_edge(self, o: _Object) -> bool:
        """Most of the object's events lie where the light changes (``_gate_rules``)."""
        if self._edges is None or o.edge is None:
            return False
        return o.edge.share_on(self.cfg.light_edge_min_events) > self.cfg.max_light_edge_share

    def _at_border(self, box: tuple[float, float, float, float]) -> bool:
        """The box comes within ``border_margin_px`` of the sensor's edge."""
        m = self.cfg.border_margin_px
        if m <= 0:
            return False
        x0, y0, x1, y1 = box
        return (x0 < m or y0 < m or x1 > self.sensor.width_px - m
                or y1 > self.sensor.height_px - m)

    def _camera_moving(self, t_end_us: int) -> bool:
        """The ground under the image centre moves faster than ``still_camera_max_speed_mps``
        (False without a pose: a fixed camera, a replayed file). Refreshed at most every
        ``_CAMERA_SPEED_STEP_US`` of stream time: a speed over a 0.5 s window changes
        little in 50 ms, and two poses and rays (~0.2 ms) per 2-10 ms package add up."""
        if not self._motion.on_ground:
            return False
        if t_end_us - self._moving_t_us < _CAMERA_SPEED_STEP_US:
            return self._moving
        assert self.ground is not None
        cfg = self.cfg
        v = self.ground.footprint_speed_mps(t_end_us, cfg.camera_speed_window_us,
                                            self.sensor.width_px / 2, self.sensor.height_px / 2)
        self._moving = v is not None and v > cfg.still_camera_max_speed_mps
        if v is not None:  # no speed yet (telemetry just came up): ask again next package
            self._moving_t_us = t_end_us
        return self._moving

    def _static_texture(self, o: _Object) -> bool:
        """The corners in its box stay while its box moves (``_gate_texture``)."""
        return (self._texture_live and o.texture is not None
                and o.texture.static_texture(self.cfg.min_texture_speed_ratio,
                                             self.cfg.texture_min_samples))

    # -- 3 - 6: association, accumulated support, confirmation, hold ------------------------
    def _associate(self, objs: list[_Object], taken: set[int], box: tuple[float, ...],
                   t_us: int, pred: dict[int, list[tuple[float, float, float, float]]]
                   ) -> int | None:
        """Best-overlapping free object; ``pred`` caches this package's predicted boxes per
        sighting time (an object changes only once taken, and objects born in this package
        are taken at birth, so a cached box of a free object is always current)."""
        m = self.cfg.assoc_margin_px
        bx0, by0, bx1, by1 = box
        best, best_ov = None, 0.0
        boxes = pred.get(t_us)
        if boxes is None:
            boxes = pred[t_us] = [o.predicted_box(t_us) for o in objs]
        for k, (ox0, oy0, ox1, oy1) in enumerate(boxes):
            if k in taken:
                continue
            ov = (max(0.0, min(bx1, ox1 + m) - max(bx0, ox0 - m))
                  * max(0.0, min(by1, oy1 + m) - max(by0, oy0 - m)))
            if ov > best_ov:
                best, best_ov = k, ov
        return best

    def _update(self, o: _Object, g: Group, t_end_us: int) -> tuple[int, int]:
        """Add a matched group to the object's history; (distinct tracks, events) in window."""
        d = g.det
        o.hist.append((d.t_us, g.track_ids, d.n_events, d.centroid_px))
        while o.hist and o.hist[0][0] < t_end_us - self.cfg.support_window_us:
            o.hist.popleft()
        if not o.hist:  # support_window_us = 0: this package alone
            o.hist.append((d.t_us, g.track_ids, d.n_events, d.centroid_px))
        t0, _, _, c0 = o.hist[0]
        dt = d.t_us - t0
        # velocity over the window (>= 50 ms so that centroid jitter does not dominate)
        o.vel_px_per_us = (((d.centroid_px[0] - c0[0]) / dt, (d.centroid_px[1] - c0[1]) / dt)
                           if dt >= 50_000 else (0.0, 0.0))
        # distinct ids: a set of Python ints counts what np.unique counts, cheaper on the
        # few-element arrays of one package
        n_tracks = len({i for h in o.hist for i in h[1].tolist()})
        return n_tracks, sum(h[2] for h in o.hist)

    def _persist(self, groups: list[Group], t_end_us: int) -> list[Detection]:
        cfg = self.cfg
        keep_confirmed_us = max(cfg.object_timeout_us, cfg.hold_us)
        objs = []
        for o in self._objects:
            if t_end_us - o.t_alive_us <= (keep_confirmed_us if o.confirmed
                                            else cfg.object_timeout_us):
                objs.append(o)
            else:
                self._motion.note_death(o.motion, t_end_us)
        taken: set[int] = set()
        out: list[Detection] = []
        unconfirmed = few = 0
        report_drops: Counter[str] = Counter()
        # With the ground check running, what stays in place is rejected there; in image space
        # corner support is the defence against vibration and flicker blobs.
        on_ground = self._motion.on_ground
        min_tracks = cfg.min_corner_tracks_ground if on_ground else cfg.min_corner_tracks
        pred: dict[int, list[tuple[float, float, float, float]]] = {}
        reported: list[_Object] = []
        # nothing to judge, no camera speed needed
        camera_moving = self._camera_moving(t_end_us) if objs or groups else False
        # the texture rule runs while on and the camera is (nearly) still over the ground
        self._texture_live = self._origins is not None and not camera_moving
        verdicts: list[tuple[tuple[float, float, float, float], str, MotionState]] = []
        for g in sorted(groups, key=lambda g: -g.det.n_events):
            d = g.det
            best = self._associate(objs, taken, d.box_px, d.t_us, pred)
            if best is None:
                o = _Object(self._next_id, d.box_px, d.t_us, d.t_us, d.centroid_px,
                            t_alive_us=d.t_us)
                self._next_id += 1
                objs.append(o)
                taken.add(len(objs) - 1)
            else:
                o = objs[best]
                taken.add(best)
                o.box, o.t_last_us, o.hits = d.box_px, max(o.t_last_us, d.t_us), o.hits + 1
                o.travel_px = max(o.travel_px, float(np.hypot(d.centroid_px[0] - o.c0[0],
                                                              d.centroid_px[1] - o.c0[1])))
            n_tracks, n_events = self._update(o, g, t_end_us)
            # the edge pins a cut group's centroid only while the scene flows through it
            self._motion.update(o.motion, d.centroid_time_us, d.centroid_px, t_end_us,
                                camera_moving and self._at_border(d.box_px))
            if o.polarity is None:
                o.polarity = PolarityCount(cfg.polarity_window_us)
                o.edge = PolarityCount(cfg.polarity_window_us)
                o.path = CentroidPath(cfg.lockstep_window_us)
            assert o.edge is not None
            o.edge.add(g.edge, g.cell_events - g.edge, d.t_us)
            assert o.path is not None
            o.polarity.add(g.on, g.off, d.t_us)
            o.path.add(d.t_us, d.centroid_px[0], d.centroid_px[1], t_end_us)
            if self._texture_live and math.isfinite(g.track_speed_px_s):
                v = o.path.velocity_px_s()
                if v is not None:
                    if o.texture is None:
                        o.texture = TextureMotion(cfg.texture_decay_us)
                    o.texture.add(g.track_speed_px_s, math.hypot(*v), d.t_us)
            o.last = d
            if n_tracks >= min_tracks and n_events >= cfg.min_support_events:
                o.t_supported_us = t_end_us
                o.supported_hits += 1
                o.t_alive_us = d.t_us
                if o.t_first_supported_us < 0:
                    o.t_first_supported_us = d.t_us
            if not o.confirmed:
                # persistence of *supported* sightings: a blob that lingered unsupported and
                # then caught 3 tracks once is not an object yet
                o.confirmed = (o.t_supported_us == t_end_us
                               and o.t_last_us - o.t_first_supported_us >= cfg.min_persistence_us
                               and o.supported_hits >= cfg.min_hits
                               and o.travel_px >= cfg.min_travel_px)
            if not o.confirmed:
                if o.t_supported_us == t_end_us:
                    unconfirmed += 1
                    verdicts.append((d.box_px, "gate_unconfirmed", o.motion))
                else:
                    few += 1
                    verdicts.append((d.box_px, "gate_few_corner_tracks", o.motion))
                continue
            if t_end_us - o.t_supported_us > cfg.hold_us:
                few += 1
                verdicts.append((d.box_px, "gate_few_corner_tracks", o.motion))
                continue
            reason = self._motion.verdict(o.motion, o.t_last_us)
            if reason is None and self._one_polarity(o):
                reason = "gate_one_polarity"
            if reason is None and self._light_edge(o):
                reason = "gate_light_edge"
            if reason is None and self._static_texture(o):
                reason = "gate_static_texture"
            if reason is not None:
                report_drops[reason] += 1
                verdicts.append((d.box_px, reason, o.motion))
                continue
            verdicts.append((d.box_px, "reported", o.motion))
            out.append(Detection(d.t_us, d.box_px, d.centroid_px, d.n_events, n_tracks,
                                 d.score, o.oid, d.centroid_t_us, d.spread_px))
            reported.append(o)
        held = 0
        for k, o in enumerate(objs):
            # confirmed, unmatched in this package, supported recently: coast on the prediction
            if (k in taken or not o.confirmed or o.last is None
                    or t_end_us - o.t_supported_us > cfg.hold_us
                    or self._motion.verdict(o.motion, o.t_last_us) is not None
                    or self._one_polarity(o) or self._light_edge(o)
                    or self._static_texture(o)):
                continue
            box = o.predicted_box(t_end_us)
            cx = (o.last.centroid_px[0] + box[0] - o.box[0])
            cy = (o.last.centroid_px[1] + box[1] - o.box[1])
            # the prediction coasts on past the sensor's edge: a detection's box lies on the
            # sensor (DESIGN.md section 3), and one wholly off it has left the view
            w, h = self.sensor.width_px, self.sensor.height_px
            box = (min(max(box[0], 0.0), w), min(max(box[1], 0.0), h),
                   min(max(box[2], 0.0), w), min(max(box[3], 0.0), h))
            if box[2] <= box[0] or box[3] <= box[1]:
                continue
            cx, cy = min(max(cx, box[0]), box[2]), min(max(cy, box[1]), box[3])
            out.append(Detection(t_end_us, box, (cx, cy), 0, 0, o.last.score, o.oid))
            reported.append(o)
            held += 1
        self._objects = objs
        self.last_verdicts = verdicts
        if self._lockstep_gap_px > 0 and len(out) > 1:
            out, merged = merge_lockstep(
                out, [self._velocity_mps(o) for o in reported], cfg.lockstep_min_speed_mps,
                cfg.lockstep_max_dv, self._lockstep_gap_px, self._max_size_px)
            self.stats.drop("gate_lockstep_merged", merged)
        self.stats.drop("gate_unconfirmed", unconfirmed)
        self.stats.drop("gate_few_corner_tracks", few)
        for reason in ("gate_at_border", "gate_static_ground", "gate_static_image",
                       "gate_too_fast", "gate_ground_clutter", "gate_one_polarity",
                       "gate_light_edge", "gate_static_texture"):
            self.stats.drop(reason, report_drops[reason])
        self.stats.gauges["held"] = float(held)
        # coasted reports come out with no detection in: without their running total the
        # counters could not say events_in + held_total = events_out + dropped
        self._held_total += held
        self.stats.gauges["held_total"] = float(self._held_total)
        return sorted(out, key=lambda d: d.cluster_id)
