"""The zenoh ground app: subscribes to one or many vehicles, feeds the fleet picture and the
alert rules, journals alerts, and takes acknowledgements.

Keys (docs/zenoh_schema.md): ``<prefix>/<vehicle>/payload/{tracks,alerts,health,frames,...}``
and the liveliness token ``<prefix>/<vehicle>/payload/alive``; ``vehicles = ("*",)`` takes
every vehicle. zenoh runs the callbacks on its own threads and swallows their exceptions,
so each one catches, counts (``FleetState.bad_messages``) and carries on.

Alerts the link lost (a radio dropout, this app started after the payload) are asked for
from the payload's alert history when an alert seq jumps or the payload's liveliness token
appears (``_history.AlertGaps``); they are raised once, marked "delivered late". Those the
journal already has (this app restarted while the payload flew on) are not raised again:
each payload alert that raised nothing is journaled too (``payload_alert``), so the journal
names every payload alert this station had.

A payload restart is noticed by a live counter going back (the rule engine), a live alert seq
going back, or a history reply whose seq was delivered with another wall time; whichever comes
first, ``RuleEngine.payload_restarted`` handles it once, under the engine lock, and forgets
the old run everywhere (keys, delivered alerts, trails: :meth:`GroundApp._forget_run`), so
the other signs of the same restart find nothing left to contradict.
"""

from __future__ import annotations

import json
import logging
import queue
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import zenoh

from gcs_plugin.ground._history import AlertGaps
from gcs_plugin.ground.journal import Journal, payload_alerts_in
from gcs_plugin.ground.rules import Fired, RuleEngine, RulesConfig
from gcs_plugin.ground.state import FleetState, GroundAlert
from payload.publish import messages as m
from payload.publish.listen import GROUND_CONNECT_RETRY

log = logging.getLogger(__name__)
HISTORY_TIMEOUT_S = 3.0  # an alert-history query over a slow radio link
EventHook = Callable[[dict[str, Any]], None]


def ground_config(connect: Sequence[str], listen: Sequence[str] = (),
                  multicast: bool = False) -> zenoh.Config:
    """A peer session that connects to the payloads (or a router) at explicit endpoints.

    It retries a payload that is not up yet every 0.1 s, growing to 0.5 s: a ground station
    is started before the vehicle, and zenoh's peer default (1 s doubling to 4 s) missed the
    first seconds of tracks and alerts once the payload came up."""
    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("connect/endpoints", json.dumps(list(connect)))
    conf.insert_json5("connect/retry", json.dumps(GROUND_CONNECT_RETRY))
    conf.insert_json5("listen/endpoints", json.dumps(list(listen)))
    conf.insert_json5("scouting/multicast/enabled", json.dumps(multicast))
    return conf


def _vehicle_of(key: str, prefix: str) -> tuple[str, str]:
    parts = key.split("/")
    if len(parts) < 4 or parts[0] != prefix or parts[2] != "payload":
        raise m.SchemaError(f"key {key!r} is not {prefix}/<vehicle>/payload/<kind>")
    return parts[1], parts[3]


class GroundApp:
    """One zenoh session for the whole fleet.

    :param connect: zenoh endpoints (one per payload, or a router).
    :param rules: the operator's rules.
    :param journal_path: JSON-lines alert journal (appended).
    :param vehicles: vehicle names, or ``("*",)`` for all.
    :param on_event: called with ``{"event": "alert"|"ack"|"presence", ...}`` (the CLI's
        ``--events`` lines); runs on zenoh threads, must be quick.
    """

    def __init__(self, connect: Sequence[str], rules: RulesConfig, journal_path: str | Path,
                 vehicles: Sequence[str] = ("*",), prefix: str = "uas",
                 listen: Sequence[str] = (), on_event: EventHook | None = None) -> None:
        self.prefix = prefix
        self.vehicles = tuple(vehicles) or ("*",)
        self.state = FleetState(stale_after_s=rules.health_timeout_s)
        self.engine = RuleEngine(rules, on_restart=self._forget_run)
        self.rules = rules
        # the payload alerts this station had before it restarted (ask: journal.py)
        self._journaled = payload_alerts_in(journal_path)
        self.journal = Journal(journal_path)
        self.on_event = on_event
        self._engine_lock = threading.Lock()  # the engine is not thread-safe on its own
        self._stop = threading.Event()
        self._session = zenoh.open(ground_config(connect, listen))
        self._gaps = AlertGaps()
        self._fetches: queue.Queue[tuple[str, int]] = queue.Queue()
        self.history_fetches = 0  # alert-history queries sent (a gap, the token back)
        self.late_alerts = 0  # alerts that came only from the history
        self.journaled_before = 0  # history replies the journal had: not raised again
        self._subs: list[Any] = []
        try:
            for v in self.vehicles:
                base = f"{prefix}/{v}/payload"
                self._subs.append(self._session.declare_subscriber(f"{base}/**", self._on_sample))
                self._subs.append(self._session.liveliness().declare_subscriber(
                    f"{base}/alive", self._on_alive, history=True))
        except Exception:
            self._session.close()
            raise
        self._ticker = threading.Thread(target=self._tick_loop, name="ground-rules", daemon=True)
        self._ticker.start()
        # history queries wait for replies: never inside a zenoh callback
        self._fetcher = threading.Thread(target=self._fetch_loop, name="ground-history",
                                         daemon=True)
        self._fetcher.start()

    # ---- inputs ----------------------------------------------------------------------

    def _on_alive(self, s: zenoh.Sample) -> None:
        try:
            vehicle, _ = _vehicle_of(str(s.key_expr), self.prefix)
            alive = s.kind == zenoh.SampleKind.PUT
            self.state.set_presence(vehicle, alive)
            if alive:
                # back after a dropout, or first seen: ask for everything kept (a few hundred
                # alerts; copies are dropped by (seq, wall time)). Asking from the last seq
                # heard missed a payload restarted meanwhile whose new seqs had passed it
                self._fetches.put((vehicle, -1))
            self._emit({"event": "presence", "vehicle": vehicle, "alive": alive,
                        "recv_ns": time.time_ns()})
            with self._engine_lock:
                fired = self.engine.on_presence(vehicle, alive, time.monotonic())
            self._raise(fired)
        except Exception as exc:
            log.exception("liveliness sample failed")
            self.state.bad(f"alive: {exc}")

    def _on_sample(self, s: zenoh.Sample) -> None:
        recv_ns = time.time_ns()
        try:
            vehicle, kind = _vehicle_of(str(s.key_expr), self.prefix)
            msg = m.decode(s.payload.to_bytes())
            if m.KEY_SUFFIX.get(msg.kind) != kind:
                raise m.SchemaError(f"{msg.kind.value} message on key suffix {kind!r}")
            now = time.monotonic()
            with self._engine_lock:  # a new run id: forget the old run before this message
                ours = self.engine.note_run(vehicle, msg.run_id, now)
                clash = [] if ours else self.engine.on_vehicle_clash(vehicle, msg.run_id or "",
                                                                     now)
            if not ours:
                self._raise(clash)
                raise m.SchemaError(f"run {msg.run_id} is another payload named {vehicle!r} "
                                    "than the one shown: dropped")
            self.state.note_seq(vehicle, msg.kind.value, msg.seq)
            fired: list[Fired] = []
            if msg.kind is m.Kind.TRACKS:
                tracks = list(msg.body.get("tracks", []))
                # the engine first: a restart it sees in this list's seq clears the old
                # run's trails before this list starts the new run's
                with self._engine_lock:
                    fired = self.engine.on_tracks(vehicle, msg.seq, tracks, now)
                self.state.set_tracks(vehicle, msg.seq, msg.t_us, tracks)
            elif msg.kind is m.Kind.ALERT:
                with self._engine_lock:
                    if self._gaps.went_back(vehicle, msg.seq, msg.wall_time_ns):
                        self.engine.payload_restarted(vehicle)
                    new, since = self._gaps.live(vehicle, msg.seq, msg.wall_time_ns)
                    if new:
                        fired = self.engine.on_payload_alert(vehicle, msg.seq,
                                                             msg.body["alert"], now)
                if new and not fired:
                    self._journal_quiet(vehicle, msg)
                if since is not None:
                    self._fetches.put((vehicle, since))
                for f in fired:
                    f.detail["source_wall_ns"] = msg.wall_time_ns
            elif msg.kind is m.Kind.HEALTH:
                self.state.set_health(vehicle, msg.body)
                with self._engine_lock:
                    fired = self.engine.on_health(vehicle, msg.body, now)
            elif msg.kind is m.Kind.FRAME:
                att = s.attachment.to_bytes() if s.attachment is not None else b""
                img = msg.body.get("image", {})
                if len(att) != int(img.get("bytes", -1)):
                    raise m.SchemaError(f"frame {msg.seq}: attachment of {len(att)} bytes, "
                                        f"image.bytes says {img.get('bytes')}")
                self.state.set_frame(vehicle, msg.seq, msg.body, att)
            for f in fired:
                f.detail.setdefault("recv_ns", recv_ns)
            self._raise(fired)
        except Exception as exc:
            log.warning("bad sample on %s: %s", s.key_expr, exc)
            self.state.bad(f"{s.key_expr}: {exc}")

    def _tick_loop(self) -> None:
        while not self._stop.wait(0.5):
            try:
                with self._engine_lock:
                    fired = self.engine.tick(time.monotonic())
                self._raise(fired)
            except Exception as exc:
                log.exception("rule tick failed")
                self.state.bad(f"tick: {exc}")

    def _fetch_loop(self) -> None:
        while not self._stop.is_set():
            try:
                vehicle, since = self._fetches.get(timeout=0.5)
            except queue.Empty:
                continue
            try:
                self._fetch_history(vehicle, since)
            except Exception as exc:
                log.exception("alert history query failed")
                self.state.bad(f"alert history of {vehicle}: {exc}")

    def _fetch_history(self, vehicle: str, since: int) -> None:
        key = f"{self.prefix}/{vehicle}/payload/{m.ALERT_HISTORY_SUFFIX}"
        self.history_fetches += 1
        # every reply has the same key: zenoh's default consolidation would keep one
        got: list[m.Message] = []
        for reply in self._session.get(f"{key}?since={since}", timeout=HISTORY_TIMEOUT_S,
                                       consolidation=zenoh.ConsolidationMode.NONE):
            if reply.ok is None:
                err = reply.err
                self.state.bad(f"{key}: {err.payload.to_bytes()!r}" if err else f"{key}: ?")
                continue
            # one reply it cannot take (a newer schema, a stray answer) is counted and named;
            # raising here dropped every other alert of the reply set with it
            try:
                msg = m.decode(reply.ok.payload.to_bytes())
                if msg.kind is not m.Kind.ALERT or msg.vehicle != vehicle:
                    raise m.SchemaError(f"replied {msg.kind.value} of {msg.vehicle!r}")
                if not isinstance(msg.body.get("alert"), dict):
                    raise m.SchemaError(f"alert seq {msg.seq} has no alert object")
            except Exception as exc:
                self.state.bad(f"{key}: {exc}")
                continue
            got.append(msg)
        clash: list[Fired] = []
        with self._engine_lock:
            # a seq delivered with another wall time: the payload restarted (systemd, a
            # crash) while this app was not hearing it. Checked on all the replies before
            # any is taken, and under the lock: a live sign of the same restart handled
            # meanwhile has forgotten the old run, so it is not handled twice
            now = time.monotonic()
            for run_id in dict.fromkeys(g.run_id for g in got):  # one run's replies
                if not self.engine.note_run(vehicle, run_id, now):
                    # two payloads of this name answered: the other one's are not shown
                    clash += self.engine.on_vehicle_clash(vehicle, run_id or "", now)
                    dropped = [g for g in got if g.run_id == run_id]
                    got = [g for g in got if g.run_id != run_id]
                    self.state.bad(f"{key}: {len(dropped)} alert(s) of run {run_id}, another "
                                   f"payload named {vehicle!r}: dropped")
            if self._gaps.conflicts(vehicle, ((g.seq, g.wall_time_ns) for g in got)):
                self.engine.payload_restarted(vehicle)
        self._raise(clash)
        for msg in got:
            with self._engine_lock:
                if not self._gaps.recovered(vehicle, msg.seq, msg.wall_time_ns):
                    continue
                held = set(self.engine.dedup.held)
                fired = self.engine.on_payload_alert(vehicle, msg.seq, msg.body["alert"],
                                                     time.monotonic(), late=True)
                if (vehicle, msg.seq, msg.wall_time_ns) in self._journaled:
                    # raised (or seen) before this app restarted: the engine has its keys
                    # again, the operator does not get it twice as "missed on the link",
                    # nor later from the cooldown (its replay came in a burst)
                    for k in set(self.engine.dedup.held) - held:
                        del self.engine.dedup.held[k]
                    self.journaled_before += 1
                    continue
                self.late_alerts += 1
            if not fired:
                self._journal_quiet(vehicle, msg)
            for f in fired:
                f.detail["source_wall_ns"] = msg.wall_time_ns
                f.detail["recv_ns"] = time.time_ns()
            self._raise(fired)

    def _forget_run(self, vehicle: str) -> None:
        """``RuleEngine.on_restart``: the rest of the old run's picture (the engine lock is
        held)."""
        log.warning("payload of %s restarted: its previous run's alerts and trails are "
                    "forgotten", vehicle)
        self._gaps.forget(vehicle)
        self.state.payload_restarted(vehicle)

    # ---- outputs ---------------------------------------------------------------------

    def _journal_quiet(self, vehicle: str, msg: m.Message) -> None:
        """A payload alert that raised nothing (its key active, a recovery): journaled, so
        that a restarted app knows it had it (``journal.payload_alerts_in``)."""
        if not self.journal.write({"record": "payload_alert", "vehicle": vehicle,
                                   "seq": msg.seq, "wall_time_ns": msg.wall_time_ns}):
            self.state.journal_failed(self.journal.last_error)

    def _raise(self, fired: list[Fired]) -> None:
        for f in fired:
            a = self.state.add_alert(f)
            if not self.journal.write({"record": "alert", **a.to_json()}):
                self.state.journal_failed(self.journal.last_error)
            self._emit({"event": "alert", **a.to_json()})

    def _emit(self, obj: dict[str, Any]) -> None:
        if self.on_event is not None:
            try:
                self.on_event(obj)
            except Exception:
                log.exception("event hook failed")

    def ack(self, alert_id: int | None, by: str = "operator") -> list[GroundAlert]:
        """Acknowledge one alert (None: all unacknowledged); journaled."""
        done = self.state.ack(alert_id)
        for a in done:
            if not self.journal.write({"record": "ack", "alert_id": a.alert_id,
                                       "acked_ns": a.acked_ns, "by": by}):
                self.state.journal_failed(self.journal.last_error)
            self._emit({"event": "ack", "alert_id": a.alert_id, "by": by})
        return done

    def close(self) -> None:
        self._stop.set()
        self._ticker.join(2.0)
        self._fetcher.join(HISTORY_TIMEOUT_S + 1.0)
        try:
            for sub in self._subs:
                sub.undeclare()
        finally:
            self._session.close()
            self.journal.close()

    def __enter__(self) -> GroundApp:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
