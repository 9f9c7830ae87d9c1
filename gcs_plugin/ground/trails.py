"""Where each vehicle's intruders have been: a short trail per reported track, for the live
map feed (``/live.kml``, ``/live.geojson``: Google Earth, QGIS, any GIS that refreshes a URL).

The vehicle's own path comes from its health reports (``vehicle_position``, ~1 Hz; the last
4 min). A trail keeps a point per ``step_s`` of the payload's stream time (``max_points``: 2 min at
0.5 s) while the track is reported (confirmed or coasting) with a ground fix. A track that
leaves the lists (deleted, or the payload gone) stays on the map ``keep_lost_s`` with
``ended`` set (also when its reports stop for ``stale_s``: the payload or the link gone), so
the operator sees where an intruder was last placed; then it is dropped.

A payload that restarts numbers its tracks from 1 again and its stream time from 0: the app
calls :meth:`Trails.payload_restarted` (the old run's trails are dropped, or its new #1 would
be drawn as a jump from the old #1). A fix older than its trail's head (stream time going
back, a restart not noticed yet) starts that trail afresh, counted in ``time_back``.
"""

from __future__ import annotations

import math
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Any

from payload.export._collect import FlightPaths, PathPoint, TrackPath, track_point
from payload.records import RecordingInfo
from payload.track import Track, TrackStatus


def _num(d: dict[str, Any], key: str) -> float:
    v = d.get(key)
    try:
        return float(v) if v is not None else math.nan
    except (TypeError, ValueError):
        return math.nan


@dataclass
class _Trail:
    points: deque[PathPoint]
    last_seen_s: float
    ended: bool = False


@dataclass
class Trails:
    """The trails of one vehicle's tracks (not thread-safe: :class:`FleetState` locks)."""

    step_s: float = 0.5
    max_points: int = 240
    keep_lost_s: float = 120.0
    stale_s: float = 5.0  # no report for this long: the track has ended as far as we know
    time_back: int = 0  # fixes older than their trail's head: the trail was started again
    _trails: dict[int, _Trail] = field(default_factory=dict)
    _vehicle: deque[PathPoint] = field(default_factory=lambda: deque(maxlen=240))

    def update_vehicle(self, pos: Any, utc_ns: int | None = None) -> None:
        """The vehicle's own position (health's ``vehicle_position``, ~1 Hz)."""
        if not isinstance(pos, dict):
            return
        t_us = _num(pos, "t_us")
        p = PathPoint(int(t_us) if math.isfinite(t_us) else 0,
                      time.time_ns() if utc_ns is None else utc_ns, _num(pos, "lat_deg"),
                      _num(pos, "lon_deg"), _num(pos, "alt_m"))
        if p.has_fix:
            self._vehicle.append(p)

    def update(self, tracks: list[dict[str, Any]], now_s: float | None = None,
               utc_ns: int | None = None) -> None:
        """One track list as received (``Track.to_json`` dicts)."""
        now_s = time.monotonic() if now_s is None else now_s
        utc_ns = time.time_ns() if utc_ns is None else utc_ns
        listed: set[int] = set()
        for d in tracks:
            try:
                tr = Track.from_json(d)
            except (KeyError, TypeError, ValueError):  # unreadable: not on the map
                continue
            listed.add(tr.track_id)
            trail = self._trails.get(tr.track_id)
            if not tr.is_reported:
                if trail is not None and tr.status is TrackStatus.DELETED:
                    trail.ended = True
                continue
            p = track_point(tr, utc_ns)
            if not p.has_fix:
                continue
            if trail is None:
                trail = self._trails[tr.track_id] = _Trail(deque(maxlen=self.max_points),
                                                           now_s)
            trail.last_seen_s, trail.ended = now_s, False
            pts = trail.points
            if pts and p.t_us < pts[-1].t_us:
                # not this track's past: another run's track of the same id (a payload
                # restart); joining them would draw a line between two intruders
                self.time_back += 1
                pts.clear()
            if len(pts) >= 2 and pts[-1].t_us - pts[-2].t_us < self.step_s * 1e6:
                pts[-1] = p  # the head has not made a step from the last kept point: it moves
            else:
                pts.append(p)
        for tid, trail in list(self._trails.items()):
            if tid not in listed:
                trail.ended = True
            if now_s - trail.last_seen_s > self.keep_lost_s:
                del self._trails[tid]

    def payload_restarted(self) -> None:
        """The payload restarted: its track ids name other intruders now. Its old trails go
        (the vehicle's own path stays: the drone flew on)."""
        self._trails.clear()

    def flight(self, vehicle: str, now_s: float | None = None) -> FlightPaths:
        """The trails as of ``now_s``: a track whose reports stopped ``stale_s`` ago (the
        payload or the link gone) counts as ended, and is dropped after ``keep_lost_s``."""
        now_s = time.monotonic() if now_s is None else now_s
        fp = FlightPaths(f"live:{vehicle}", RecordingInfo("live", vehicle, 0, 0),
                         vehicle=list(self._vehicle))
        for tid, trail in list(self._trails.items()):
            age_s = now_s - trail.last_seen_s
            if age_s > self.keep_lost_s:
                del self._trails[tid]
            elif trail.points:
                fp.tracks[tid] = TrackPath(tid, list(trail.points),
                                           trail.ended or age_s > self.stale_s)
        return fp
