"""zenoh publisher: tracks, detections, alerts, health and event frames, a liveliness token
and status/config queryables, without ever blocking the processing loop.

The loop calls ``publish_*``; each call stamps the message (stream time, wall time, per-kind
sequence number) and puts it in a bounded per-kind queue (:mod:`._queue`), which a sender
thread drains in priority order: alerts, tracks, health, detections, frames. JSON encoding
happens in the sender thread. Drops are counted in ``stats`` (a ``StageStats`` named
``zenoh``; here "events" are messages): ``queue_full_<kind>`` (oldest of that kind dropped),
``rate_limited_frames``, ``send_error_<kind>``, ``unsent_<kind>`` (still queued at close).
Sequence numbers are given at enqueue time, so a receiver sees every drop as a gap.

Track and detection lists come once per package (~300/s at 2 Mev/s); they go out at most
``lists_max_hz`` (30) times a second, newest wins: a list handed over while the previous one
still waits for its slot replaces it (a track list keeps the ``deleted`` tracks of the list
it replaces, so every deletion reaches the ground once). The replaced lists are counted
(gauges ``coalesced_<kind>``, and ``coalesced`` in the status reply) and each message says
how many it stands for (field ``coalesced``); their sequence numbers are given when they go
out, so a gap still means a lost message. The one sent is the newest at its slot: coalescing
adds no latency beyond the wait for that slot while packages keep coming.

QoS: alerts are reliable, congestion control BLOCK (the sender thread waits, never the loop),
priority INTERACTIVE_HIGH, express; tracks/detections/health BLOCK too, so congestion shows
as counted queue drops instead of silent zenoh drops; frames DROP at priority DATA_LOW: under
congestion zenoh itself may discard them (not countable here; their ``seq`` shows it).

Reliable QoS holds only while a link is up: an alert published during a radio dropout, or
before the ground station started, reaches no one. The last ``alert_history`` alert
envelopes are kept and answered on ``<prefix>/<vehicle>/payload/alerts/history?since=<seq>``
(the ground app asks when an alert seq jumps or the payload's token comes back).

With ``ros2_tracks`` each track list that goes out is also sent as a ROS 2
``vision_msgs/Detection2DArray`` on rmw_zenoh's key for ``<namespace>/payload/tracks``, and
with ``ros2_frames`` each frame as a ``sensor_msgs/CompressedImage`` on
``<namespace>/payload/frames/compressed``, from the same sender thread and session, with the
ROS graph's liveliness tokens (:mod:`payload.publish.ros2`); counted as
``sent_ros2_<tracks|frames>`` / ``send_error_ros2_<tracks|frames>``.

Close with :meth:`close` (or ``with``): it flushes the queue for up to
``close_timeout_s``, undeclares the liveliness token, then closes the session (an unclosed
session with callbacks hangs the interpreter at exit). SIGTERM and interpreter exit close it.
"""

from __future__ import annotations

import atexit
import dataclasses
import itertools
import json
import logging
import secrets
import signal
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import zenoh

from payload.config._loader import check_endpoints, check_key_chunk
from payload.config.schema import ZenohConfig, ZenohMode
from payload.errors import ConfigError, PublishError
from payload.publish import messages as m
from payload.publish._queryables import Queryables
from payload.publish._queue import KindQueue
from payload.publish.ros2 import Ros2Node, default_namespace
from payload.stage import StageStats
from payload.track import Track, TrackStatus

if TYPE_CHECKING:
    from payload.alerts import Alert
    from payload.detection import Detection
    from payload.frames.renderer import Frame

log = logging.getLogger(__name__)

# Serving order of the sender thread, most important first.
_ORDER = (m.Kind.ALERT, m.Kind.TRACKS, m.Kind.HEALTH, m.Kind.DETECTIONS, m.Kind.FRAME)
_NAME = {m.Kind.ALERT: "alerts", m.Kind.TRACKS: "tracks", m.Kind.HEALTH: "health",
         m.Kind.DETECTIONS: "detections", m.Kind.FRAME: "frames"}


@dataclass(frozen=True, slots=True)
class _Item:
    t_us: int
    wall_time_ns: int
    seq: int
    body: Callable[[], dict[str, Any]]  # built in the sender thread (JSON work off the loop)
    attachment: bytes | None = None
    coalesced: int = 0  # earlier lists this one replaced (coalesced kinds only)
    tracks: tuple[Track, ...] = ()  # a track list's tracks (for the merge)


# counter names of the ROS 2 topics (payload.publish.ros2)
_ROS2 = "ros2_tracks"
_ROS2_FRAMES = "ros2_frames"
_COALESCED = (m.Kind.TRACKS, m.Kind.DETECTIONS)
_UNSET_SEQ = -1  # coalesced kinds: the sequence number is given when the item goes out


def _merge_tracks(old: _Item, new: _Item) -> _Item:
    """``new`` in place of ``old``, plus the tracks ``old`` reported deleted and ``new``
    does not list (a deletion is reported once: it must not vanish with its list)."""
    ids = {tr.track_id for tr in new.tracks}
    carried = tuple(tr for tr in old.tracks
                    if tr.status is TrackStatus.DELETED and tr.track_id not in ids)
    snap = new.tracks + carried
    return dataclasses.replace(new, body=lambda: m.tracks_body(snap), tracks=snap,
                               coalesced=old.coalesced + 1 + new.coalesced)


def _merge_newest(old: _Item, new: _Item) -> _Item:
    return dataclasses.replace(new, coalesced=old.coalesced + 1 + new.coalesced)


class ZenohConfigError(ConfigError, PublishError):
    """A ``zenoh`` setting (or ``run.vehicle``) the publisher cannot use: a config error
    naming the key, and a :class:`PublishError` like every failure to set the publisher up."""


def _check_endpoints(key: str, endpoints: Sequence[str], *, listen: bool) -> None:
    # ZenohConfig checks them at load; again here for a config built some other way
    try:
        check_endpoints(key, endpoints, listen=listen)
    except ConfigError as exc:
        raise ZenohConfigError(exc.key, exc.detail) from None


def check_vehicle(vehicle: str) -> None:
    """``run.vehicle`` as a zenoh key chunk (see :func:`check_key_chunk`)."""
    try:
        check_key_chunk("run.vehicle", vehicle)
    except ConfigError as exc:
        raise ZenohConfigError(exc.key, exc.detail) from None


def session_config(cfg: ZenohConfig) -> zenoh.Config:
    """The zenoh session config of ``cfg`` (explicit endpoints only: nothing listens on a
    wildcard address unless ``cfg.listen`` says so)."""
    if cfg.mode is ZenohMode.CLIENT and not cfg.connect:
        raise PublishError("zenoh.mode = 'client' needs zenoh.connect (a router endpoint)")
    _check_endpoints("zenoh.connect", cfg.connect, listen=False)
    if cfg.mode is ZenohMode.PEER:
        _check_endpoints("zenoh.listen", cfg.listen, listen=True)
    conf = zenoh.Config()
    try:
        conf.insert_json5("mode", json.dumps(cfg.mode.value))
        conf.insert_json5("connect/endpoints", json.dumps(list(cfg.connect)))
        if cfg.mode is ZenohMode.PEER:
            conf.insert_json5("listen/endpoints", json.dumps(list(cfg.listen)))
        conf.insert_json5("scouting/multicast/enabled", json.dumps(cfg.multicast_scouting))
        conf.insert_json5("transport/link/tx/lease", str(cfg.lease_ms))
        conf.insert_json5("connect/retry", json.dumps({
            "period_init_ms": min(100, cfg.reconnect_max_ms),
            "period_max_ms": cfg.reconnect_max_ms, "period_increase_factor": 1.5}))
    except zenoh.ZError as exc:
        raise PublishError(f"zenoh config rejected: {exc} (listen={list(cfg.listen)}, "
                           f"connect={list(cfg.connect)})") from None
    return conf


class ZenohPublisher(Queryables):
    """Publishes the payload's outputs under ``<key_prefix>/<vehicle>/payload/...``.

    :param cfg: the ``zenoh`` config section.
    :param vehicle: vehicle name (``run.vehicle``), part of every key.
    :param handle_sigterm: close on SIGTERM (then chain to the previous handler, or exit with
        status 143); only possible when built in the main thread.
    """

    name = "zenoh"

    def __init__(self, cfg: ZenohConfig, vehicle: str, *, handle_sigterm: bool = True) -> None:
        self.cfg = cfg
        self.vehicle = vehicle
        # in every message: a ground station tells this run from a previous one by it
        self.run_id = secrets.token_hex(8)
        check_vehicle(vehicle)
        self.keys = {k: m.key_expr(cfg.key_prefix, vehicle, k) for k in m.Kind}
        self.key_alert_history = m.key_expr(cfg.key_prefix, vehicle, m.ALERT_HISTORY_SUFFIX)
        # (seq, envelope bytes) of the alerts sent: a ground that missed them asks for them
        self._alert_history: deque[tuple[int, bytes]] = deque(maxlen=cfg.alert_history)
        self.key_alive = m.key_expr(cfg.key_prefix, vehicle, m.ALIVE_SUFFIX)
        self._stats = StageStats(self.name)
        bounds = {m.Kind.ALERT: cfg.queue_alerts, m.Kind.TRACKS: cfg.queue_tracks,
                  m.Kind.HEALTH: cfg.queue_health, m.Kind.DETECTIONS: cfg.queue_detections,
                  m.Kind.FRAME: cfg.queue_frames}
        interval_s = 1.0 / cfg.lists_max_hz if cfg.lists_max_hz > 0 else 0.0
        self._queue = KindQueue(
            [(_NAME[k], bounds[k]) for k in _ORDER],
            min_interval_s={_NAME[k]: interval_s for k in _COALESCED},
            merge={_NAME[m.Kind.TRACKS]: _merge_tracks,
                   _NAME[m.Kind.DETECTIONS]: _merge_newest})
        self._seq = {k: itertools.count() for k in m.Kind}
        self._lock = threading.Lock()  # guards the counters shared with the sender thread
        self._sent: dict[str, int] = dict.fromkeys(_NAME.values(), 0)
        self._errors: dict[str, int] = {}
        self._busy_ns = 0
        self._last_t_us = 0
        self._last_frame_s = -1e18
        self._status: dict[str, Any] = {}
        self._config_json: Any = None
        self._closed = False
        try:
            self._session = zenoh.open(session_config(cfg))
        except zenoh.ZError as exc:
            # a client needs its router at start-up; a peer connects whenever it appears
            hint = ("; a client needs its router up at start-up: mode = \"peer\" with the "
                    "router in zenoh.connect starts without it and connects when it is up"
                    if cfg.mode is ZenohMode.CLIENT else "")
            if "Address already in use" in str(exc):
                hint += ("; another payload or zenoh router already listens there: stop it, "
                         "or give this one another port with --set zenoh.listen='[\"tcp/"
                         "127.0.0.1:7448\"]'")
            raise PublishError(f"cannot open zenoh session (mode {cfg.mode.value}, listen "
                               f"{list(cfg.listen)}, connect {list(cfg.connect)}): {exc}{hint}"
                               ) from None
        try:
            self._declare()
        except Exception:
            self._session.close()
            raise
        self._thread = threading.Thread(target=self._run, name="zenoh-sender", daemon=True)
        self._thread.start()
        self._prev_sigterm: Any = None
        if handle_sigterm and threading.current_thread() is threading.main_thread():
            self._prev_sigterm = signal.signal(signal.SIGTERM, self._on_sigterm)
        atexit.register(self.close)

    def _declare(self) -> None:
        s, cc, pr, k = self._session, zenoh.CongestionControl, zenoh.Priority, m.Kind
        qos: dict[m.Kind, tuple[zenoh.CongestionControl, zenoh.Priority, bool]] = {
            k.ALERT: (cc.BLOCK, pr.INTERACTIVE_HIGH, True),
            k.TRACKS: (cc.BLOCK, pr.DATA_HIGH, True),
            k.HEALTH: (cc.BLOCK, pr.DATA, False),
            k.DETECTIONS: (cc.BLOCK, pr.DATA, False),
            k.FRAME: (cc.DROP, pr.DATA_LOW, False),
        }
        self._pubs = {
            kind: s.declare_publisher(self.keys[kind], encoding=zenoh.Encoding.APPLICATION_JSON,
                                      congestion_control=c, priority=p, express=e,
                                      reliability=zenoh.Reliability.RELIABLE)
            for kind, (c, p, e) in qos.items()
        }
        self._token = s.liveliness().declare_token(self.key_alive)
        self._ros2: Ros2Node | None = None
        self._ros2_pubs: dict[str, Any] = {}
        self._ros2_tokens: list[Any] = []
        if self.cfg.ros2_tracks or self.cfg.ros2_frames:
            ns = self.cfg.ros2_namespace or default_namespace(self.cfg.key_prefix, self.vehicle)
            node = self._ros2 = Ros2Node(self.cfg.ros2_domain_id, "payload", ns,
                                         self.cfg.ros2_frame_id, str(s.info.zid()))
            self._ros2_tokens.append(s.liveliness().declare_token(node.token))
            wanted = [(_ROS2, node.tracks, cc.BLOCK, pr.DATA_HIGH, self.cfg.ros2_tracks),
                      (_ROS2_FRAMES, node.frames, cc.DROP, pr.DATA_LOW, self.cfg.ros2_frames)]
            for name, pub, c, p, on in wanted:
                if not on:
                    continue
                self._ros2_pubs[name] = s.declare_publisher(
                    pub.key, encoding=zenoh.Encoding.APPLICATION_CDR, congestion_control=c,
                    priority=p, express=c is cc.BLOCK, reliability=zenoh.Reliability.RELIABLE)
                self._ros2_tokens.append(s.liveliness().declare_token(pub.token))
                self._sent[name] = 0
        self._queryables = [
            s.declare_queryable(self.keys[k.STATUS], self._on_status_query),
            s.declare_queryable(self.keys[k.CONFIG], self._on_config_query),
            s.declare_queryable(self.key_alert_history, self._on_history_query),
        ]

    # -- the processing loop's side: never blocks ------------------------------------------

    def publish_tracks(self, t_us: int, tracks: Sequence[Track]) -> bool:
        """Queue the current track list (all live tracks plus those deleted now)."""
        snap = tuple(tracks)
        return self._put(m.Kind.TRACKS, t_us, lambda: m.tracks_body(snap), tracks=snap)

    def publish_detections(self, t_us: int, detections: Sequence[Detection]) -> bool:
        """Queue one package's detection list (coalesced like track lists)."""
        snap = tuple(detections)
        return self._put(m.Kind.DETECTIONS, t_us, lambda: m.detections_body(snap))

    def publish_alert(self, alert: Alert) -> bool:
        return self._put(m.Kind.ALERT, alert.t_us, lambda: m.alert_body(alert))

    def publish_health(self, health: m.Health) -> bool:
        return self._put(m.Kind.HEALTH, health.t_us, health.to_json)

    def publish_frame(self, frame: Frame) -> bool:
        """Queue an event frame's JPEG; at most ``frame_max_hz`` per wall-clock second."""
        now_s = time.monotonic()
        if now_s - self._last_frame_s < 1.0 / self.cfg.frame_max_hz:
            with self._lock:
                self._stats.drop("rate_limited_frames")
            return False
        self._last_frame_s = now_s
        h, w = frame.jpeg_shape
        ids = tuple(frame.track_ids)
        body = m.frame_body(frame.t_begin_us, frame.t_end_us, w, h, frame.n_on, frame.n_off,
                            len(frame.jpeg), ids)
        return self._put(m.Kind.FRAME, frame.t_end_us, lambda: body, bytes(frame.jpeg))

    def _put(self, kind: m.Kind, t_us: int, body: Callable[[], dict[str, Any]],
             attachment: bytes | None = None, tracks: tuple[Track, ...] = ()) -> bool:
        self._last_t_us = int(t_us)
        coalesced = kind in _COALESCED and self.cfg.lists_max_hz > 0
        seq = _UNSET_SEQ if coalesced else next(self._seq[kind])
        item = _Item(int(t_us), time.time_ns(), seq, body, attachment, tracks=tracks)
        return self._queue.put(_NAME[kind], item)

    # -- sender thread ----------------------------------------------------------------------

    def _run(self) -> None:
        kinds = {_NAME[k]: k for k in _ORDER}
        while True:
            got = self._queue.get(timeout_s=0.5)
            if got is None:
                # not self._closed: set before the queue closes, a timeout in between (a list
                # held for its slot) ended the thread with that list unsent and uncounted
                if self._queue.drained():
                    return
                continue
            name, item = got
            kind = kinds[name]
            t0 = time.perf_counter_ns()
            seq = next(self._seq[kind]) if item.seq == _UNSET_SEQ else item.seq
            try:
                body = item.body()
                if kind in _COALESCED:
                    body["coalesced"] = item.coalesced
                env = m.envelope(kind, self.vehicle, item.t_us, body, seq=seq,
                                 wall_time_ns=item.wall_time_ns, run_id=self.run_id)
                data, nulled = m.encode_counted(env)
                if kind is m.Kind.ALERT:  # kept even if the put fails: the ground can ask
                    with self._lock:
                        self._alert_history.append((seq, data))
                self._pubs[kind].put(data, attachment=item.attachment)
                ok = True
            except Exception:
                log.exception("zenoh: sending %s failed", name)
                ok = False
            if self._ros2 is not None:
                self._send_ros2(kind, item, self._ros2)
            dt = time.perf_counter_ns() - t0
            with self._lock:
                self._busy_ns += dt
                if ok:
                    self._sent[name] += 1
                    if nulled:
                        g = self._stats.gauges
                        g["json_nonfinite_nulled"] = g.get("json_nonfinite_nulled", 0) + nulled
                else:
                    self._stats.drop(f"send_error_{name}")

    def _send_ros2(self, kind: m.Kind, item: _Item, node: Ros2Node) -> None:
        """The item's ROS 2 twin, when its kind has one and it is enabled."""
        if kind is m.Kind.TRACKS and _ROS2 in self._ros2_pubs:
            name, publication = _ROS2, node.tracks
        elif kind is m.Kind.FRAME and _ROS2_FRAMES in self._ros2_pubs:
            name, publication = _ROS2_FRAMES, node.frames
        else:
            return
        try:
            if publication is node.tracks:
                data = node.encode_tracks(item.tracks, item.wall_time_ns)
            else:
                data = node.encode_jpeg(item.attachment or b"", item.wall_time_ns)
            self._ros2_pubs[name].put(data, attachment=publication.attachment())
        except Exception:
            log.exception("zenoh: sending the ROS 2 topic %s failed", publication.topic)
            with self._lock:
                self._stats.drop(f"send_error_{name}")
            return
        with self._lock:
            self._sent[name] += 1

    def _counters(self) -> dict[str, Any]:
        # caller holds self._lock
        # the queue's own counts last: those copied into _stats.dropped are as old as the
        # last ``stats`` read (up to a stats period behind)
        return {"sent": dict(self._sent), "dropped": {**dict(self._stats.dropped),
                                                      **self._queue.drops()},
                "coalesced": self._queue.coalesced_counts()}

    @property
    def stats(self) -> StageStats:
        """Messages offered (``events_in``), sent (``events_out``), sender busy time, drops
        by reason and queue depths (gauges ``queued_<kind>``)."""
        with self._lock:
            st = self._stats
            st.events_in = sum(self._queue.put_count.values())
            st.events_out = sum(n for k, n in self._sent.items()
                                if k not in (_ROS2, _ROS2_FRAMES))
            st.busy_ns = self._busy_ns
            st.batches = st.events_out
            for reason, n in self._queue.drops().items():
                st.dropped[reason] = n
            for name, depth in self._queue.depth().items():
                st.gauges[f"queued_{name}"] = float(depth)
            for name, n in self._sent.items():
                st.gauges[f"sent_{name}"] = float(n)
            for name, n in self._queue.coalesced_counts().items():
                st.gauges[f"coalesced_{name}"] = float(n)
            return st

    # -- shutdown ---------------------------------------------------------------------------

    def _on_sigterm(self, signum: int, frame: Any) -> None:
        prev = self._prev_sigterm
        self.close()
        if callable(prev):
            prev(signum, frame)
        elif prev != signal.SIG_IGN:
            raise SystemExit(128 + signum)

    def close(self) -> None:
        """Flush (bounded by ``close_timeout_s``), undeclare the token, close the session."""
        if self._closed:
            return
        self._closed = True
        atexit.unregister(self.close)
        if self._prev_sigterm is not None and threading.current_thread() is threading.main_thread():
            if signal.getsignal(signal.SIGTERM) == self._on_sigterm:
                signal.signal(signal.SIGTERM, self._prev_sigterm)
        self._queue.close()
        self._thread.join(self.cfg.close_timeout_s)
        if self._thread.is_alive():
            self._queue.discard_all()
        try:
            self._token.undeclare()
            for tok in self._ros2_tokens:
                tok.undeclare()
            for q in self._queryables:
                q.undeclare()
        finally:
            self._session.close()  # unblocks a sender stuck in a BLOCK put
            self._thread.join(1.0)

    def __enter__(self) -> ZenohPublisher:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
