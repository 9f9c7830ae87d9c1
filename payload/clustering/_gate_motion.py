"""The detection gate's motion check: intruders translate, clutter stays in place.

With a camera model and telemetry (``GroundFrame``) each sighting's centroid is put on the
ground with the pose at its time, and an object is reported only while its net travel over
``ground_window_us`` (least-squares velocity x span) reaches ``min_ground_travel_m`` and
``min_travel_snr`` standard errors: hover drift and vibration cancel, vegetation and shadows
sway about a fixed ground point (``gate_static_ground``). A ground clutter map
(``clutter_min_deaths`` > 0) also holds back objects born where static ones keep dying
(``gate_ground_clutter``). Travel faster than ``max_ground_speed_mps`` is no intruder
(``gate_too_fast``), and while the camera moves a sighting at the sensor's edge does not
count: the edge pins a cut group's centroid while the scene flows through it
(``gate_at_border``).

Without a pose (no camera model, or no telemetry yet: a fixed camera, a replayed file) the
same test runs on the centroid in the image, scaled to metres at the mission altitude,
against ``image_min_travel_m`` (``gate_static_image``): a twinkling light or a limb swinging
in place is not an intruder. When telemetry comes up, an object's image sightings are
dropped and its travel restarts on the ground: pixels do not mix with metres.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field
from enum import Enum

import numpy as np

from payload.clustering._gate_gyro import GyroAttitude
from payload.clustering.ground import GroundFrame, ground_travel_m
from payload.config.schema import DetectionGateConfig


class MotionFrame(str, Enum):
    GROUND = "ground"  # camera model + telemetry: ENU metres
    IMAGE = "image"  # no pose: image px x (altitude / focal) metres


@dataclass
class MotionState:
    """One object's sightings for the motion check."""

    frame: MotionFrame | None = None
    """what ``samples`` holds (None: not sampled yet)."""
    samples: deque[tuple[int, float, float]] = field(default_factory=deque)
    """(t_us, a_m, b_m) of the centroids in ground_window_us: east/north on the ground, or
    image x/y scaled to metres at the mission altitude."""
    travel_m: float = 0.0
    """net travel (m) over the window; see ``ground_travel_m``."""
    travel_se_m: float = 0.0
    """standard error (m) of travel_m, from the scatter about the fitted line."""
    passed: bool = False
    """the check passed at the last verdict (kept with ``ground_latch``)."""
    birth_m: tuple[float, float] | None = None
    """ground point (east, north m) of the first sighting with a pose."""
    last_m: tuple[float, float] | None = None
    """ground point of the latest sighting with a pose."""
    at_border: bool = False
    """the latest sighting's box reached the sensor's edge (``border_margin_px``) while the
    camera moved."""
    ref_r: np.ndarray | None = None
    """image frame with the IMU: the camera's orientation at the first derotated sighting,
    the orientation its samples are projected in (None: samples are raw pixels)."""
    ref_epoch: int = -1
    """``GyroAttitude.epoch`` of ``ref_r`` (a gap in the IMU starts a new fixed frame)."""

    @property
    def ground_samples(self) -> deque[tuple[int, float, float]] | None:
        """The samples when they are on the ground, else None."""
        return self.samples if self.frame is MotionFrame.GROUND else None


class MotionCheck:
    """Per-gate motion check and clutter map (``DetectionGate`` owns one).

    :param cfg: the ``detection`` config section.
    :param ground: camera model + telemetry, or None (image check only).
    :param m_per_px: metres per image px at the mission altitude (nadir camera).
    """

    def __init__(self, cfg: DetectionGateConfig, ground: GroundFrame | None,
                 m_per_px: float) -> None:
        self.cfg = cfg
        self.ground = ground
        self._m_per_px = m_per_px
        self._clutter: dict[tuple[int, int], deque[int]] = {}
        self._clutter_swept_us = -(2**62)  # stream time of the last sweep of old deaths
        self.gyro: GyroAttitude | None = None
        """the camera's orientation from its IMU (set by the gate once samples come and
        ``imu_to_camera`` gives the axes): image-frame sightings are derotated with it."""

    @property
    def on_ground(self) -> bool:
        return self.ground is not None and self.ground.active

    def frame(self) -> MotionFrame | None:
        """Where travel is measured now (None: neither check is on)."""
        if self.on_ground:
            return MotionFrame.GROUND
        return MotionFrame.IMAGE if self.cfg.image_min_travel_m > 0 else None

    def update(self, m: MotionState, t_c_us: int, centroid_px: tuple[float, float],
               t_end_us: int, at_border: bool = False) -> None:
        """Add a sighting (centroid at its own instant ``t_c_us``: under ego-motion the pose
        at the package time would move the ground point by the vehicle's travel since) and
        refresh the net travel. A sighting ``at_border`` is not added: its centroid is
        pinned by the sensor's edge, not carried by the object."""
        m.at_border = at_border
        frame = self.frame()
        if frame is None:
            return
        if frame is not m.frame:
            m.samples.clear()
            m.frame = frame
        u, v = centroid_px
        if at_border:
            pass  # the window still slides below: old sightings leave
        elif frame is MotionFrame.IMAGE:
            u, v = self._derotated(m, t_c_us, u, v)
            m.samples.append((t_c_us, u * self._m_per_px, v * self._m_per_px))
        elif (p := self._ground_point(t_c_us, u, v)) is not None:
            m.samples.append((t_c_us, p[0], p[1]))
            m.last_m = p
            if m.birth_m is None:
                m.birth_m = p
        while m.samples and m.samples[0][0] < t_end_us - self.cfg.ground_window_us:
            m.samples.popleft()
        m.travel_m, m.travel_se_m = ground_travel_m(m.samples)

    def _derotated(self, m: MotionState, t_us: int, u: float, v: float) -> tuple[float, float]:
        """The sighting's pixel as the camera would see it in the object's reference
        orientation (``_gate_gyro``); the raw pixel without an orientation. The samples are
        restarted when they would mix the two, or two fixed frames, or when the camera has
        turned so far that the reference cannot project the ray."""
        g = self.gyro
        r = None if g is None else g.at(t_us)
        if g is None or r is None:
            if m.ref_r is not None:
                m.samples.clear()
                m.ref_r = None
            return u, v
        if m.ref_r is None or m.ref_epoch != g.epoch:
            m.samples.clear()
            m.ref_r, m.ref_epoch = r.copy(), g.epoch
        p = g.derotate(g.ray(r, u, v), m.ref_r)
        if p is None:
            m.samples.clear()
            m.ref_r = r.copy()
            return u, v
        return p

    def _ground_point(self, t_us: int, u: float, v: float) -> tuple[float, float] | None:
        assert self.ground is not None
        return self.ground.point(t_us, u, v)

    def verdict(self, m: MotionState, t_last_us: int) -> str | None:
        """None when the object may be reported, else the drop reason. Passes when neither
        check is on, and while the ground check has no pose for the object's sightings;
        not while the latest box is at the sensor's edge (``at_border``), unless the object
        passed away from it (an intruder leaving the view)."""
        if m.at_border and not m.passed:
            return "gate_at_border"
        frame = self.frame()
        if frame is None or frame is not m.frame or not m.samples:
            return None
        if m.passed and self.cfg.ground_latch:
            return None
        bar_m = (self.cfg.min_ground_travel_m if frame is MotionFrame.GROUND
                 else self.cfg.image_min_travel_m)
        m.passed = m.travel_m >= bar_m and m.travel_m >= self.cfg.min_travel_snr * m.travel_se_m
        if not m.passed:
            return ("gate_static_ground" if frame is MotionFrame.GROUND
                    else "gate_static_image")
        span_s = (m.samples[-1][0] - m.samples[0][0]) * 1e-6
        vmax = self.cfg.max_ground_speed_mps
        if vmax > 0 and span_s > 0 and m.travel_m > vmax * span_s:
            m.passed = False
            return "gate_too_fast"
        # the clutter map is a ground map: image cells of a drifting camera are no places
        if frame is MotionFrame.GROUND and self._in_clutter(m, t_last_us):
            return "gate_ground_clutter"
        return None

    # -- ground clutter map: where objects keep appearing and dying in place ----------------
    def note_death(self, m: MotionState, t_us: int) -> None:
        """An object is forgotten: mark its birth cell if it never moved on the ground."""
        if m.passed or m.birth_m is None or self.cfg.clutter_min_deaths <= 0:
            return
        self._clutter.setdefault(self._cell(m.birth_m), deque()).append(t_us)
        # a count prunes only the cells around a sighting: over a survey the cells flown
        # over once kept their deaths for the whole flight, one entry per static object.
        # A count asks at an object's last sighting, up to the time the gate keeps an
        # object before the deaths noted now: what it may still count is kept
        cfg = self.cfg
        memory_us = cfg.clutter_memory_us
        if t_us - self._clutter_swept_us >= memory_us:
            horizon = t_us - memory_us - max(cfg.object_timeout_us, cfg.hold_us)
            for cell, q in list(self._clutter.items()):
                while q and q[0] < horizon:
                    q.popleft()
                if not q:
                    del self._clutter[cell]
            self._clutter_swept_us = t_us

    def _cell(self, p: tuple[float, float]) -> tuple[int, int]:
        c = self.cfg.clutter_cell_m
        return (int(np.floor(p[0] / c)), int(np.floor(p[1] / c)))

    def _clutter_count(self, p: tuple[float, float], now_us: int) -> int:
        ix, iy = self._cell(p)
        horizon = now_us - self.cfg.clutter_memory_us
        n = 0
        for dx in (-1, 0, 1):
            for dy in (-1, 0, 1):
                q = self._clutter.get((ix + dx, iy + dy))
                if q:
                    while q and q[0] < horizon:
                        q.popleft()
                    n += len(q)
        return n

    def _in_clutter(self, m: MotionState, now_us: int) -> bool:
        """Born where static objects keep dying, and not (yet) escaped from there."""
        if self.cfg.clutter_min_deaths <= 0 or m.birth_m is None or m.last_m is None:
            return False
        if self._clutter_count(m.birth_m, now_us) < self.cfg.clutter_min_deaths:
            return False
        esc = float(np.hypot(m.last_m[0] - m.birth_m[0], m.last_m[1] - m.birth_m[1]))
        return esc < self.cfg.clutter_escape_m
