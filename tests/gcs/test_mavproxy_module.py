"""The ``uaspayload`` MAVProxy module driven directly: real pymavlink messages (packed by
the sender's own MAVLink instance and parsed again, so the header's system, component and
sequence number are real), MAVProxy's own MPModule and settings, a stand-in for MAVProxy's
state (console, settings, the primary link), the module's clock under the test's control.

What the live-process test (``test_mavproxy.py``) cannot make happen on purpose: two
vehicles, a command or COMMAND_ACK lost, a packet heard on two links, bad arguments."""

from __future__ import annotations

import types
from typing import Any

import pytest

pytest.importorskip("MAVProxy")

from pymavlink.dialects.v20 import common as mavlink

import gcs_plugin.mavproxy_uaspayload as mod
from payload.publish import track_records as tr
from tests.gcs._procs import free_port, start_mavproxy, stop, wait_line


class _Console:
    def __init__(self) -> None:
        self.lines: list[str] = []

    def writeln(self, text: str, fg: str = "black", bg: str | None = None) -> None:
        self.lines.append(text)


class _Link:
    """MAVProxy's primary link: a MAVLink 2 sender (255/230) whose bytes are kept."""

    def __init__(self) -> None:
        self.sent: list[bytes] = []
        self.mav = mavlink.MAVLink(types.SimpleNamespace(write=self.sent.append),
                                   srcSystem=255, srcComponent=230)

    def commands(self) -> list[Any]:
        parser = mavlink.MAVLink(None)
        return [m for m in (parser.decode(bytearray(b)) for b in self.sent)
                if m.get_type() == "COMMAND_LONG"]


class _Station:
    """The module as MAVProxy holds it, with a clock the test moves."""

    def __init__(self, monkeypatch: pytest.MonkeyPatch, target_system: int = 0) -> None:
        self.now = 100.0
        monkeypatch.setattr(mod, "time", types.SimpleNamespace(monotonic=lambda: self.now))
        self.console = _Console()
        self.link = _Link()
        self.settings = types.SimpleNamespace(target_system=target_system,
                                              target_component=0, source_system=255,
                                              source_component=230)
        state = types.SimpleNamespace(console=self.console, command_map={}, completions={},
                                      settings=self.settings, public_modules={},
                                      multi_instance={}, instance_count={},
                                      master=lambda: self.link)
        self.module = mod.init(state)
        self._senders: dict[tuple[int, int], Any] = {}

    def hear(self, msg: Any, sysid: int = 1, comp: int = 100) -> None:
        """``msg`` sent by ``sysid``/``comp`` and handed to the module, as MAVProxy does."""
        self.hear_bytes(self.pack(msg, sysid, comp))

    def pack(self, msg: Any, sysid: int = 1, comp: int = 100) -> bytes:
        sender = self._senders.setdefault((sysid, comp),
                                          mavlink.MAVLink(None, srcSystem=sysid,
                                                          srcComponent=comp))
        raw = bytes(msg.pack(sender))
        sender.seq = (sender.seq + 1) % 256  # as MAVLink.send does: each packet its own seq
        return raw

    def hear_bytes(self, raw: bytes) -> None:
        self.module.mavlink_packet(mavlink.MAVLink(None).decode(bytearray(raw)))

    def tick(self, dt: float) -> None:
        """``dt`` seconds pass in steps of 0.1 s, the module's idle task run at each."""
        for _ in range(round(dt / 0.1)):
            self.now += 0.1
            self.module.idle_task()

    def cmd(self, line: str) -> None:
        self.module.cmd_payload(line.split())

    def said(self, text: str) -> list[str]:
        return [x for x in self.console.lines if text in x]


def _heartbeat() -> Any:
    return mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_CAMERA,
                                             mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3)


def _track_list(seq: int, cx: float, alerts_done: int) -> list[Any]:
    recs = [tr.TrackRecord(8, "confirmed", cx, 0.5, 0.1, 0.1, 2000)]
    return [mavlink.MAVLink_tunnel_message(0, 0, tr.PAYLOAD_TYPE_DEFAULT, len(p),
                                           list(p) + [0] * (128 - len(p)))
            for p in tr.pack_list(recs, seq, alerts_done)]


def _ack(command: int, result: int, target: tuple[int, int] = (255, 230)) -> Any:
    return mavlink.MAVLink_command_ack_message(command, result, 0, 0, *target)


@pytest.mark.parametrize("line", ["track point 0.5", "track point", "track rect 0.1 0.2",
                                  "track rect 0.1 0.2 0.3", "track point 0.5 0.5 0.1 0.2"])
def test_track_commands_with_the_wrong_number_of_values_give_usage_and_send_nothing(
        monkeypatch, line):
    # GIVEN the module with a payload heard
    s = _Station(monkeypatch)
    s.hear(_heartbeat())
    # WHEN the operator leaves out a value (or adds one): before, point_params' TypeError
    # left the module and MAVProxy printed "ERROR in command" (a traceback with moddebug)
    s.cmd(line)
    # THEN the module says what the command takes, and nothing goes out
    assert s.said("usage: payload"), s.console.lines
    assert s.link.commands() == []


def test_two_vehicles_each_get_their_own_track_list_command_and_silence_warning(monkeypatch):
    # GIVEN two vehicles whose cameras (system 1 and 2, component 100) both report a track 8,
    # at other places; camera 1 had finished 5 alerts before this station listened
    s = _Station(monkeypatch, target_system=2)  # MAVProxy targets vehicle 2
    for _ in range(3):
        s.hear(_heartbeat(), 1)
        s.hear(_heartbeat(), 2)
        s.tick(1.0)
    for seq in (1, 2, 3):
        for m in _track_list(seq, 0.2, alerts_done=5):
            s.hear(m, 1)
        for m in _track_list(seq, 0.9, alerts_done=0):
            s.hear(m, 2)
    s.hear(_heartbeat(), 1)  # camera 1 spoke last
    # THEN no alert is reported missed (camera 1's five came before the station listened)
    assert s.said("did not reach this station") == []
    # WHEN the operator selects track 8
    s.cmd("track 8")
    # THEN the command goes to the targeted vehicle's camera, at that camera's track 8
    (cmd,) = s.link.commands()
    assert (cmd.target_system, cmd.target_component) == (2, 100)
    assert cmd.param1 == pytest.approx(0.9, abs=1e-4)
    s.hear(_ack(2004, 0), 2)
    # WHEN camera 2 goes silent while camera 1 goes on
    for _ in range(7):
        s.hear(_heartbeat(), 1)
        s.tick(1.0)
    # THEN the operator is warned about camera 2, and only about it
    warned = s.said("PAYLOAD WARNING: no heartbeat")
    assert len(warned) == 1 and "system 2" in warned[0], s.console.lines
    s.cmd("status")
    assert "sys 1 comp 100 ok" in s.console.lines[-1]
    assert "sys 2 comp 100 LOST" in s.console.lines[-1]


def test_with_two_cameras_and_neither_targeted_a_command_asks_which(monkeypatch):
    s = _Station(monkeypatch, target_system=0)  # no autopilot heard: MAVProxy targets none
    s.hear(_heartbeat(), 1)
    s.hear(_heartbeat(), 2)
    s.cmd("track stop")
    assert s.said("choose one with 'vehicle <sysid>'") and s.link.commands() == []
    s.settings.target_system = 1  # `vehicle 1`
    s.cmd("track stop")
    assert [c.target_system for c in s.link.commands()] == [1]


def test_a_command_without_ack_is_sent_again_and_the_operator_told_when_none_comes(
        monkeypatch):
    # GIVEN a payload heard, its link dropping everything the station sends
    s = _Station(monkeypatch)
    s.hear(_heartbeat())
    # WHEN the operator asks for a point and no COMMAND_ACK ever comes
    s.cmd("track point 0.25 0.75 0.1")
    s.tick(6.0)
    # THEN it went out 3 times (confirmation 0, 1, 2, as MAVLink's command protocol has it),
    # the same point each time, and the operator is told it went unanswered
    cmds = s.link.commands()
    assert [c.confirmation for c in cmds] == [0, 1, 2]
    assert all((c.command, c.target_system, c.target_component) == (2004, 1, 100)
               for c in cmds)
    assert all(c.param1 == pytest.approx(0.25) and c.param2 == pytest.approx(0.75)
               for c in cmds)
    assert s.said("TRACK_POINT: no COMMAND_ACK from 1/100 after 3 sends"), s.console.lines
    # WHEN another command is lost once, and its second send is answered
    s.cmd("track stop")
    s.tick(2.0)
    s.hear(_ack(2010, 4))
    s.tick(5.0)
    # THEN it went out twice, the answer (not ACCEPTED) is shown, and no more sends follow
    assert [c.confirmation for c in s.link.commands()[3:]] == [0, 1]
    assert s.said("payload: STOP_TRACKING FAILED from 1/100")
    assert not s.said("STOP_TRACKING: no COMMAND_ACK")


def test_an_ack_addressed_to_another_ground_station_is_not_shown(monkeypatch):
    # GIVEN another GCS (255/190) commanding the camera through the same link
    s = _Station(monkeypatch)
    s.hear(_heartbeat())
    s.cmd("track point 0.5 0.5")
    # WHEN the camera answers that GCS, then this station
    s.hear(_ack(2004, 4, target=(255, 190)))
    assert not s.said("TRACK_POINT FAILED")
    s.hear(_ack(2004, 0))
    # THEN only this station's answer is shown
    assert s.said("payload: TRACK_POINT ACCEPTED from 1/100")
    s.tick(5.0)
    assert len(s.link.commands()) == 1


def test_an_ack_heard_on_two_links_is_shown_once(monkeypatch):
    # GIVEN a command answered once, the answer arriving on two links
    s = _Station(monkeypatch)
    s.hear(_heartbeat())
    s.cmd("track point 0.5 0.5")
    pkt = s.pack(_ack(2004, 0))
    s.hear_bytes(pkt)
    s.hear_bytes(pkt)
    # THEN it is shown once; a later answer (a new packet) is shown again
    assert len(s.said("TRACK_POINT ACCEPTED")) == 1
    s.cmd("track point 0.4 0.4")
    s.hear_bytes(s.pack(_ack(2004, 0)))
    assert len(s.said("TRACK_POINT ACCEPTED")) == 2


def test_an_alert_heard_on_two_links_is_shown_once(monkeypatch):
    # GIVEN the same packets arriving twice (MAVProxy with a backup radio: --master twice)
    s = _Station(monkeypatch)
    short = s.pack(mavlink.MAVLink_statustext_message(1, b"Intruder #2 new", 0, 0))
    text = "Intruder #3 confirmed: person walking north-east at 1.4 m/s, near the fence"
    raw = text.encode()
    chunked = [s.pack(mavlink.MAVLink_statustext_message(1, raw[i:i + 50], 7, i // 50))
               for i in range(0, len(raw), 50)]
    for pkt in (short, short, chunked[0], chunked[0], chunked[1], chunked[1]):
        s.hear_bytes(pkt)
    s.tick(3.0)
    # THEN each alert is shown once, whole, and the book holds two
    shown = s.said("PAYLOAD ALERT")
    assert shown == ["PAYLOAD ALERT [1] ALERT (sys 1 comp 100): Intruder #2 new",
                     f"PAYLOAD ALERT [2] ALERT (sys 1 comp 100): {text}"], shown
    assert len(s.module.book.unacked()) == 2 and s.module.texts.incomplete == 0
    # WHEN the payload sends the same text again (a new packet)
    s.hear(mavlink.MAVLink_statustext_message(1, b"Intruder #2 new", 0, 0))
    # THEN it is shown again
    assert len(s.said("Intruder #2 new")) == 2


def test_a_chunk_the_primary_link_lost_and_the_backup_brings_late_makes_one_alert(
        monkeypatch):
    # GIVEN a three-chunk alert: the primary link loses its middle chunk, the backup link
    # (slower) brings all three after the primary's last
    s = _Station(monkeypatch)
    text = "Intruder #4 confirmed: vehicle on the track heading south, 6 m/s, " * 2
    raw = text.encode()
    pkts = [s.pack(mavlink.MAVLink_statustext_message(1, raw[i:i + 50], 11, i // 50))
            for i in range(0, len(raw), 50)]
    assert len(pkts) == 3
    for pkt in (pkts[0], pkts[2], pkts[0], pkts[1], pkts[2]):
        s.hear_bytes(pkt)
        s.tick(0.1)
    s.tick(3.0)
    # THEN the operator sees it once, whole (before: a cut "[...]" alert at once, then the
    # late chunk alone as a second cut alert)
    assert s.said("PAYLOAD ALERT") == [f"PAYLOAD ALERT [1] ALERT (sys 1 comp 100): {text}"]
    assert s.module.texts.incomplete == 0


def test_track_lists_heard_on_two_links_are_each_one_list_none_incomplete(monkeypatch):
    # GIVEN lists of seven tracks (two TUNNEL parts each) whose packets all come twice
    # (a backup radio), one list a second
    s = _Station(monkeypatch)
    recs = [tr.TrackRecord(i, "confirmed", 0.1 * i, 0.5, 0.05, 0.05, 1000) for i in range(7)]
    for seq in range(4):
        pkts = [s.pack(mavlink.MAVLink_tunnel_message(0, 0, tr.PAYLOAD_TYPE_DEFAULT, len(p),
                                                      list(p) + [0] * (128 - len(p))))
                for p in tr.pack_list(recs, seq)]
        for pkt in pkts:
            s.hear_bytes(pkt)
            s.hear_bytes(pkt)
        s.tick(1.0)
    # THEN each list counts once and none is called incomplete (before: the copy of each
    # list's last part began a list that the next list's first part abandoned, so the
    # status said 3 of 4 lists were incomplete)
    s.cmd("status")
    assert "track lists 4 (incomplete 0, bad 0)" in s.console.lines[-1], s.console.lines[-1]
    latest = s.module.payloads[(1, 100)].latest
    assert latest is not None and latest.list_seq == 3 and len(latest.records) == 7
    assert s.module.tracks.duplicates == 4


def test_a_heartbeat_timeout_of_zero_is_refused(monkeypatch):
    # GIVEN a payload beating at 1 Hz
    s = _Station(monkeypatch)
    s.hear(_heartbeat())
    # WHEN the operator sets the timeout to 0 (before: accepted, and the warning and
    # "heartbeat back" came with every heartbeat)
    s.cmd("set timeout 0")
    for _ in range(3):
        s.tick(1.0)
        s.hear(_heartbeat())
    # THEN the setting keeps its value and no warning is raised
    assert s.module.pl_settings.timeout == 5.0
    assert s.said("PAYLOAD WARNING") == []


def test_a_camera_whose_heartbeat_says_critical_is_not_shown_ok(monkeypatch):
    # GIVEN the camera's heartbeat: MAV_STATE_CRITICAL while it is degraded (docs/mavlink.md)
    s = _Station(monkeypatch)
    critical = _heartbeat()
    critical.system_status = mavlink.MAV_STATE_CRITICAL
    s.hear(critical)
    # WHEN the operator asks for the status (its "Payload degraded" text lost on the radio)
    s.cmd("status")
    # THEN it says degraded (before: "ok", the heartbeat's state was not read)
    assert "sys 1 comp 100 DEGRADED (heartbeat MAV_STATE_CRITICAL)," in s.console.lines[-1], \
        s.console.lines[-1]
    # AND ok again once the heartbeat says active
    s.hear(_heartbeat())
    s.cmd("status")
    assert "sys 1 comp 100 ok, heartbeat" in s.console.lines[-1], s.console.lines[-1]


@pytest.mark.timeout(60)
def test_real_mavproxy_with_two_links_shows_an_alert_once():
    # GIVEN MAVProxy with two links to the vehicle (its documented backup-link setup)
    import socket
    import time

    p1, p2 = free_port(), free_port()
    mp, mp_out = start_mavproxy(p1, f"--master=udpin:127.0.0.1:{p2}")
    seen: list[str] = []
    try:
        assert wait_line(mp_out, r"Loaded module uaspayload", 20, seen), seen[-10:]
        sender = mavlink.MAVLink(None, srcSystem=1, srcComponent=100)
        hb = bytes(_heartbeat().pack(sender))
        text = bytes(mavlink.MAVLink_statustext_message(1, b"Intruder #1 new", 0, 0)
                     .pack(sender))
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
            for _ in range(2):
                for port in (p1, p2):
                    sock.sendto(hb, ("127.0.0.1", port))
                time.sleep(0.3)
            # WHEN the camera's alert arrives on both links
            for port in (p1, p2):
                sock.sendto(text, ("127.0.0.1", port))
            assert wait_line(mp_out, r"PAYLOAD ALERT \[1\] .*Intruder #1 new", 10, seen)
            # THEN it is not shown a second time
            assert wait_line(mp_out, r"PAYLOAD ALERT \[2\]", 2, seen) is None, seen[-10:]
    finally:
        stop(mp)
