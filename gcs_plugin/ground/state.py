"""What the ground app knows about the fleet: per vehicle presence, tracks, health and the
latest event frame; the alert feed with acknowledgement. Thread-safe (zenoh callbacks,
the HTTP server and the terminal view all touch it).

The snapshot says what is stale, for the views to mark: a payload whose token is there but
that sent nothing for ``stale_after_s`` (its pipeline hung, its publisher stopped), health
reports or a track list older than that, tracks of a payload that is gone. Shown as they
were, they made a silent payload look healthy with its intruders where they last were."""

from __future__ import annotations

import itertools
import threading
import time
from dataclasses import dataclass, field
from typing import Any

from gcs_plugin.ground.rules import Fired
from gcs_plugin.ground.trails import Trails
from payload.export._collect import FlightPaths


@dataclass(slots=True)
class Vehicle:
    """One payload as seen from the ground. Times are monotonic s; ``*_ns`` are wall ns."""

    name: str
    alive: bool = False
    alive_changed_s: float = 0.0
    last_msg_s: float = 0.0
    tracks: list[dict[str, Any]] = field(default_factory=list)
    tracks_seq: int = -1
    tracks_t_us: int = 0
    tracks_s: float = 0.0  # when the last track list came
    health: dict[str, Any] | None = None
    health_s: float = 0.0
    frame_jpeg: bytes = b""
    frame_meta: dict[str, Any] = field(default_factory=dict)
    frame_seq: int = -1
    gaps: int = 0  # messages lost, from sequence gaps
    last_seq: dict[str, int] = field(default_factory=dict)
    trails: Trails = field(default_factory=Trails)  # for the live map feed


@dataclass(slots=True)
class GroundAlert:
    """An alert raised on the ground (journaled, shown, acknowledged)."""

    alert_id: int
    rule: str
    vehicle: str
    subject: str
    text: str
    severity: int
    raised_ns: int
    detail: dict[str, Any]
    acked: bool = False
    acked_ns: int = 0

    def to_json(self) -> dict[str, Any]:
        return {"alert_id": self.alert_id, "rule": self.rule, "vehicle": self.vehicle,
                "subject": self.subject, "text": self.text, "severity": self.severity,
                "raised_ns": self.raised_ns, "detail": self.detail, "acked": self.acked,
                "acked_ns": self.acked_ns}


class FleetState:
    """The shared picture; every method takes the lock."""

    def __init__(self, keep_alerts: int = 1000, stale_after_s: float = 5.0) -> None:
        self._lock = threading.Lock()
        self.stale_after_s = stale_after_s  # older data is marked stale in the snapshot
        self.vehicles: dict[str, Vehicle] = {}
        self.alerts: list[GroundAlert] = []
        self.keep_alerts = keep_alerts
        self._ids = itertools.count(1)
        self.bad_messages = 0
        self.last_bad = ""
        self.journal_error: str | None = None  # the alert journal's last failed write

    def vehicle(self, name: str) -> Vehicle:
        # caller holds the lock
        v = self.vehicles.get(name)
        if v is None:
            v = self.vehicles[name] = Vehicle(name)
        return v

    def note_seq(self, name: str, kind: str, seq: int) -> None:
        with self._lock:
            v = self.vehicle(name)
            last = v.last_seq.get(kind)
            if last is not None and seq > last + 1:
                v.gaps += seq - last - 1
            v.last_seq[kind] = seq
            v.last_msg_s = time.monotonic()

    def set_presence(self, name: str, alive: bool) -> None:
        with self._lock:
            v = self.vehicle(name)
            v.alive = alive
            v.alive_changed_s = time.monotonic()

    def set_tracks(self, name: str, seq: int, t_us: int, tracks: list[dict[str, Any]]) -> None:
        with self._lock:
            v = self.vehicle(name)
            v.tracks, v.tracks_seq, v.tracks_t_us = tracks, seq, t_us
            v.tracks_s = time.monotonic()
            v.trails.update(tracks)

    def payload_restarted(self, name: str) -> None:
        """The payload restarted: its track ids start from 1 again, so the old run's trails
        must not be continued by the new run's tracks."""
        with self._lock:
            self.vehicle(name).trails.payload_restarted()

    def set_health(self, name: str, health: dict[str, Any]) -> None:
        with self._lock:
            v = self.vehicle(name)
            v.health, v.health_s = health, time.monotonic()
            v.trails.update_vehicle(health.get("vehicle_position"))

    def set_frame(self, name: str, seq: int, meta: dict[str, Any], jpeg: bytes) -> None:
        with self._lock:
            v = self.vehicle(name)
            v.frame_seq, v.frame_meta, v.frame_jpeg = seq, meta, jpeg

    def flights(self) -> dict[str, FlightPaths]:
        """Every vehicle's intruder trails (``gcs_plugin.ground.trails``), for the map feed."""
        with self._lock:
            return {v.name: v.trails.flight(v.name) for v in self.vehicles.values()}

    def frame(self, name: str) -> bytes:
        with self._lock:
            v = self.vehicles.get(name)
            return b"" if v is None else v.frame_jpeg

    def journal_failed(self, why: str | None) -> None:
        with self._lock:
            self.journal_error = why

    def bad(self, why: str) -> None:
        with self._lock:
            self.bad_messages += 1
            self.last_bad = why[:500]  # shown on every screen: a payload's text, bounded

    def add_alert(self, f: Fired) -> GroundAlert:
        with self._lock:
            a = GroundAlert(next(self._ids), f.rule, f.vehicle, f.subject, f.text, f.severity,
                            time.time_ns(), f.detail)
            self.alerts.append(a)
            if len(self.alerts) > self.keep_alerts:
                idx = next((i for i, x in enumerate(self.alerts) if x.acked), 0)
                del self.alerts[idx]
            return a

    def ack(self, alert_id: int | None) -> list[GroundAlert]:
        """Acknowledge one alert (``None``: all); returns those newly acknowledged."""
        now = time.time_ns()
        with self._lock:
            done = []
            for a in self.alerts:
                if not a.acked and (alert_id is None or a.alert_id == alert_id):
                    a.acked, a.acked_ns = True, now
                    done.append(a)
            return done

    def snapshot(self) -> dict[str, Any]:
        """JSON-able picture for the browser and the terminal view. ``silent_s``: how long
        an alive payload has sent nothing, once that is over ``stale_after_s`` (else None);
        ``health_stale`` / ``tracks_stale``: the report or list is older than that, or (the
        tracks) the payload is gone."""
        now = time.monotonic()
        old = self.stale_after_s
        with self._lock:
            vehicles = {}
            for v in self.vehicles.values():
                # since the token came back, if later: a dropout's silence is "lost", not this
                quiet_s = now - max(v.last_msg_s, v.alive_changed_s)
                tracks_age_s = None if v.tracks_seq < 0 else now - v.tracks_s
                vehicles[v.name] = {
                    "alive": v.alive, "alive_for_s": now - v.alive_changed_s,
                    "last_msg_age_s": None if not v.last_msg_s else now - v.last_msg_s,
                    "tracks": v.tracks, "tracks_seq": v.tracks_seq, "tracks_t_us": v.tracks_t_us,
                    "health": v.health,
                    "health_age_s": None if v.health is None else now - v.health_s,
                    "frame": ({"seq": v.frame_seq, **v.frame_meta} if v.frame_jpeg else None),
                    "gaps": v.gaps,
                    "silent_s": quiet_s if v.alive and quiet_s > old else None,
                    "health_stale": v.health is not None and now - v.health_s > old,
                    "tracks_age_s": tracks_age_s,
                    "tracks_stale": tracks_age_s is not None and (not v.alive
                                                                  or tracks_age_s > old),
                }
            return {"vehicles": vehicles, "alerts": [a.to_json() for a in self.alerts],
                    "unacked": sum(1 for a in self.alerts if not a.acked),
                    "bad_messages": self.bad_messages, "last_bad": self.last_bad,
                    "journal_error": self.journal_error}
