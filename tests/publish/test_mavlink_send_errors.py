"""Send errors pymavlink swallows (UDP, TCP) are counted and told, and TCP frames stay whole.

Before `payload/publish/mavlink/_sendwatch.py` a `udpout:` link to a broadcast address sent
nothing (EACCES on every datagram) while `msgs_out` counted every message as sent, and a
TCP peer that stopped reading received frames cut in two.
"""

from __future__ import annotations

import dataclasses
import socket

from payload.alerts import AlertKind, Severity
from payload.config.schema import AlertConfig, MavlinkConfig, PayloadConfig
from payload.events import Sensor
from payload.publish.alerts import AlertRules
from payload.publish.mavlink import MavlinkCamera
from payload.publish.mavlink._mav import mavlink as mav
from payload.publish.mavlink._mav import mavutil
from payload.publish.mavlink._sendwatch import SendWatch
from payload.publish.messages import Health
from payload.records import RecordingInfo
from payload.sinks import Sinks
from tests.publish.mavlink_helpers import free_udp_port, wait_for

SENSOR = Sensor(346, 260, "DAVIS346")


def test_udpout_to_a_broadcast_address_counts_every_send_as_failed_and_says_why() -> None:
    # GIVEN a user who typed the subnet broadcast as udpout: (Linux refuses it: EACCES)
    port = free_udp_port()
    cfg = MavlinkConfig(enabled=True, connection=f"udpout:255.255.255.255:{port}", system_id=1)
    cam = MavlinkCamera(cfg, SENSOR)
    cam.start()
    try:
        # THEN heartbeats fail, are counted as such, and none is counted as sent
        assert wait_for(lambda: cam.snapshot()["dropped"].get("send_error", 0) >= 2)
        snap = cam.snapshot()
        assert cam.msgs_out == 0 and snap["gauges"]["send_failing"] == 1
        assert cam.send_failure is not None and "udpbcast" in cam.send_failure
    finally:
        cam.close()


def _tcp_pair() -> tuple[socket.socket, socket.socket, object]:
    """A listening peer with a tiny receive buffer, and a pymavlink TCP client link to it."""
    srv = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    srv.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 2048)
    srv.bind(("127.0.0.1", 0))
    srv.listen(1)
    conn = mavutil.mavlink_connection(f"tcp:127.0.0.1:{srv.getsockname()[1]}",
                                      source_system=1, source_component=100)
    peer, _ = srv.accept()
    conn.port.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 4096)
    return srv, peer, conn


def _drain(peer: socket.socket) -> bytes:
    peer.settimeout(0.3)
    data = b""
    while True:
        try:
            chunk = peer.recv(65536)
        except TimeoutError:
            return data
        if not chunk:
            return data
        data += chunk


def _ftp(conn: object, i: int) -> None:
    """A 263-byte frame numbered ``i``: frames this large are what a full socket takes in part."""
    payload = i.to_bytes(4, "big") + b"\xa5" * 247  # no zero tail: MAVLink 2 would trim it
    conn.mav.file_transfer_protocol_send(0, 1, 100, list(payload))


def _numbers(data: bytes) -> tuple[list[int], int]:
    parser = mav.MAVLink(None)
    parser.robust_parsing = True
    msgs = parser.parse_buffer(data) or []
    got = [int.from_bytes(bytes(m.payload[:4]), "big") for m in msgs
           if m.get_type() == "FILE_TRANSFER_PROTOCOL"]
    return got, sum(m.get_type() == "BAD_DATA" for m in msgs)


def test_a_tcp_peer_that_stops_reading_gets_whole_frames_and_every_unsent_one_is_reported(
) -> None:
    srv, peer, conn = _tcp_pair()
    try:
        watch = SendWatch(conn)
        sent, failed = [], 0
        # WHEN the peer reads nothing while 2000 frames are sent
        for i in range(2000):
            watch.ensure()
            _ftp(conn, i)
            if watch.take_error() is None:
                sent.append(i)
            else:
                failed += 1
        # THEN the full buffer was reported, not swallowed
        assert failed > 0 and sent, (failed, len(sent))
        assert watch.partial_sends >= 1  # a frame the socket took in part: its rest waits
        # AND once the peer reads (and the next send brings the rest of a part-sent frame),
        # it has exactly the frames reported sent, each whole
        data = _drain(peer)
        watch.ensure()
        _ftp(conn, 99_999)
        assert watch.take_error() is None  # with the buffer drained, sends go out again
        data += _drain(peer)
        got, bad = _numbers(data)
        assert bad == 0, f"{bad} cut frames reached the peer"
        assert got == [*sent, 99_999]
    finally:
        conn.close()
        peer.close()
        srv.close()


def test_without_the_watch_a_stalled_tcp_peer_gets_cut_frames() -> None:
    """The reason for the watch, measured: pymavlink alone cuts frames on a full socket."""
    srv, peer, conn = _tcp_pair()
    try:
        for i in range(2000):
            _ftp(conn, i)
        data = _drain(peer)
        for i in range(20):
            _ftp(conn, 10_000 + i)
        data += _drain(peer)
        _, bad = _numbers(data)
        assert bad > 0, "pymavlink kept every frame whole"
    finally:
        conn.close()
        peer.close()
        srv.close()


def test_failing_sends_raise_a_mavlink_warning_over_zenoh_that_recovers() -> None:
    cfg = AlertConfig()
    rules = AlertRules(cfg)
    err = "[Errno 101] Network is unreachable (no route to the ground station: ...)"
    s = cfg.hold_us
    assert rules.on_health(Health(t_us=0, mavlink_send_error=err)) == []  # held first
    (a,) = rules.on_health(Health(t_us=s, mavlink_send_error=err))
    assert a.kind is AlertKind.PAYLOAD_DEGRADED and a.severity is Severity.WARNING
    assert a.text == f"Payload degraded: MAVLink sends fail: {err}"
    assert "mavlink" in rules.degraded
    later = max(2 * s, cfg.min_repeat_us + s)
    rules.on_health(Health(t_us=later))
    (b,) = rules.on_health(Health(t_us=later + s))
    assert b.kind is AlertKind.PAYLOAD_RECOVERED and "mavlink" in b.text
    rt = Health.from_json(5, Health(t_us=5, mavlink_send_error=err).to_json())
    assert rt.mavlink_send_error == err
    assert Health.from_json(5, Health(t_us=5).to_json()).mavlink_send_error is None


def test_the_run_tells_failing_mavlink_sends_in_its_health_and_alerts_not_as_critical(
) -> None:
    # GIVEN the sinks of a run whose MAVLink link sends to a broadcast address, zenoh off
    cfg = PayloadConfig()
    cfg = dataclasses.replace(
        cfg, zenoh=dataclasses.replace(cfg.zenoh, enabled=False),
        frames=dataclasses.replace(cfg.frames, enabled=False),
        mavlink=dataclasses.replace(cfg.mavlink, enabled=True, system_id=1,
                                    connection=f"udpout:255.255.255.255:{free_udp_port()}"))
    info = RecordingInfo("sim", SENSOR.name, SENSOR.width_px, SENSOR.height_px)
    sinks = Sinks(cfg, SENSOR, info, None, "{}")
    sinks.start()
    try:
        assert sinks.mavlink is not None
        assert wait_for(lambda: sinks.mavlink.send_failure is not None)
        # WHEN health is reported over longer than the alert rules' hold
        hold = cfg.alerts.hold_us
        h0 = sinks.on_health(0, 1e6, 0.0, [])
        sinks.on_health(hold, 1e6, 0.0, [])
        # THEN health names the failure, one WARNING says it, and the heartbeat stays ACTIVE
        assert h0.mavlink_send_error is not None and "udpbcast" in h0.mavlink_send_error
        (a,) = [a for a in sinks.alerts_sent if a.kind is AlertKind.PAYLOAD_DEGRADED]
        assert a.severity is Severity.WARNING and "MAVLink sends fail" in a.text
        assert sinks.mavlink._health["degraded"] is False
    finally:
        sinks.close()
