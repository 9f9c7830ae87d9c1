"""The payload as a MAVLink 2 camera component, on its own thread.

The processing loop only swaps shared state or enqueues (``update``, ``alert``,
``set_health``); the thread owns the link: it receives (heartbeats, telemetry, commands),
answers commands with COMMAND_ACK and sends the periodic messages. What cannot be sent is
counted in ``stats`` (a :class:`StageStats` named ``"mavlink"``), by reason.

Usage (the runner)::

    cam = MavlinkCamera(cfg.mavlink, sensor)
    cam.on_message = lambda direction, d: recorder.log_json(f"/mavlink/{direction}", d)
    cam.start()
    ...  # per package: cam.update(tracks, t_us); cam.alert(a) for each new alert
    cam.close()
"""

from __future__ import annotations

import logging
import os
import queue
import select
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from typing import Any

from payload.alerts import Alert
from payload.config.schema import KeepInViewConfig, MavlinkConfig
from payload.events import Sensor
from payload.publish.mavlink import messages as enc
from payload.publish.mavlink._commands import (
    GEO_STATUS_ID,
    IMAGE_STATUS_ID,
    ONBOARD_STATUS_ID,
    CommandHandlers,
)
from payload.publish.mavlink._guidance import GuidanceLink
from payload.publish.mavlink._mav import load_signing_key, open_connection
from payload.publish.mavlink._receive import Receiver
from payload.publish.mavlink._sendwatch import SendWatch, describe
from payload.publish.mavlink._streams import PeriodicStreams
from payload.publish.mavlink._tcp import TcpRelink, TcpServer
from payload.publish.mavlink.selection import PrimarySelector
from payload.publish.mavlink.sysinfo import HostMonitor
from payload.publish.mavlink.telemetry import TelemetryAssembler
from payload.records import TelemetrySample
from payload.stage import StageStats
from payload.track import Track

_log = logging.getLogger(__name__)
CLOCK_WINDOW_S = 2.0  # update()s over which the stream-time offset is the largest bound
MessageHook = Callable[[str, dict[str, Any]], None]
MAX_WAIT_S = 0.05  # longest select() sleep: bounds stop latency


class MavlinkCamera(Receiver, CommandHandlers, PeriodicStreams, GuidanceLink):
    """Camera component (MAV_COMP_ID_CAMERA by default) at the autopilot's system id.

    :param cfg: the ``mavlink`` config section.
    :param sensor: sensor geometry (normalises image coordinates; CAMERA_INFORMATION).
    :param storage_path: directory whose disk usage ONBOARD_COMPUTER_STATUS reports.
    :param keep_in_view: the ``keep_in_view`` section (None: its defaults, not allowed).
    """

    def __init__(self, cfg: MavlinkConfig, sensor: Sensor, storage_path: str = ".",
                 keep_in_view: KeepInViewConfig | None = None) -> None:
        self.cfg = cfg
        self.sensor = sensor
        self.stats = StageStats("mavlink")
        self.on_message: MessageHook | None = None
        self._key = load_signing_key(cfg.signing_key_path) if cfg.signing_key_path else None
        self._sel = PrimarySelector(sensor.width_px, sensor.height_px, cfg.pick_radius)
        self._telemetry = TelemetryAssembler(cfg.telemetry_history)
        self._host = HostMonitor(storage_path)
        self._lock = threading.Lock()
        self._tracks: list[Track] = []
        self._tracks_mono = 0.0
        self._tracks_sent = True
        # since when the loop's hand-over is awaited (start(), then each update()): the
        # thread reports stale streams when it is older than cfg.stale_after_s
        self._fresh_mono = time.monotonic()
        self.stale_since: float | None = None  # monotonic s of the last update while stale
        self.stale_episodes = 0
        self._stale_done_s = 0.0  # seconds of the stale episodes that ended
        self._clock_ref: tuple[int, float] | None = None  # (stream t_us, monotonic s)
        # (monotonic s, stream µs minus monotonic µs) of recent update()s, a sliding maximum
        self._offsets: deque[tuple[float, int]] = deque()
        self._last_stamp_us = -(2**62)  # the newest telemetry stamp (never back)
        self._health: dict[str, Any] = {}
        self._alerts: queue.Queue[tuple[Alert, float]] = queue.Queue(cfg.alert_queue_max)
        self._bucket = enc.TokenBucket(cfg.statustext_rate_hz, cfg.statustext_burst,
                                       time.monotonic())
        # the alert whose turn it is, waiting for a token (the thread's own; FIFO order)
        self._alert_head: tuple[Alert, float] | None = None
        self._chunk_id = 0
        self._track_list_seq = 0
        self.system_id = cfg.system_id  # 0 until learned from the autopilot's heartbeat
        self.intervals_s: dict[int, float] = {
            IMAGE_STATUS_ID: cfg.image_status_interval_s if cfg.stream_at_start else 0.0,
            GEO_STATUS_ID: cfg.geo_status_interval_s if cfg.stream_at_start else 0.0,
            ONBOARD_STATUS_ID: cfg.onboard_status_period_s,
        }
        self._next_s: dict[str, float] = {}
        self._latency_s: deque[float] = deque(maxlen=4096)
        self._t0 = time.monotonic()
        # since when alerts can go out (a system id known): their wait counts from then
        self._link_up_mono = self._t0
        self._conn: Any = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._wake_r, self._wake_w = os.pipe()
        os.set_blocking(self._wake_w, False)
        self.msgs_in = 0
        self.msgs_out = 0
        self._rx_backoff_s = 0.0  # pause after the last receive error (0: link healthy)
        self._rx_resume = 0.0  # monotonic time before which the link is not read
        self.link_reopens = 0  # serial device re-opened after a loss
        # the autopilot's GPS time minus the host clock (SYSTEM_TIME), None until it has one
        self.clock_offset_s: float | None = None
        self.system_time_samples = 0
        self._watch: SendWatch | None = None
        self._relink: TcpRelink | None = None  # tcp: links, reconnected off pymavlink's sleep
        # why sends fail now (None: they go out); read by the health report
        self.send_failure: str | None = None
        self._send_failures = 0  # in the current run of failures
        # alerts finished (sent, or dropped): the TUNNEL track list carries the count, so a
        # ground station can tell how many never reached it
        self.alerts_done = 0
        self._init_guidance(keep_in_view, sensor.width_px, sensor.height_px)

    # ---- processing-loop side: never blocks -------------------------------------------

    def update(self, tracks: Sequence[Track], t_us: int) -> None:
        """Hand over the current track list (stream time ``t_us``); latest wins."""
        now = time.monotonic()
        with self._lock:
            self._tracks = list(tracks)
            self._tracks_mono = self._fresh_mono = now
            self._tracks_sent = False
            if self._clock_ref is None:
                self._telemetry.anchor(t_us, int(now * 1e6))
            self._clock_ref = (self._stream_offset_us(t_us, now) + int(now * 1e6), now)
            self.stats.batches += 1
            self.stats.events_in += len(self._tracks)

    def _stream_offset_us(self, t_us: int, now: float) -> int:
        """Stream minus monotonic time, for stamping the link's telemetry (lock held).

        update() comes a processing delay after its package's end, so ``t_us - now`` is at
        most the true offset, by 10-40 ms and varying from package to package: anchored at
        each update() the stamps ran that far early and went back and forth, and the
        geolocation's history dropped the ones that went back. The largest of the last
        ``CLOCK_WINDOW_S`` is the update with the shortest delay: the closest bound, and
        steady (a stream faster than real time, as-fast-as-possible, makes it rise with each
        update, and the newest then wins)."""
        lb = t_us - int(now * 1e6)
        q = self._offsets
        while q and q[-1][1] <= lb:
            q.pop()
        q.append((now, lb))
        while q[0][0] < now - CLOCK_WINDOW_S:
            q.popleft()
        return q[0][1]

    def alert(self, alert: Alert) -> bool:
        """Queue an alert for STATUSTEXT; False (and counted) when the queue is full."""
        try:
            self._alerts.put_nowait((alert, time.monotonic()))
        except queue.Full:
            self._drop("alert_queue_full")
            with self._lock:
                self.alerts_done += 1
            return False
        try:
            os.write(self._wake_w, b"\0")
        except (BlockingIOError, OSError):
            pass  # the pipe is full: the thread is awake anyway
        return True

    def set_health(self, health: dict[str, Any]) -> None:
        """Health flags: ``degraded`` (heartbeat CRITICAL), ``disk_full``, ``cpu_throttle``,
        ``thermal_throttle``, ``under_voltage`` (ONBOARD_COMPUTER_STATUS flags)."""
        with self._lock:
            self._health = dict(health)

    def set_origin(self, lat_deg: float, lon_deg: float) -> None:
        """Local ENU origin of telemetry (the recording's origin); else the first fix."""
        self._telemetry.set_origin(lat_deg, lon_deg)

    # ---- readers ------------------------------------------------------------------------

    @property
    def stream_anchored(self) -> bool:
        """True once update() gave the link's receive times a stream-time reference; the
        telemetry heard before it is stamped in monotonic µs until then (and moved onto
        stream time by it), so the run loop takes none before."""
        with self._lock:
            return self._clock_ref is not None

    def latest_telemetry(self) -> TelemetrySample | None:
        return self._telemetry.latest()

    def telemetry_history(self) -> list[TelemetrySample]:
        return self._telemetry.history()

    @property
    def primary_track_id(self) -> int | None:
        with self._lock:
            p = self._sel.primary(self._tracks)
        return None if p is None else p.track_id

    def send_latencies_s(self) -> list[float]:
        """Seconds from ``update``/``alert`` to the first message sent from it (recent 4096)."""
        with self._lock:
            return list(self._latency_s)

    def snapshot(self) -> dict[str, Any]:
        with self._lock:
            self.stats.gauges.update(msgs_in=self.msgs_in, msgs_out=self.msgs_out,
                                     link_reopens=self.link_reopens,
                                     system_id=self.system_id,
                                     telemetry_samples=self._telemetry.samples,
                                     system_time_samples=self.system_time_samples,
                                     send_failing=int(self.send_failure is not None),
                                     stale_episodes=self.stale_episodes)
            since = self.stale_since
            stale_s = 0.0 if since is None else time.monotonic() - since
            self.stats.gauges.update(stale_s=round(stale_s, 3),
                                     stale_total_s=round(self._stale_done_s + stale_s, 3))
            if self._relink is not None:
                self.stats.gauges.update(self._relink.gauges())
            elif isinstance(self._conn, TcpServer):
                self.stats.gauges.update(self._conn.gauges())
            if self._watch is not None and self._watch.partial_sends:
                self.stats.gauges["tcp_partial_sends"] = self._watch.partial_sends
            if self.clock_offset_s is not None:
                self.stats.gauges["clock_offset_s"] = round(self.clock_offset_s, 3)
            if self._kiv.cfg.enabled:
                kiv = self._kiv.snapshot()
                self.stats.gauges.update(
                    keep_in_view_engaged=int(kiv["engaged"]),
                    keep_in_view_commands=sum(kiv["commands"].values()),
                    keep_in_view_refused=kiv["refused"],
                    keep_in_view_leash_clipped=kiv["leash_clipped"],
                    **{f"keep_in_view_hold_{k}": v for k, v in kiv["holds"].items()},
                    keep_in_view_disengages=sum(kiv["disengages"].values()))
            tel = self._telemetry
            for reason, n in (("no_fix_positions", tel.no_fix_positions),
                              ("invalid_attitudes", tel.invalid_attitudes)):
                if n:  # totals kept by the assembler (a Counter.update would add them up)
                    self.stats.dropped[reason] = n
            return self.stats.snapshot()

    # ---- lifecycle ----------------------------------------------------------------------

    def start(self) -> None:
        """Open the link (PublishError/ConfigError if it cannot) and start the thread."""
        cfg = self.cfg
        self._conn = open_connection(cfg.connection, cfg.system_id or 1, cfg.component_id,
                                     tcp_dead_after_s=cfg.tcp_dead_after_s)
        with self._lock:
            self._fresh_mono = max(self._fresh_mono, time.monotonic())
        self._watch = SendWatch(self._conn)
        self._relink = TcpRelink(self._conn) if TcpRelink.applies(self._conn) else None
        if self._key is not None:
            self._conn.setup_signing(self._key, sign_outgoing=True)
        self._thread = threading.Thread(target=self._run, name="mavlink", daemon=True)
        self._thread.start()

    def close(self, timeout_s: float = 2.0) -> None:
        self._stop.set()
        try:
            os.write(self._wake_w, b"\0")
        except OSError:
            pass
        if self._thread is not None:
            self._thread.join(timeout_s)
            # the link is the thread's no more (unless it is stuck: then it is left alone).
            # Whether the thread was still running when asked to stop does not matter: it
            # may have seen the stop and ended before a check here (a race that let an
            # engaged keep-in-view go without releasing its ROI)
            stuck = self._thread.is_alive()
            self._thread = None
            if not stuck and self._conn is not None and self.system_id:
                # what the bucket allows now still goes out (the last package's alerts were
                # handed over a moment ago, and the thread stops before it looks at them);
                # only those that must wait for a token are left unsent, counted below
                self._send_alerts(time.monotonic())
                self._guidance_stop()
        # alerts still waiting for a token (or for the link) are counted, not lost silently
        unsent = int(self._alert_head is not None)
        self._alert_head = None
        while True:
            try:
                self._alerts.get_nowait()
            except queue.Empty:
                break
            unsent += 1
        if unsent:
            self._drop("statustext_unsent", unsent)
        if self._conn is not None:
            if self._relink is None or not self._relink.down:  # no socket to close
                self._conn.close()
            self._conn = None
        for fd in (self._wake_r, self._wake_w):
            try:
                os.close(fd)
            except OSError:
                pass
        self._wake_r = self._wake_w = -1

    def __enter__(self) -> MavlinkCamera:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ---- the thread ---------------------------------------------------------------------

    def _drop(self, reason: str, n: int = 1) -> None:
        with self._lock:
            self.stats.drop(reason, n)

    def _run(self) -> None:
        while not self._stop.is_set():
            now = time.monotonic()
            link_up = True
            try:
                # a tcp: link whose peer went away is re-connected here, one bounded try at
                # a time; pymavlink's own reconnect slept up to 6 s in recv/write
                link_up = self._relink is None or self._relink.poll(now)
                if link_up and now >= self._rx_resume:
                    self._receive(now)
                if self.system_id:
                    self._periodic(now)
                    self._send_alerts(now)
                    self._guide(now)
            except Exception:  # a bug must not silently end the link: count, keep serving
                _log.exception("mavlink thread error")
                self._drop("internal_error")
                time.sleep(0.01)
            mono = time.monotonic()
            wait = min([MAX_WAIT_S, *(t - mono for t in self._next_s.values())])
            if self._alert_head is not None:  # wake up when its token is there
                wait = min(wait, self._bucket.wait_s(mono))
            fds = [self._wake_r]
            fd = getattr(self._conn, "fd", None)
            if mono < self._rx_resume:  # a failing link is not watched until its pause ends
                wait = min(wait, self._rx_resume - mono)
            elif fd is not None and link_up:
                fds.append(fd)
            try:
                ready, _, _ = select.select(fds, [], [], max(wait, 0.0))
            except (OSError, ValueError):
                time.sleep(max(wait, 0.001))  # fd closed under a tcp reconnect
                continue
            if self._wake_r in ready:
                os.read(self._wake_r, 4096)

    def _send(self, msg: Any) -> bool:
        now = time.monotonic()
        if self._port_dead and now >= self._rx_resume:
            self._link_failed(now)  # a lost serial device: re-open it, at the receive pace
        try:
            if self._port_dead:
                raise OSError("serial device gone")
            watch = self._watch
            if watch is not None:
                watch.ensure()  # a TCP reconnect made a new socket
            self._conn.mav.send(msg)
            if self._port_dead:  # pymavlink's serial write reports a failure only so
                raise OSError("serial write failed")
            err = None if watch is None else watch.take_error()
            if err is not None:  # pymavlink swallowed it (UDP, TCP)
                raise err
        except OSError as exc:
            self._send_failed(exc)
            return False
        if self.send_failure is not None:
            _log.warning("MAVLink sends on %s go out again (%d failed)", self.cfg.connection,
                         self._send_failures)
            self.send_failure, self._send_failures = None, 0
        self.msgs_out += 1
        self._hook("out", msg)
        return True

    def _send_failed(self, exc: OSError) -> None:
        """Count a failed send; say so once per run of failures (or when the reason changes)."""
        self._drop("send_error")
        text = describe(exc)
        if text != self.send_failure:
            _log.warning("MAVLink sends on %s fail: %s; counted as send_error until they go "
                         "out again", self.cfg.connection, text)
        self.send_failure = text
        self._send_failures += 1

    @property
    def _port_dead(self) -> bool:
        """The serial device has gone (pymavlink's flag; never set on UDP/TCP links)."""
        return bool(getattr(self._conn, "portdead", False))

    def _hook(self, direction: str, msg: Any) -> None:
        if self.on_message is None:
            return
        try:
            d = msg.to_dict()
            d["_src"] = [msg.get_srcSystem(), msg.get_srcComponent()]
            self.on_message(direction, d)
        except Exception:  # a logging hook must never take the link down
            self._drop("on_message_error")
