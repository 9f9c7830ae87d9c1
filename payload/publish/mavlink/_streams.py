"""Periodic streams of the MAVLink camera component: heartbeat, tracking status (image and
geo), ONBOARD_COMPUTER_STATUS, the TUNNEL track list, ADSB_VEHICLE, and STATUSTEXT alerts
paced by a token bucket.

A mixin of :class:`payload.publish.mavlink.component.MavlinkCamera`, as
``payload.publish.mavlink._commands`` is: these run on its thread, read the state it owns
(declared below) and send through its ``_send``.
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from collections import deque
from collections.abc import Callable
from typing import Any

from payload.alerts import Alert
from payload.config.schema import MavlinkConfig
from payload.publish.mavlink import messages as enc
from payload.publish.mavlink._commands import GEO_STATUS_ID, IMAGE_STATUS_ID, ONBOARD_STATUS_ID
from payload.publish.mavlink._mav import mavlink
from payload.publish.mavlink.selection import PrimarySelector
from payload.publish.mavlink.sysinfo import HostMonitor
from payload.publish.mavlink.telemetry import TelemetryAssembler
from payload.stage import StageStats
from payload.track import Track, TrackStatus

_log = logging.getLogger(__name__)
_HEALTH_FLAGS = {
    "disk_full": mavlink.COMPUTER_STATUS_FLAGS_DISK_FULL,
    "cpu_throttle": mavlink.COMPUTER_STATUS_FLAGS_CPU_THROTTLE,
    "thermal_throttle": mavlink.COMPUTER_STATUS_FLAGS_THERMAL_THROTTLE,
    "under_voltage": mavlink.COMPUTER_STATUS_FLAGS_UNDER_VOLTAGE,
}


class PeriodicStreams:
    """What the component sends on its own, each stream at its period."""

    cfg: MavlinkConfig
    stats: StageStats
    intervals_s: dict[int, float]
    _lock: threading.Lock
    _health: dict[str, Any]
    _next_s: dict[str, float]
    _sel: PrimarySelector
    _tracks: list[Track]
    _tracks_sent: bool
    _tracks_mono: float
    _fresh_mono: float
    stale_since: float | None
    stale_episodes: int
    _stale_done_s: float
    _latency_s: deque[float]
    _telemetry: TelemetryAssembler
    _host: HostMonitor
    _track_list_seq: int
    _alerts: queue.Queue[tuple[Alert, float]]
    _alert_head: tuple[Alert, float] | None
    _link_up_mono: float
    _bucket: enc.TokenBucket
    _chunk_id: int
    alerts_done: int  # alerts finished: STATUSTEXT sent, or dropped (stale, queue full)
    # the component's methods: send one message (False when it failed), count a drop
    _send: Callable[[Any], bool]
    _drop: Callable[..., None]

    def _due(self, name: str, now: float, period_s: float) -> bool:
        if period_s <= 0:
            self._next_s.pop(name, None)
            return False
        nxt = self._next_s.get(name)
        if nxt is None or now >= nxt:
            # catch up without bursting after a stall
            self._next_s[name] = now + period_s if nxt is None or now - nxt > period_s \
                else nxt + period_s
            return True
        return False

    def _check_stale(self, now: float) -> bool:
        """True while the processing loop's last hand-over (or the start) is older than
        ``stale_after_s``: a hung pipeline or a stuck source leaves the last track list in
        place, and repeated with new list numbers it looked live to a MAVLink-only ground
        station. Entering and leaving it is logged, counted and told by a heartbeat at once."""
        bound = self.cfg.stale_after_s
        with self._lock:
            last = self._fresh_mono
            stale = bound > 0 and now - last > bound
            was = self.stale_since
            if stale == (was is not None):
                return stale
            episode_s = 0.0 if was is None else last - was  # to the update that ended it
            self.stale_since = last if stale else None
            if stale:
                self.stale_episodes += 1
            else:
                self._stale_done_s += episode_s
        if stale:
            _log.warning("MAVLink: no track update from the processing loop for %.1f s: "
                         "tracking status IDLE, track lists stopped, heartbeat CRITICAL",
                         now - last)
        else:
            _log.warning("MAVLink: track updates again after %.1f s: streams back to normal",
                         episode_s)
        # the new state goes out now, not a period later (and a fresh list on resuming)
        self._next_s.pop("heartbeat", None)
        if not stale:
            self._next_s.pop("tracklist", None)
        return stale

    def _periodic(self, now: float) -> None:
        stale = self._check_stale(now)
        if self._due("heartbeat", now, 1.0 / self.cfg.heartbeat_hz):
            with self._lock:
                degraded = bool(self._health.get("degraded"))
            state = mavlink.MAV_STATE_CRITICAL if degraded or stale else mavlink.MAV_STATE_ACTIVE
            self._send(mavlink.MAVLink_heartbeat_message(
                mavlink.MAV_TYPE_CAMERA, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, state, 3))
        # each stream on its own: one that fails on some track must not stop the others
        # (the track list and the status messages after it in this order)
        # stale: the status streams go on, IDLE (a reader keeps the last value it got, so
        # stopping them left it ACTIVE), and what would repeat the old tracks stops
        if self._due("image", now, self.intervals_s[IMAGE_STATUS_ID]):
            self._guarded("image_status", lambda: self._send_image_status(stale))
        if self._due("geo", now, self.intervals_s[GEO_STATUS_ID]):
            self._guarded("geo_status", lambda: self._send_geo_status(stale))
        if self._due("onboard", now, self.intervals_s[ONBOARD_STATUS_ID]):
            self._guarded("onboard_status", self._send_onboard_status)
        if self._due("tracklist", now, self.cfg.track_list_period_s) and not stale:
            self._guarded("track_list", self._send_track_list)
        if self.cfg.adsb_enabled and self._due("adsb", now, self.cfg.adsb_period_s) \
                and not stale:
            self._guarded("adsb", self._send_adsb)

    def _guarded(self, name: str, send: Callable[[], None]) -> None:
        """``send()``; an exception is logged (first time per stream) and counted as
        ``internal_error_<name>``, and the other streams go on."""
        try:
            send()
        except Exception:
            if not self.stats.dropped.get(f"internal_error_{name}"):
                _log.exception("mavlink %s failed", name)
            self._drop(f"internal_error_{name}")

    def _send_adsb(self) -> None:
        with self._lock:
            tracks = self._tracks
        for t in tracks:
            if t.status is TrackStatus.CONFIRMED:
                msg = enc.adsb_vehicle(t, self.cfg.adsb_icao_base, self._telemetry.amsl_offset_m)
                if msg is not None:  # no (usable) fix
                    self._send(msg)

    def _send_image_status(self, stale: bool = False) -> None:
        with self._lock:
            primary = None if stale else self._sel.primary(self._tracks)
            fresh = not self._tracks_sent
            self._tracks_sent = True
            t_update = self._tracks_mono
        if self._send(enc.tracking_image_status(primary, self._sel)) and fresh:
            with self._lock:
                self._latency_s.append(time.monotonic() - t_update)

    def _send_geo_status(self, stale: bool = False) -> None:
        with self._lock:
            primary = None if stale else self._sel.primary(self._tracks)
        tel = self._telemetry.latest()
        self._send(enc.tracking_geo_status(primary, None if tel is None else tel.enu_m,
                                           self._telemetry.amsl_offset_m))

    def _send_track_list(self) -> None:
        # TUNNEL carries the whole list (docs/mavlink.md): MAVLink has no track-list message
        with self._lock:
            tracks = self._tracks
            primary = self._sel.primary(tracks)
        self._track_list_seq = (self._track_list_seq + 1) & 0xFF
        msgs, omitted = enc.track_list_tunnels(
            tracks, None if primary is None else primary.track_id, self._sel,
            self._track_list_seq, self.cfg.track_list_payload_type, self.cfg.track_list_max,
            self.alerts_done)
        if omitted:
            self._drop("track_list_truncated", omitted)
        for msg in msgs:
            self._send(msg)

    def _onboard_status(self) -> Any:
        """ONBOARD_COMPUTER_STATUS now, with the health flags (periodic and on request)."""
        with self._lock:
            flags = sum(f for k, f in _HEALTH_FLAGS.items() if self._health.get(k))
        return enc.onboard_computer_status(self._host.read(), flags)

    def _send_onboard_status(self) -> None:
        self._send(self._onboard_status())

    def _send_statustext(self, severity: int, text: str) -> None:
        """One text for the operator outside the alert queue (keep-in-view's start and stop:
        rare, answers to the operator's own commands), chunked like alerts. Counted in
        ``alerts_done`` like one: a ground station compares that count with the texts it
        received to tell how many it missed."""
        self._chunk_id = self._chunk_id % 65535 + 1
        msgs, truncated = enc.text_chunks(text, int(severity), self._chunk_id)
        if truncated:
            self._drop("statustext_truncated")
        for m in msgs:
            self._send(m)
        with self._lock:
            self.alerts_done += 1

    def _send_alerts(self, now: float) -> None:
        """Send queued alerts in order as the token bucket allows. One that has waited
        for tokens longer than ``statustext_max_delay_s`` is dropped (``statustext_stale``)
        instead: a burst is paced, not cut, so the operator's alert book does not miss the
        "lost" of an intruder whose "new" it showed. Time before the autopilot's system id
        was known does not count: those alerts go out once the link is up."""
        while True:
            if self._alert_head is None:
                try:
                    self._alert_head = self._alerts.get_nowait()
                except queue.Empty:
                    return
            alert, t_enq = self._alert_head
            if now - max(t_enq, self._link_up_mono) > self.cfg.statustext_max_delay_s:
                self._alert_head = None
                self._drop("statustext_stale")
                with self._lock:
                    self.alerts_done += 1
                continue
            if not self._bucket.take(now):
                return  # keeps its turn; _run wakes up when the next token is due
            self._alert_head = None
            self._chunk_id = self._chunk_id % 65535 + 1
            msgs, truncated = enc.statustext_chunks(alert, self._chunk_id)
            if truncated:
                self._drop("statustext_truncated")
            sent = [self._send(m) for m in msgs]
            with self._lock:
                self.alerts_done += 1
                if sent[0]:
                    self._latency_s.append(time.monotonic() - t_enq)
