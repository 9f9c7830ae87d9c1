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

Commands go out on the primary link (``self.master``) to the payload's system id (learned
from its heartbeat) and component ``compid``; their COMMAND_ACK is printed. The decoding is
in :mod:`gcs_plugin.decode` and :mod:`gcs_plugin.alerts`, testable without MAVProxy.
"""

from __future__ import annotations

import time
from typing import Any

from MAVProxy.modules.lib import mp_module, mp_settings
from pymavlink import mavutil

from gcs_plugin import decode
from gcs_plugin.alerts import AlertBook, MissedAlerts, StatustextAssembler, severity_name

# 31010 (MAV_CMD_USER_1): the payload's keep-in-view start (param1 1) / stop (0)
_TRACK_CMDS = {2004: "TRACK_POINT", 2005: "TRACK_RECTANGLE", 2010: "STOP_TRACKING",
               31010: "KEEP_IN_VIEW"}
_RESULTS = {0: "ACCEPTED", 1: "TEMPORARILY_REJECTED", 2: "DENIED", 3: "UNSUPPORTED",
            4: "FAILED", 5: "IN_PROGRESS", 6: "CANCELLED"}
_USAGE = ("usage: payload [status|tracks|alerts|ack <id>|all|track <id>|point x y [r]|"
          "rect x0 y0 x1 y1|stop|keep on|off|set <name> <value>]")


class UasPayloadModule(mp_module.MPModule):
    """The module object MAVProxy keeps while it is loaded."""

    def __init__(self, mpstate: Any) -> None:
        super().__init__(mpstate, "uaspayload", "event-camera payload alerts and tracks",
                         multi_vehicle=True)
        self.pl_settings = mp_settings.MPSettings([
            ("timeout", float, 5.0),  # s without heartbeat before the warning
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
        self.latest: decode.TrackList | None = None
        self.watch = decode.HeartbeatWatch(self.pl_settings.timeout)
        self.payload_sysid = 0
        self.counts = {"alerts": 0, "track_lists": 0, "acks": 0, "heartbeats": 0}
        self.missed = MissedAlerts()

    # ---- output --------------------------------------------------------------------------

    def _say(self, text: str, fg: str = "black") -> None:
        self.mpstate.console.writeln(text, fg=fg)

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
        if mtype == "HEARTBEAT":
            self.payload_sysid = m.get_srcSystem()
            self.counts["heartbeats"] += 1
            if self.watch.beat(now) == "recovered":
                self._say("payload: heartbeat back", fg="green")
        elif mtype == "STATUSTEXT":
            st = self.texts.feed(m.get_srcSystem(), comp, m.severity, m.text,
                                 getattr(m, "id", 0), getattr(m, "chunk_seq", 0), now)
            if st is not None:
                self._show_alert(st)
        elif mtype == "TUNNEL":
            self.tracks.payload_type = self.pl_settings.payload_type
            tl = self.tracks.feed(m.get_srcSystem(), comp, m.payload_type, bytes(m.payload),
                                  m.payload_length, now)
            if tl is not None:
                self.latest = tl
                self.counts["track_lists"] += 1
                seen = self.texts.started.get((m.get_srcSystem(), comp), 0)
                new = self.missed.update(tl.alerts_done, seen)
                if new:
                    self._say(f"PAYLOAD WARNING: {new} payload alert(s) did not reach this "
                              f"station over MAVLink ({self.missed.missed} in all; radio "
                              "dropout?): the zenoh ground app and the payload's log have "
                              "them", fg="red")
                if self.pl_settings.verbose:
                    self._print_tracks()
        elif mtype == "COMMAND_ACK" and m.command in _TRACK_CMDS:
            self.counts["acks"] += 1
            self._say(f"payload: {_TRACK_CMDS[m.command]} "
                      f"{_RESULTS.get(m.result, str(m.result))}")

    def idle_task(self) -> None:
        now = time.monotonic()
        for st in self.texts.expire(now):
            self._show_alert(st)
        self.watch.timeout_s = self.pl_settings.timeout
        if self.watch.check(now) == "lost":
            self._say(f"PAYLOAD WARNING: no heartbeat from component {self.pl_settings.compid}"
                      f" for {self.pl_settings.timeout:.1f} s", fg="red")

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
            self._send_cmd(ml.MAV_CMD_CAMERA_TRACK_POINT,
                           decode.point_params(*(float(a) for a in args[1:4])))
        elif args[0] == "rect":
            self._send_cmd(ml.MAV_CMD_CAMERA_TRACK_RECTANGLE,
                           decode.rect_params(*(float(a) for a in args[1:5])))
        else:
            tid = int(args[0])
            try:
                params = decode.track_point(self.latest, tid)
            except KeyError:
                raise ValueError(f"track {tid} is not in the latest track list") from None
            self._send_cmd(ml.MAV_CMD_CAMERA_TRACK_POINT, params)

    def _send_cmd(self, command: int, params: tuple[float, ...]) -> None:
        p = [*params, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0][:7]
        sysid = self.payload_sysid or self.target_system
        self.master.mav.command_long_send(sysid, self.pl_settings.compid, command, 0, *p)
        self._say(f"payload: sent {_TRACK_CMDS[command]} to {sysid}/{self.pl_settings.compid}"
                  f" {[round(v, 4) for v in params]}")

    def _print_tracks(self) -> None:
        for line in decode.format_tracks(self.latest, time.monotonic(), self.pl_settings.width,
                                         self.pl_settings.height):
            self._say(line)

    def _status(self) -> str:
        last = self.watch.last_s
        hb = "never" if last is None else f"{time.monotonic() - last:.1f} s ago"
        state = "LOST" if self.watch.lost else ("ok" if last is not None else "waiting")
        n_tracks = 0 if self.latest is None else len(self.latest.records)
        return (f"payload: sys {self.payload_sysid} comp {self.pl_settings.compid} {state}, "
                f"heartbeat {hb}; {n_tracks} track(s); alerts {self.counts['alerts']} "
                f"({len(self.book.unacked())} unacked, {self.missed.missed} missed on the "
                f"link); track lists "
                f"{self.counts['track_lists']} (incomplete {self.tracks.incomplete}, bad "
                f"{self.tracks.bad}); texts incomplete {self.texts.incomplete}")


def init(mpstate: Any) -> UasPayloadModule:
    """MAVProxy's entry point (``module load uaspayload``)."""
    return UasPayloadModule(mpstate)
