"""One pass over a flight log: the paths an exporter draws (a private helper of ``payload.export``).

What is kept, and why:

- **tracks**: the points of every track while it was *reported* (confirmed or coasting, what
  an operator saw); tentative tracks never reached an operator and are left out. A point
  carries the track's ground fix when geolocation ran; without telemetry (a bench
  recording) a track has image positions only, which the CSV keeps and the map formats
  count as ``image_only``.
- **vehicle**: the autopilot's (or the simulator's) position from ``/telemetry``.
- **alerts** that carry a position (new intruder, intruder lost).
- **truth** paths from ``/truth/location`` (simulated flights), only when asked for: an
  export handed to an operator should not mix the simulator's answer into the findings.

``min_interval_s`` thins each path to at most one point per interval (the first and last
points always stay; a track's fixes are a path of their own, see :func:`thin_track`): the
tracker reports every package (30-125 Hz), which draws the same line on a map at ten
times the size of 5 Hz.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from payload.alerts import Alert
from payload.recording import channels as ch
from payload.recording.reader import LogReader, rotated_part_of
from payload.records import RecordingInfo
from payload.track import Track, TrackStatus

TRACKS_TOPIC = "/tracks"
ALERTS_TOPIC = "/alerts"
_TOPICS = {TRACKS_TOPIC, ALERTS_TOPIC, ch.TELEMETRY_TOPIC}


@dataclass(frozen=True, slots=True)
class PathPoint:
    """One point of a path. ``utc_ns`` is the host's wall clock when the record was logged
    (the MCAP ``publish_time``): flight time on the payload, replay time for a replay."""

    t_us: int
    utc_ns: int
    lat_deg: float = math.nan
    lon_deg: float = math.nan
    alt_m: float = math.nan
    horizontal_accuracy_m: float = math.nan
    velocity_east_mps: float = math.nan
    velocity_north_mps: float = math.nan
    x_px: float = math.nan
    y_px: float = math.nan
    status: str = ""
    hits: int = 0
    score: float = math.nan

    @property
    def has_fix(self) -> bool:
        """A position a map can draw: finite and on the globe."""
        return (math.isfinite(self.lat_deg) and math.isfinite(self.lon_deg)
                and -90 <= self.lat_deg <= 90 and -180 <= self.lon_deg <= 180)


@dataclass
class TrackPath:
    track_id: int
    points: list[PathPoint] = field(default_factory=list)
    ended: bool = False  # the tracker reported it deleted before the log ends

    @property
    def fixes(self) -> list[PathPoint]:
        return [p for p in self.points if p.has_fix]


@dataclass
class FlightPaths:
    """What one log holds for a map (see the module docstring)."""

    path: str
    info: RecordingInfo
    tracks: dict[int, TrackPath] = field(default_factory=dict)
    vehicle: list[PathPoint] = field(default_factory=list)
    truth: dict[int, list[PathPoint]] = field(default_factory=dict)
    alerts: list[tuple[Alert, int]] = field(default_factory=list)  # (alert, utc_ns)
    tentative_tracks: int = 0  # never reported, left out
    unreadable_records: int = 0
    damage: str | None = None
    warnings: list[str] = field(default_factory=list)

    @property
    def geolocated_tracks(self) -> list[TrackPath]:
        return [tp for tp in self.tracks.values() if tp.fixes]

    @property
    def image_only_tracks(self) -> list[TrackPath]:
        return [tp for tp in self.tracks.values() if not tp.fixes]


def track_point(tr: Track, utc_ns: int) -> PathPoint:
    """One point of ``tr``'s path (its ground fix when it has one, and its image position)."""
    g = tr.geo
    x, y = tr.position_px
    common: dict[str, Any] = {"t_us": tr.t_us, "utc_ns": utc_ns, "x_px": x, "y_px": y,
                              "status": tr.status.value, "hits": tr.hits, "score": tr.score}
    if g is None:
        return PathPoint(**common)
    return PathPoint(lat_deg=g.lat_deg, lon_deg=g.lon_deg, alt_m=g.alt_m,
                     horizontal_accuracy_m=g.horizontal_accuracy_m,
                     velocity_east_mps=g.velocity_east_mps,
                     velocity_north_mps=g.velocity_north_mps, **common)


def thin(points: list[PathPoint], min_interval_us: int) -> list[PathPoint]:
    """At most one point per ``min_interval_us`` of stream time, first and last kept."""
    if min_interval_us <= 0 or len(points) <= 2:
        return list(points)
    out = [points[0]]
    for p in points[1:-1]:
        if p.t_us - out[-1].t_us >= min_interval_us:
            out.append(p)
    out.append(points[-1])
    return out


def thin_track(points: list[PathPoint], min_interval_us: int) -> list[PathPoint]:
    """:func:`thin` applied to a track's fixes and to its fix-less points as two paths.

    Thinned as one path, a track whose first and last points lack a fix (geolocation not
    yet or no longer possible) kept only those two: its fixes, the path a map draws, were
    cut at both ends, and a short track vanished from the map as if it had none."""
    fixed = thin([p for p in points if p.has_fix], min_interval_us)
    bare = thin([p for p in points if not p.has_fix], min_interval_us)
    return sorted([*fixed, *bare], key=lambda p: p.t_us)


def _truth_id(frame_id: str) -> int | None:
    prefix = "truth_"
    if frame_id.startswith(prefix) and frame_id[len(prefix):].isdigit():
        return int(frame_id[len(prefix):])
    return None


def collect(log: str | Path, min_interval_s: float = 0.2, truth: bool = False) -> FlightPaths:
    """Read ``log`` (a rotated log's first file reads all its parts) in one pass.

    A log cut by a crash gives everything before the damage, with a warning; it raises
    ``CorruptFileError`` only when nothing usable precedes it (not a payload log).
    """
    if not math.isfinite(min_interval_s) or min_interval_s < 0:
        raise ValueError(f"min_interval_s must be >= 0, got {min_interval_s}")
    reader = LogReader(log, strict=False)
    out = FlightPaths(str(log), reader.info)
    part = rotated_part_of(log)
    if part is not None:  # it reads on from there: the flight's start is not in the export
        out.warnings.append(f"{log} is part {part[0]} of the rotated log {part[1]}: exported "
                            f"without the start of the flight; export {part[1].name} for all "
                            "of it")
    tentative: set[int] = set()
    topics = _TOPICS | ({ch.TRUTH_LOCATION_TOPIC} if truth else set())
    for m in reader.iter_messages(topics):
        try:
            obj = json.loads(m.data)
            if m.topic == TRACKS_TOPIC:
                for d in obj["tracks"]:
                    tr = Track.from_json(d)
                    if tr.is_reported:
                        tp = out.tracks.setdefault(tr.track_id, TrackPath(tr.track_id))
                        tp.points.append(track_point(tr, m.publish_time_ns))
                    elif tr.status is TrackStatus.DELETED and tr.track_id in out.tracks:
                        out.tracks[tr.track_id].ended = True
                    elif tr.status is TrackStatus.TENTATIVE:
                        tentative.add(tr.track_id)
            elif m.topic == ALERTS_TOPIC:
                alert = Alert.from_json(obj)
                if alert.lat_deg is not None and alert.lon_deg is not None:
                    out.alerts.append((alert, m.publish_time_ns))
            elif m.topic == ch.TELEMETRY_TOPIC:
                out.vehicle.append(PathPoint(int(obj["t_us"]), m.publish_time_ns,
                                             float(obj["lat_deg"]), float(obj["lon_deg"]),
                                             float(obj["alt_m"])))
            else:  # /truth/location: foxglove.LocationFix, frame_id truth_<id>
                tid = _truth_id(str(obj.get("frame_id", "")))
                if tid is not None:
                    out.truth.setdefault(tid, []).append(PathPoint(
                        m.log_time_ns // 1000, m.publish_time_ns, float(obj["latitude"]),
                        float(obj["longitude"]), float(obj["altitude"])))
        except (KeyError, TypeError, ValueError) as exc:  # JSONDecodeError is a ValueError
            out.unreadable_records += 1
            if out.unreadable_records == 1:
                out.warnings.append(f"unreadable {m.topic} record at byte {m.offset}: "
                                    f"{type(exc).__name__}: {exc}")
    if out.unreadable_records > 1:
        out.warnings.append(f"{out.unreadable_records} unreadable records skipped in total")
    if reader.damage is not None:
        out.damage = str(reader.damage)
        out.warnings.append("log damaged (cut by a crash, or still being written): exported "
                            f"up to the damage: {reader.damage}")
    if truth and not out.truth:
        out.warnings.append("no ground truth positions in the log (/truth/location: simulated "
                            "flights with an origin only)")
    out.tentative_tracks = len(tentative - set(out.tracks))
    step_us = round(min_interval_s * 1e6)
    for tp in out.tracks.values():
        tp.points = thin_track(tp.points, step_us)
    out.vehicle = thin(out.vehicle, step_us)
    out.truth = {k: thin(v, step_us) for k, v in out.truth.items()}
    return out
