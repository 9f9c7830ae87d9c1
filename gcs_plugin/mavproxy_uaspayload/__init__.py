"""MAVProxy module for the event-camera payload: ``module load uaspayload``.

Stock MAVProxy shows STATUSTEXT only from the primary vehicle component, so this module
shows the payload's alerts itself (chunked STATUSTEXT reassembled by id), keeps the track
list the payload sends in TUNNEL messages, sends the camera track commands and warns when
the payload's heartbeat stops. It is ``multi_vehicle`` so MAVProxy hands it packets from
components other than the autopilot.

Commands::

    payload                      status (link, heartbeat age, counts)
    payload tracks               the current tracks with position and age
    payload alerts               unacknowledged alerts
    payload ack <id>|all         acknowledge
    payload track <id>           make track <id> the primary (TRACK_POINT at its centre)
    payload track point X Y [R]  TRACK_POINT, normalised 0..1
    payload track rect X0 Y0 X1 Y1
    payload track stop           STOP_TRACKING (back to automatic selection)
    payload set <name> <value>   settings: timeout (s), compid, payload_type, width, height

Commands go out on the primary link (``self.master``) to component ``compid`` of the
payload's system: the one heard (heartbeat, track list), or, with several vehicles, the one
MAVProxy targets (``vehicle <sysid>``). A command without COMMAND_ACK is sent again
(``confirmation`` + 1) after 1.5 s, at most 3 times in all, then the operator is told it went
unanswered; the COMMAND_ACK addressed to this station is printed. Heartbeat watch, track
list and missed-alert count are kept per payload system. The decoding is in
:mod:`gcs_plugin.decode` and :mod:`gcs_plugin.alerts`, testable without MAVProxy.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

from MAVProxy.modules.lib import mp_module, mp_settings
from pymavlink import mavutil

from gcs_plugin import decode
from gcs_plugin.alerts import AlertBook, MissedAlerts, StatustextAssembler, severity_name

# 31010 (MAV_CMD_USER_1): the payload's keep-in-view start (param1 1) / stop (0)
_TRACK_CMDS = {2004: "TRACK_POINT", 2005: "TRACK_RECTANGLE", 2010: "STOP_TRACKING",
               31010: "KEEP_IN_VIEW"}
# MAV_RESULT as common.xml names them (this pymavlink's enum lacks 6 and 9)
_RESULTS = {0: "ACCEPTED", 1: "TEMPORARILY_REJECTED", 2: "DENIED", 3: "UNSUPPORTED",
            4: "FAILED", 5: "IN_PROGRESS", 6: "CANCELLED", 7: "COMMAND_LONG_ONLY",
            8: "COMMAND_INT_ONLY", 9: "COMMAND_UNSUPPORTED_MAV_FRAME"}
_USAGE = ("usage: payload [status|tracks|alerts|ack <id>|all|track <id>|point x y [r]|"
          "rect x0 y0 x1 y1|stop|keep on|off|set <name> <value>]")
# MAV_STATE values a camera's heartbeat says it is degraded with (the payload: CRITICAL)
_DEGRADED_STATES = {5: "MAV_STATE_CRITICAL", 6: "MAV_STATE_EMERGENCY"}
ACK_TIMEOUT_S = 1.5  # a command without COMMAND_ACK this long is sent again
COMMAND_SENDS = 3  # sends in all (MAVLink's command protocol: confirmation 0, 1, 2)


@dataclass(slots=True)
class _Payload:
    """What the module knows of one payload camera (a system id, component ``compid``)."""

    watch: decode.HeartbeatWatch
    missed: MissedAlerts = field(default_factory=MissedAlerts)
    latest: decode.TrackList | None = None
    system_status: int | None = None  # MAV_STATE of its last heartbeat


@dataclass(slots=True)
class _Command:
    """A command sent and not yet acknowledged."""

    params: tuple[float, ...]
    sent_s: float
    sends: int = 1


class UasPayloadModule(mp_module.MPModule):
    """The module object MAVProxy keeps while it is loaded."""

    def __init__(self, mpstate: Any) -> None:
        super().__init__(mpstate, "uaspayload", "event-camera payload alerts and tracks",
                         multi_vehicle=True)
        self.pl_settings = mp_settings.MPSettings([
            # s without heartbeat before the warning; at least 0.1 (0 made the warning and
            # "heartbeat back" come with every heartbeat)
            mp_settings.MPSetting("timeout", float, 5.0, range=(0.1, 86400.0)),
            ("compid", int, 100),  # MAV_COMP_ID_CAMERA
            ("payload_type", int, decode.PAYLOAD_TYPE_DEFAULT),
            ("width", int, 0),  # sensor px, to show positions in px (0 = normalised)
            ("height", int, 0),
            ("verbose", bool, False),
        ])
        self.add_command("payload", self.cmd_payload, "event-camera payload",
                         ["status", "tracks", "alerts", "ack", "track", "keep <on|off>",
                          "set (PAYLOADSETTING)"])
        self.texts = StatustextAssembler()
        self.book = AlertBook()
        self.tracks = decode.TrackListAssembler(self.pl_settings.payload_type)
        # per (system, component): with several vehicles, each camera has its own heartbeat
        # watch, track list and missed-alert count
        self.payloads: dict[tuple[int, int], _Payload] = {}
        self.pending: dict[tuple[int, int, int], _Command] = {}  # (sys, comp, command)
        self._acks_seen: dict[tuple[int, ...], float] = {}  # COMMAND_ACK packets of the last 2 s
        self.counts = {"alerts": 0, "track_lists": 0, "acks": 0, "heartbeats": 0}

    # ---- output --------------------------------------------------------------------------

    def _say(self, text: str, fg: str = "black") -> None:
        self.mpstate.console.writeln(text, fg=fg)

    def _payload(self, sysid: int, comp: int) -> _Payload:
        pl = self.payloads.get((sysid, comp))
        if pl is None:
            pl = self.payloads[(sysid, comp)] = _Payload(
                decode.HeartbeatWatch(self.pl_settings.timeout))
        return pl

    def _mine(self) -> dict[int, _Payload]:
        """The payloads of the current ``compid``, by system id."""
        return {s: p for (s, c), p in sorted(self.payloads.items())
                if c == self.pl_settings.compid}

    def _target_sysid(self) -> int:
        """The system the commands go to: the payload heard, or with several, the one
        MAVProxy targets (``vehicle <sysid>``); MAVProxy's target before any is heard."""
        known = self._mine()
        if self.target_system in known or not known:
            return int(self.target_system)
        if len(known) == 1:
            return next(iter(known))
        raise ValueError(f"payloads on systems {sorted(known)} and MAVProxy targets system "
                         f"{self.target_system}: choose one with 'vehicle <sysid>'")

    def _show_alert(self, st: Any) -> None:
        e = self.book.add(st, time.monotonic())
        self.counts["alerts"] += 1
        self._say(f"PAYLOAD ALERT [{e.entry_id}] {severity_name(st.severity)} "
                  f"(sys {st.system_id} comp {st.component_id}): {st.text}", fg="red")

    # ---- MAVProxy hooks ------------------------------------------------------------------

    def mavlink_packet(self, m: Any) -> None:
        mtype = m.get_type()
        comp = m.get_srcComponent()
        if comp != self.pl_settings.compid:
            return
        now = time.monotonic()
        sysid = m.get_srcSystem()
        if mtype == "HEARTBEAT":
            self.counts["heartbeats"] += 1
            pl = self._payload(sysid, comp)
            pl.system_status = getattr(m, "system_status", None)
            if pl.watch.beat(now) == "recovered":
                self._say(f"payload: heartbeat back from {sysid}/{comp}", fg="green")
        elif mtype == "STATUSTEXT":
            st = self.texts.feed(sysid, comp, m.severity, m.text, getattr(m, "id", 0),
                                 getattr(m, "chunk_seq", 0), now, m.get_seq())
            if st is not None:
                self._show_alert(st)
        elif mtype == "TUNNEL":
            self.tracks.payload_type = self.pl_settings.payload_type
            tl = self.tracks.feed(sysid, comp, m.payload_type, bytes(m.payload),
                                  m.payload_length, now)
            if tl is not None:
                pl = self._payload(sysid, comp)
                pl.latest = tl
                self.counts["track_lists"] += 1
                seen = self.texts.started.get((sysid, comp), 0)
                new = pl.missed.update(tl.alerts_done, seen)
                if new:
                    self._say(f"PAYLOAD WARNING: {new} payload alert(s) did not reach this "
                              f"station over MAVLink ({pl.missed.missed} in all from "
                              f"{sysid}/{comp}; radio dropout?): the zenoh ground app and the "
                              "payload's log have them", fg="red")
                if self.pl_settings.verbose:
                    self._print_tracks()
        elif mtype == "COMMAND_ACK" and m.command in _TRACK_CMDS and self._for_us(m):
            # the same packet heard on a second link (a backup radio) is one answer
            key = (sysid, comp, m.command, m.result, m.get_seq())
            heard = self._acks_seen.get(key)
            self._acks_seen = {k: t for k, t in self._acks_seen.items() if now - t < 2.0}
            if heard is not None and now - heard < 2.0:
                return
            self._acks_seen[key] = now
            self.counts["acks"] += 1
            self.pending.pop((sysid, comp, m.command), None)
            self._say(f"payload: {_TRACK_CMDS[m.command]} "
                      f"{_RESULTS.get(m.result, str(m.result))} from {sysid}/{comp}")

    def _for_us(self, ack: Any) -> bool:
        """A COMMAND_ACK addressed to this station (as MAVProxy's own filter has it): the
        camera's answers to another ground station's commands are not ours to print."""
        tsys, tcomp = getattr(ack, "target_system", 0), getattr(ack, "target_component", 0)
        return (tsys in (0, self.settings.source_system)
                and tcomp in (0, self.settings.source_component))

    def idle_task(self) -> None:
        now = time.monotonic()
        for st in self.texts.expire(now):
            self._show_alert(st)
        for sysid, pl in self._mine().items():
            pl.watch.timeout_s = self.pl_settings.timeout
            if pl.watch.check(now) == "lost":
                self._say(f"PAYLOAD WARNING: no heartbeat from component "
                          f"{self.pl_settings.compid} of system {sysid} for "
                          f"{self.pl_settings.timeout:.1f} s", fg="red")
        for key, cmd in list(self.pending.items()):
            if now - cmd.sent_s <= ACK_TIMEOUT_S:
                continue
            sysid, comp, command = key
            if cmd.sends >= COMMAND_SENDS:
                del self.pending[key]
                self._say(f"payload: {_TRACK_CMDS[command]}: no COMMAND_ACK from "
                          f"{sysid}/{comp} after {cmd.sends} sends (link down?)", fg="red")
                continue
            self.master.mav.command_long_send(sysid, comp, command, cmd.sends,
                                              *self._params7(cmd.params))
            cmd.sends += 1
            cmd.sent_s = now

    def unload(self) -> None:
        super().unload()

    # ---- commands ------------------------------------------------------------------------

    def cmd_payload(self, args: list[str]) -> None:
        try:
            self._dispatch(args)
        except (ValueError, IndexError, KeyError) as exc:
            self._say(f"payload: {exc!s}: {_USAGE}")

    def _dispatch(self, args: list[str]) -> None:
        if not args or args[0] == "status":
            self._say(self._status())
        elif args[0] == "tracks":
            self._print_tracks()
        elif args[0] == "alerts":
            pending = self.book.unacked()
            self._say(f"payload: {len(pending)} unacknowledged alert(s)")
            for e in pending:
                self._say(f"  [{e.entry_id}] {severity_name(e.alert.severity)}: "
                          f"{e.alert.text}")
        elif args[0] == "ack":
            if args[1] == "all":
                self._say(f"payload: acknowledged {self.book.ack_all()} alert(s)")
            else:
                ok = self.book.ack(int(args[1]))
                self._say(f"payload: alert {args[1]} " + ("acknowledged" if ok else
                                                          "unknown or already acknowledged"))
        elif args[0] == "track":
            self._cmd_track(args[1:])
        elif args[0] == "keep":
            # the operator's start/stop of keep-in-view: the payload then commands the
            # vehicle (only if its config allows it; a mode change takes it back)
            on = {"on": 1.0, "off": 0.0}.get(args[1])
            if on is None:
                raise ValueError(f"keep takes on or off, not {args[1]!r}")
            self._send_cmd(31010, (on,))
        elif args[0] == "set":
            self.pl_settings.command(args[1:])
        else:
            self._say(_USAGE)

    def _cmd_track(self, args: list[str]) -> None:
        ml = mavutil.mavlink
        if args[0] == "stop":
            self._send_cmd(ml.MAV_CMD_CAMERA_STOP_TRACKING, ())
        elif args[0] == "point":
            if len(args) not in (3, 4):
                raise ValueError("track point takes X Y [R]")
            self._send_cmd(ml.MAV_CMD_CAMERA_TRACK_POINT,
                           decode.point_params(*(float(a) for a in args[1:])))
        elif args[0] == "rect":
            if len(args) != 5:
                raise ValueError("track rect takes X0 Y0 X1 Y1")
            self._send_cmd(ml.MAV_CMD_CAMERA_TRACK_RECTANGLE,
                           decode.rect_params(*(float(a) for a in args[1:])))
        else:
            tid = int(args[0])
            sysid = self._target_sysid()
            pl = self._mine().get(sysid)
            try:
                params = decode.track_point(None if pl is None else pl.latest, tid)
            except KeyError:
                raise ValueError(f"track {tid} is not in the latest track list of system "
                                 f"{sysid}") from None
            self._send_cmd(ml.MAV_CMD_CAMERA_TRACK_POINT, params, sysid)

    @staticmethod
    def _params7(params: tuple[float, ...]) -> list[float]:
        return [*params, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0][:7]

    def _send_cmd(self, command: int, params: tuple[float, ...], sysid: int | None = None
                  ) -> None:
        sysid = self._target_sysid() if sysid is None else sysid
        comp = self.pl_settings.compid
        self.master.mav.command_long_send(sysid, comp, command, 0, *self._params7(params))
        self.pending[(sysid, comp, command)] = _Command(params, time.monotonic())
        self._say(f"payload: sent {_TRACK_CMDS[command]} to {sysid}/{comp}"
                  f" {[round(v, 4) for v in params]}")

    def _print_tracks(self) -> None:
        lists: list[decode.TrackList | None] = [p.latest for p in self._mine().values()
                                                if p.latest is not None]
        for tl in lists or [None]:
            for line in decode.format_tracks(tl, time.monotonic(), self.pl_settings.width,
                                             self.pl_settings.height):
                self._say(line)

    def _status(self) -> str:
        now = time.monotonic()
        parts = []
        for sysid, pl in (self._mine() or {0: _Payload(decode.HeartbeatWatch(0.0))}).items():
            last = pl.watch.last_s
            hb = "never" if last is None else f"{now - last:.1f} s ago"
            state = "LOST" if pl.watch.lost else ("ok" if last is not None else "waiting")
            if state == "ok" and pl.system_status in _DEGRADED_STATES:
                # the camera's own word, repeated every heartbeat: its "Payload degraded"
                # text may have been lost on the radio
                state = f"DEGRADED (heartbeat {_DEGRADED_STATES[pl.system_status]})"
            n_tracks = 0 if pl.latest is None else len(pl.latest.records)
            parts.append(f"sys {sysid} comp {self.pl_settings.compid} {state}, heartbeat "
                         f"{hb}; {n_tracks} track(s)")
        missed = sum(p.missed.missed for p in self.payloads.values())
        return (f"payload: {'; '.join(parts)}; alerts {self.counts['alerts']} "
                f"({len(self.book.unacked())} unacked, {missed} missed on the "
                f"link); track lists "
                f"{self.counts['track_lists']} (incomplete {self.tracks.incomplete}, bad "
                f"{self.tracks.bad}); texts incomplete {self.texts.incomplete}")


def init(mpstate: Any) -> UasPayloadModule:
    """MAVProxy's entry point (``module load uaspayload``)."""
    return UasPayloadModule(mpstate)
