"""Camera component against the autopilot stand-in and raw pymavlink peers: telemetry,
system-id learning, signing, rate limiting, logging hook."""

from __future__ import annotations

import contextlib
import itertools
import math
import os
import pty
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from typing import Any

import pytest

from payload.alerts import Alert, AlertKind, Severity
from payload.config.schema import MavlinkConfig
from payload.errors import ConfigError
from payload.events import Sensor
from payload.publish.mavlink import MavlinkCamera
from payload.publish.mavlink._mav import load_signing_key, mavutil, open_connection
from payload.publish.mavlink._mav import mavlink as mav
from payload.publish.mavlink.autopilot import AutopilotStandIn, fixed_pose
from payload.records import TelemetrySample
from payload.track import TrackStatus
from tests.publish.mavlink_helpers import free_udp_port, heard_by_camera, track, wait_for

SENSOR = Sensor(346, 260, "DAVIS346")


def _camera(**kw: Any) -> tuple[MavlinkCamera, int]:
    port = free_udp_port()
    cfg = MavlinkConfig(enabled=True, connection=f"udpin:127.0.0.1:{port}", **kw)
    return MavlinkCamera(cfg, SENSOR), port


def _peer(port: int, key: bytes | None = None) -> Any:
    conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=255,
                                      source_component=190)
    if key is not None:
        conn.setup_signing(key, sign_outgoing=True)
    return conn


def _ack(peer: Any, command: int, timeout_s: float = 2.0) -> Any:
    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end:
        m = peer.recv_match(type="COMMAND_ACK", blocking=True, timeout=0.1)
        if m is not None and m.command == command:
            return m
        peer.mav.heartbeat_send(6, 8, 0, 0, 4)  # keep the udpin side's reply address fresh
    return None



@contextlib.contextmanager
def _linked(**kw: Any) -> Iterator[tuple[MavlinkCamera, Any]]:
    """A started camera (system id 1) and a peer it has heard from (so the udpin side knows
    where to send); both closed on exit."""
    cam, port = _camera(system_id=1, **kw)
    with heard_by_camera(cam, port) as peer:
        yield cam, peer


def _raise_alerts(cam: MavlinkCamera, n: int) -> None:
    for i in range(n):
        assert cam.alert(Alert(i, 0, AlertKind.INTRUDER_NEW, Severity.ALERT, f"intruder {i}"))

def test_autopilot_telemetry_reaches_latest_telemetry() -> None:
    cam, port = _camera(system_id=0)  # learn the system id from the autopilot
    replay = [
        TelemetrySample(0, 37.4109, -6.0016, 20.0, (0, 0, 20), (1.5, -0.5, 0.2), 0.05, -0.1, 0.3),
        TelemetrySample(10_000_000, 37.4110, -6.0015, 21.0, (0, 0, 21), (0, 0, 0), 0, 0, -2.0),
    ]
    ap = AutopilotStandIn(f"udpout:127.0.0.1:{port}", replay, position_hz=20, attitude_hz=20,
                          system_id=7, home_amsl_m=100.0)
    cam.start()
    ap.start()
    try:
        assert wait_for(lambda: cam.latest_telemetry() is not None, 5.0)
        assert cam.system_id == 7
        cam.update([], 5_000_000)
        time.sleep(0.3)
        s = cam.latest_telemetry()
        assert s is not None
        assert s.lat_deg == pytest.approx(37.4109, abs=1e-7)
        assert s.lon_deg == pytest.approx(-6.0016, abs=1e-7)
        assert s.alt_m == pytest.approx(20.0, abs=1e-3)
        assert s.velocity_enu_mps == pytest.approx((1.5, -0.5, 0.2), abs=0.011)
        assert (s.roll_rad, s.pitch_rad, s.yaw_rad) == pytest.approx((0.05, -0.1, 0.3), abs=1e-6)
        assert s.enu_m == pytest.approx((0.0, 0.0, 20.0), abs=0.02)  # origin = first fix
        # stream time follows the last update() (5 s) plus the wall time since
        assert 5_000_000 <= s.t_us <= 5_000_000 + 1_000_000
        assert len(cam.telemetry_history()) >= 5
        assert cam.stats.dropped == {}
    finally:
        ap.close()
        cam.close()
    assert ap.sent["HEARTBEAT"] >= 1 and ap.sent["GLOBAL_POSITION_INT"] >= 5


def test_telemetry_heard_before_the_stream_starts_is_put_on_stream_time() -> None:
    # GIVEN an autopilot streaming position and attitude before the first package (a replay
    # of a file without telemetry, whose stream time starts near 0)
    cam, port = _camera(system_id=0)
    ap = AutopilotStandIn(f"udpout:127.0.0.1:{port}", [fixed_pose(37.41, -6.0, 20.0)], position_hz=20,
                          attitude_hz=20, system_id=7)
    cam.start()
    ap.start()
    try:
        assert wait_for(lambda: len(cam.telemetry_history()) >= 3, 5.0)
        early = cam.telemetry_history()
        # WHEN the first package arrives at stream time 1 ms
        cam.update([], 1_000)
        # THEN the samples heard before it are stamped just before it, in stream time
        # (before: monotonic µs, ~1e10 and more, so every later sample looked older)
        moved = cam.telemetry_history()[:len(early)]
        assert all(-5_000_000 < s.t_us <= 1_000 for s in moved), [s.t_us for s in moved]
        assert [s.t_us for s in moved] == sorted(s.t_us for s in moved)
        # and the later ones continue after them
        n = len(cam.telemetry_history())
        assert wait_for(lambda: len(cam.telemetry_history()) >= n + 3, 5.0)
        hist = cam.telemetry_history()
        assert [s.t_us for s in hist] == sorted(s.t_us for s in hist)
        assert hist[-1].t_us < 5_000_000
    finally:
        ap.close()
        cam.close()


def test_positions_without_a_fix_never_become_telemetry() -> None:
    # GIVEN an ArduPilot-like autopilot (system 1) that sends lat = lon = 0 until its EKF
    # has an origin, then a real fix, then loses it again
    cam, port = _camera(system_id=1)
    ap = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=1,
                                    source_component=1)
    cam.start()

    def send_pos(lat_e7: int, lon_e7: int, n: int = 3) -> None:
        for _ in range(n):
            ap.mav.global_position_int_send(0, lat_e7, lon_e7, 120_000, 20_000, 0, 0, 0, 0)
            ap.mav.attitude_send(0, 0.01, -0.02, 1.0, 0, 0, 0)
            time.sleep(0.01)

    def no_fix() -> int:
        return int(cam.snapshot()["dropped"].get("no_fix_positions", 0))

    try:
        send_pos(0, 0)
        assert wait_for(lambda: no_fix() == 3)
        assert cam.latest_telemetry() is None  # no sample at Null Island
        send_pos(374_109_000, -60_016_000)
        assert wait_for(lambda: cam.latest_telemetry() is not None)
        fix = cam.latest_telemetry()
        assert fix is not None and abs(fix.lat_deg - 37.4109) < 1e-6
        # THEN the ENU origin is the first real fix, not (0, 0)
        assert abs(fix.enu_m[0]) < 1.0 and abs(fix.enu_m[1]) < 1.0
        n_before = cam.snapshot()["gauges"]["telemetry_samples"]
        send_pos(0, 0)  # the fix is lost: no more samples (geolocation goes stale)
        assert wait_for(lambda: no_fix() == 6)
        ap.mav.attitude_send(0, 0.01, -0.02, 1.0, 0, 0, 0)
        time.sleep(0.1)
        assert cam.snapshot()["gauges"]["telemetry_samples"] == n_before
    finally:
        cam.close()
        ap.close()


def test_autopilot_cli_runs_and_stops() -> None:
    port = free_udp_port()
    listener = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}")
    proc = subprocess.run(
        [sys.executable, "-m", "payload.publish.mavlink.autopilot", "--connect",
         f"udpout:127.0.0.1:{port}", "--duration", "1.0", "--lat", "10.5", "--alt", "30"],
        capture_output=True, text=True, timeout=30)
    assert proc.returncode == 0, proc.stderr
    assert '"GLOBAL_POSITION_INT"' in proc.stdout
    m = listener.recv_match(type="GLOBAL_POSITION_INT", blocking=True, timeout=2)
    listener.close()
    assert m is not None and m.lat == 105_000_000 and m.relative_alt == 30_000


def test_silent_until_system_id_known() -> None:
    cam, port = _camera(system_id=0)
    peer = _peer(port)
    cam.start()
    try:
        for _ in range(20):
            peer.mav.heartbeat_send(6, 8, 0, 0, 4)  # a GCS: not an autopilot to learn from
            time.sleep(0.02)
        assert cam.system_id == 0 and cam.msgs_out == 0
    finally:
        cam.close()
        peer.close()


def test_alerts_still_waiting_at_close_are_counted_unsent() -> None:
    with _linked(statustext_rate_hz=0.01, statustext_burst=1) as (cam, peer):
        _raise_alerts(cam, 3)
        assert [t for t, _ in _statustexts(peer, 0.5)] == ["intruder 0"]
        cam.close()
    # closed twice (here and on leaving): nothing counted twice
    assert cam.stats.dropped["statustext_unsent"] == 2


def test_an_alert_handed_over_just_before_close_goes_out_when_a_token_is_there() -> None:
    # GIVEN a linked camera whose token bucket is full
    with _linked() as (cam, peer):
        # WHEN an alert (the last package's "lost") is handed over right before the payload
        # stops
        assert cam.alert(Alert(1, 0, AlertKind.INTRUDER_LOST, Severity.WARNING,
                               "Intruder #1 lost (track ended)"))
        cam.close()
        # THEN it reaches the ground station (before: dropped as statustext_unsent each
        # time, the thread stopped before it looked at the queue)
        assert [t for t, _ in _statustexts(peer, 0.3)] == ["Intruder #1 lost (track ended)"]
        assert "statustext_unsent" not in cam.stats.dropped
        assert cam.alerts_done == 1


def test_alerts_raised_before_the_autopilot_is_heard_go_out_once_it_is() -> None:
    # GIVEN alerts queued while no autopilot heartbeat has come, longer ago than the
    # largest wait allowed for tokens
    cam, port = _camera(system_id=0, statustext_max_delay_s=0.1)
    peer = _peer(port)
    cam.start()
    try:
        _raise_alerts(cam, 2)
        time.sleep(0.3)
        # WHEN the autopilot is heard
        peer.mav.heartbeat_send(2, 3, 0, 0, 4)  # quadrotor, ArduPilot
        # THEN both go out (the wait for the link is not a wait for tokens)
        assert [t for t, _ in _statustexts(peer, 1.0)] == ["intruder 0", "intruder 1"]
        assert "statustext_stale" not in cam.stats.dropped
    finally:
        cam.close()
        peer.close()


def test_signed_peer_accepted_unsigned_rejected(tmp_path: Any) -> None:
    key = bytes(range(1, 33))
    key_file = tmp_path / "mav.key"
    key_file.write_text(key.hex())
    cam, port = _camera(system_id=1, signing_key_path=str(key_file))
    cam.start()
    signed = _peer(port, key)
    try:
        signed.mav.command_long_send(1, 100, 512, 0, 259, 0, 0, 0, 0, 0, 0)
        ack = _ack(signed, 512)
        assert ack is not None and ack.result == 0
        assert signed.mav.signing.goodsig_count > 0  # the payload signs what it sends
        signed.close()
        unsigned = _peer(port)
        n_in = cam.msgs_in
        for _ in range(5):
            unsigned.mav.command_long_send(1, 100, 512, 0, 259, 0, 0, 0, 0, 0, 0)
        assert _ack(unsigned, 512, timeout_s=1.0) is None
        assert cam.stats.dropped["bad_signature"] >= 5
        assert cam.msgs_in == n_in
        unsigned.close()
    finally:
        cam.close()


def test_signing_key_file_forms(tmp_path: Any) -> None:
    raw = tmp_path / "raw.key"
    raw.write_bytes(bytes(range(32)))
    assert load_signing_key(str(raw)) == bytes(range(32))
    hexf = tmp_path / "hex.key"
    hexf.write_text(bytes(range(32)).hex() + "\n")
    assert load_signing_key(str(hexf)) == bytes(range(32))
    bad = tmp_path / "bad.key"
    bad.write_text("too short")
    with pytest.raises(ConfigError, match="mavlink.signing_key_path"):
        load_signing_key(str(bad))
    with pytest.raises(ConfigError, match="cannot read"):
        load_signing_key(str(tmp_path / "missing.key"))


def test_connection_strings() -> None:
    with pytest.raises(ConfigError, match="mavlink.connection"):
        open_connection("bogus:1.2.3.4", 1, 100)
    with pytest.raises(ConfigError, match="host"):
        open_connection("udpin:0.0.0.0", 1, 100)
    with pytest.raises(ConfigError, match="baud"):
        open_connection("/dev/null,fast", 1, 100)


def _statustexts(peer: Any, seconds: float) -> list[tuple[str, float]]:
    texts = []
    t0 = time.monotonic()
    while time.monotonic() < t0 + seconds:
        m = peer.recv_match(type="STATUSTEXT", blocking=True, timeout=0.1)
        if m is not None:
            texts.append((m.text, time.monotonic() - t0))
    return texts


def test_statustext_burst_beyond_the_bucket_is_paced_in_order_not_dropped() -> None:
    # GIVEN a bucket of 2 refilled at 5 Hz, and 5 alerts at once
    with _linked(statustext_rate_hz=5.0, statustext_burst=2) as (cam, peer):
        _raise_alerts(cam, 5)
        got = _statustexts(peer, 1.5)
        # THEN all five arrive, in order, the three beyond the burst ~0.2 s apart
        assert [t for t, _ in got] == [f"intruder {i}" for i in range(5)]
        assert got[4][1] - got[1][1] >= 0.4
        assert not cam.stats.dropped


def test_statustext_waiting_longer_than_max_delay_is_dropped_stale_and_counted() -> None:
    # GIVEN a bucket of 2 that refills once per 100 s, alerts may wait 0.3 s
    with _linked(statustext_rate_hz=0.01, statustext_burst=2,
                 statustext_max_delay_s=0.3) as (cam, peer):
        _raise_alerts(cam, 5)
        # THEN two are sent and the other three are dropped as stale, each counted
        assert wait_for(lambda: cam.stats.dropped["statustext_stale"] == 3, 3.0)
        assert [t for t, _ in _statustexts(peer, 0.5)] == ["intruder 0", "intruder 1"]


def test_alert_queue_full_is_counted() -> None:
    cam, _port = _camera(system_id=1, alert_queue_max=2)  # not started: nothing drains
    results = [cam.alert(Alert(i, 0, AlertKind.INTRUDER_LOST, Severity.WARNING, "x"))
               for i in range(5)]
    assert results == [True, True, False, False, False]
    assert cam.stats.dropped["alert_queue_full"] == 3
    cam.close()


def test_on_message_hook_sees_both_directions_and_geo_status() -> None:
    from payload.track import GeoFix

    cam, port = _camera(system_id=1, stream_at_start=True, geo_status_interval_s=0.05)
    seen: list[tuple[str, dict[str, Any]]] = []
    cam.on_message = lambda d, m: seen.append((d, m))
    geo = GeoFix(37.41095, -6.00155, 0.0, 2.5, 1.0, 0.0)
    cam.update([track(1, 100.0, 100.0, geo=geo)], 0)
    peer = _peer(port)
    cam.start()
    try:
        peer.mav.heartbeat_send(6, 8, 0, 0, 4)
        m = peer.recv_match(type="CAMERA_TRACKING_GEO_STATUS", blocking=True, timeout=3)
        assert m is not None
        assert (m.lat, m.lon) == (374109500, -60015500)
        assert m.h_acc == pytest.approx(2.5) and m.vel_e == pytest.approx(1.0)
        assert m.hdg == pytest.approx(math.pi / 2)
    finally:
        cam.close()
        peer.close()
    kinds = {(d, m["mavpackettype"]) for d, m in seen}
    assert ("in", "HEARTBEAT") in kinds and ("out", "CAMERA_TRACKING_GEO_STATUS") in kinds


def test_geo_status_altitude_is_amsl_as_common_xml_defines_it() -> None:
    from payload.track import GeoFix

    # GIVEN a target fixed on the ground (0 m above home) and an autopilot whose home is
    # 100 m above mean sea level (GLOBAL_POSITION_INT alt 120 m, relative_alt 20 m)
    geo = GeoFix(37.41095, -6.00155, 0.0, 2.5, 0.0, 3.0)
    cam, port = _camera(system_id=1, stream_at_start=True, geo_status_interval_s=0.05)
    cam.update([track(5, 100.0, 100.0, geo=geo)], 0)
    peer = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=1,
                                      source_component=1)  # the vehicle's autopilot
    cam.start()
    try:
        alt = None
        t_end = time.monotonic() + 5.0
        while time.monotonic() < t_end:
            peer.mav.heartbeat_send(2, 3, 0, 0, 4)
            peer.mav.global_position_int_send(1000, 374109000, -60016000, 120_000, 20_000,
                                              0, 0, 0, 0)
            peer.mav.attitude_send(1000, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
            m = peer.recv_match(type="CAMERA_TRACKING_GEO_STATUS", blocking=True, timeout=0.1)
            if m is not None and cam.latest_telemetry() is not None:
                alt = m.alt
                if abs(alt - 100.0) < 0.01:
                    break
    finally:
        cam.close()
        peer.close()
    # THEN its altitude is sent AMSL: 100 m (before: 0, the height above home)
    assert alt == pytest.approx(100.0, abs=0.01)


def test_adsb_off_by_default_and_on_when_enabled() -> None:
    from payload.track import GeoFix

    geo = GeoFix(37.41095, -6.00155, 0.0, 2.5, 0.0, 3.0)
    for enabled in (False, True):
        cam, port = _camera(system_id=1, adsb_enabled=enabled, adsb_period_s=0.1)
        cam.update([track(5, 100.0, 100.0, geo=geo)], 0)
        peer = _peer(port)
        cam.start()
        try:
            peer.mav.heartbeat_send(6, 8, 0, 0, 4)
            m = peer.recv_match(type="ADSB_VEHICLE", blocking=True, timeout=1.0)
        finally:
            cam.close()
            peer.close()
        if not enabled:
            assert m is None
        else:
            assert m is not None
            assert m.ICAO_address == 0xFAB005 and m.emitter_type == 14  # UAV
            assert m.flags & 64  # SIMULATED
            assert m.callsign == "EVT00005" and m.hor_velocity == 300 and m.heading == 0


def test_fixed_pose_helper() -> None:
    s = fixed_pose(1.0, 2.0, 3.0, 0.5)
    assert (s.lat_deg, s.lon_deg, s.alt_m, s.yaw_rad) == (1.0, 2.0, 3.0, 0.5)


def test_idle_status_without_tracks() -> None:
    cam, port = _camera(system_id=1, stream_at_start=True, image_status_interval_s=0.05)
    cam.update([track(1, 50.0, 50.0, status=TrackStatus.TENTATIVE)], 0)
    peer = _peer(port)
    cam.start()
    try:
        peer.mav.heartbeat_send(6, 8, 0, 0, 4)
        m = peer.recv_match(type="CAMERA_TRACKING_IMAGE_STATUS", blocking=True, timeout=3)
        assert m is not None and m.tracking_status == 0 and math.isnan(m.point_x)
    finally:
        cam.close()
        peer.close()
    assert cam.stats.dropped == {}


def test_a_track_with_a_nan_fix_is_sent_without_geo_and_the_streams_go_on() -> None:
    from payload.publish.track_records import unpack_part
    from payload.track import GeoFix

    # GIVEN a confirmed track whose fix is NaN (a bad upstream value, e.g. a replayed log)
    bad = GeoFix(math.nan, -6.00155, 0.0, 2.5, 0.0, 0.0)
    # (one update() stands for a live loop: stale_after_s 0 keeps its tracks live)
    cam, port = _camera(system_id=1, stream_at_start=True, image_status_interval_s=0.05,
                        geo_status_interval_s=0.05, adsb_enabled=True, adsb_period_s=0.05,
                        stale_after_s=0.0)
    cam.update([track(3, 100.0, 100.0, geo=bad)], 0)
    peer = _peer(port)
    cam.start()
    try:
        peer.mav.heartbeat_send(6, 8, 0, 0, 4)
        got: dict[str, Any] = {}
        t_end = time.monotonic() + 3.0
        while time.monotonic() < t_end and len(got) < 3:
            m = peer.recv_match(type=["CAMERA_TRACKING_GEO_STATUS", "TUNNEL",
                                      "CAMERA_TRACKING_IMAGE_STATUS"], blocking=True,
                                timeout=0.2)
            if m is not None:
                got[m.get_type()] = m
        adsb = peer.recv_match(type="ADSB_VEHICLE", blocking=True, timeout=0.3)
    finally:
        cam.close()
        peer.close()
    # THEN image status, an idle geo status and the track list (its record without a fix)
    # all keep coming, no ADSB_VEHICLE is made of the NaN, and nothing failed
    assert set(got) == {"CAMERA_TRACKING_GEO_STATUS", "TUNNEL", "CAMERA_TRACKING_IMAGE_STATUS"}
    assert got["CAMERA_TRACKING_GEO_STATUS"].tracking_status == 0
    assert got["CAMERA_TRACKING_IMAGE_STATUS"].tracking_status != 0
    part = unpack_part(bytes(got["TUNNEL"].payload), got["TUNNEL"].payload_length)
    assert [(r.track_id, r.lat_deg) for r in part.records] == [(3, None)]
    assert adsb is None
    assert cam.stats.dropped == {}


def test_one_failing_stream_does_not_stop_the_track_list(monkeypatch: pytest.MonkeyPatch
                                                          ) -> None:
    import payload.publish.mavlink.component as component

    # GIVEN a geo-status encoder that fails on every call (a bug on some track)
    def broken(*_a: Any, **_k: Any) -> Any:
        raise RuntimeError("encoder bug")

    monkeypatch.setattr(component.enc, "tracking_geo_status", broken)
    # (one update() stands for a live loop: stale_after_s 0 keeps its tracks live)
    cam, port = _camera(system_id=1, stream_at_start=True, geo_status_interval_s=0.05,
                        stale_after_s=0.0)
    cam.update([track(4, 100.0, 100.0)], 0)
    peer = _peer(port)
    cam.start()
    try:
        peer.mav.heartbeat_send(6, 8, 0, 0, 4)
        lists = 0
        t_end = time.monotonic() + 3.0
        while time.monotonic() < t_end and lists < 2:
            if peer.recv_match(type="TUNNEL", blocking=True, timeout=0.2) is not None:
                lists += 1
    finally:
        cam.close()
        peer.close()
    # THEN the track list still comes (the stream after the failing one), and the failure
    # is counted under its stream's name
    assert lists == 2
    assert cam.stats.dropped.get("internal_error_geo_status", 0) >= 1


def test_a_serial_device_that_vanishes_is_retried_gently_and_reopened() -> None:
    # GIVEN the camera on a serial device (a pty behind a stable path, as udev gives one)
    d = tempfile.mkdtemp()
    link = os.path.join(d, "ttyFC")
    m1, s1 = pty.openpty()
    os.symlink(os.ttyname(s1), link)
    cam = MavlinkCamera(MavlinkConfig(enabled=True, connection=f"{link},57600", system_id=1),
                        SENSOR)
    cam.start()
    m2 = s2 = -1
    try:
        time.sleep(0.3)
        # WHEN the device goes away (the adapter shaken loose) for 1.5 s
        os.close(m1)
        os.close(s1)
        time.sleep(1.5)
        # THEN the thread pauses between attempts instead of failing reads in a loop
        # (before: ~120 k recv errors per second, a whole core), and counts what it could not send
        assert 0 < cam.stats.dropped["recv_error"] < 100
        # WHEN it comes back at the same path
        m2, s2 = pty.openpty()
        os.unlink(link)
        os.symlink(os.ttyname(s2), link)
        # THEN the link is re-opened and heartbeats arrive on the new device
        parser = mav.MAVLink(None)
        parser.robust_parsing = True
        beats = []
        t_end = time.monotonic() + 6.0
        os.set_blocking(m2, False)
        while not beats and time.monotonic() < t_end:
            try:
                data = os.read(m2, 4096)
            except BlockingIOError:
                time.sleep(0.05)
                continue
            for msg in parser.parse_buffer(data) or []:
                if msg.get_type() == "HEARTBEAT" and msg.get_srcComponent() == 100:
                    beats.append(msg)
        assert beats
        assert cam.snapshot()["gauges"]["link_reopens"] >= 1
    finally:
        cam.close()
        for fd in (m2, s2):
            if fd >= 0:
                os.close(fd)


def test_a_command_with_a_nan_message_id_is_denied_not_ignored() -> None:
    # GIVEN a linked camera and a GCS that sends id parameters as NaN / infinity (floats on
    # the wire; a buggy GCS script, a fuzzer)
    nan, inf = float("nan"), float("inf")
    with _linked() as (cam, peer):
        for command, p1 in ((mav.MAV_CMD_REQUEST_MESSAGE, nan),
                            (mav.MAV_CMD_SET_MESSAGE_INTERVAL, inf),
                            (mav.MAV_CMD_GET_MESSAGE_INTERVAL, nan)):
            peer.mav.command_long_send(1, 100, command, 0, p1, 100_000, 0, 0, 0, 0, 0)
            # THEN each gets a COMMAND_ACK DENIED (before: no answer, an internal error)
            ack = _ack(peer, command)
            assert ack is not None and ack.result == mav.MAV_RESULT_DENIED, command
        snap = cam.snapshot()
        assert snap["dropped"]["command_invalid"] == 3
        assert "internal_error" not in snap["dropped"]


def test_a_message_whose_handling_fails_is_counted_and_the_next_one_served(
        monkeypatch: pytest.MonkeyPatch) -> None:
    from payload.publish.mavlink import _commands

    # GIVEN a handler with a bug (injected: CAMERA_INFORMATION requests raise)
    def broken(self: Any, msg: Any) -> Any:
        raise RuntimeError("injected bug")

    monkeypatch.setitem(_commands.COMMANDS, mav.MAV_CMD_REQUEST_CAMERA_INFORMATION, broken)
    with _linked() as (cam, peer):
        # WHEN a burst holds the failing command and, right behind it, a good one
        peer.mav.command_long_send(1, 100, mav.MAV_CMD_REQUEST_CAMERA_INFORMATION, 0, 1, 0, 0, 0,
                                   0, 0, 0)
        peer.mav.command_long_send(1, 100, mav.MAV_CMD_SET_MESSAGE_INTERVAL, 0, 275, 100_000,
                                   0, 0, 0, 0, 0)
        # THEN the good one is still answered, and the failure is counted against the
        # message (before: as the thread's internal_error, skipping that turn's sends)
        ack = _ack(peer, mav.MAV_CMD_SET_MESSAGE_INTERVAL)
        assert ack is not None and ack.result == mav.MAV_RESULT_ACCEPTED
        assert wait_for(lambda: cam.snapshot()["dropped"].get("message_error", 0) == 1)


def test_a_mavsdk_style_url_opens_a_real_link() -> None:
    port = free_udp_port()
    cam = MavlinkCamera(MavlinkConfig(enabled=True, connection=f"udpin://127.0.0.1:{port}",
                                      system_id=1), SENSOR)
    peer = _peer(port)
    cam.start()
    try:
        peer.mav.heartbeat_send(6, 8, 0, 0, 4)
        assert wait_for(lambda: cam.msgs_in > 0)
        hb = peer.recv_match(type="HEARTBEAT", blocking=True, timeout=3)
        assert hb is not None and hb.get_srcComponent() == 100
    finally:
        cam.close()
        peer.close()


def test_the_autopilots_gps_time_gives_the_host_clock_offset() -> None:
    # GIVEN an autopilot whose GPS time is 3 h ahead of this host's clock, and a ground
    # station (system 255) that sends its own SYSTEM_TIME, as QGroundControl does
    cam, port = _camera(system_id=0)
    ap = AutopilotStandIn(f"udpout:127.0.0.1:{port}", [fixed_pose(37.41, -6.0, 20.0)],
                          system_id=1, gps_clock_offset_s=10_800.0)
    gcs = _peer(port)
    cam.start()
    ap.start()
    try:
        gcs.mav.system_time_send(int((time.time() - 5_000.0) * 1e6), 0)
        assert wait_for(lambda: cam.clock_offset_s is not None, 5.0)
        # THEN the offset is the autopilot's (link and scheduling delay: well under 1 s)
        assert cam.clock_offset_s == pytest.approx(10_800.0, abs=1.0)
        gcs.mav.system_time_send(int((time.time() - 5_000.0) * 1e6), 0)
        time.sleep(0.2)
        assert cam.clock_offset_s == pytest.approx(10_800.0, abs=1.0)
        snap = cam.snapshot()["gauges"]
        assert snap["system_time_samples"] >= 1
        assert snap["clock_offset_s"] == pytest.approx(10_800.0, abs=1.0)
    finally:
        ap.close()
        cam.close()
        gcs.close()
    assert ap.sent["SYSTEM_TIME"] >= 1


def test_an_autopilot_without_gps_time_leaves_the_offset_unknown() -> None:
    cam, port = _camera(system_id=0)
    ap = AutopilotStandIn(f"udpout:127.0.0.1:{port}", [fixed_pose(37.41, -6.0, 20.0)],
                          system_id=1, gps_clock_offset_s=None)  # time_unix_usec = 0
    cam.start()
    ap.start()
    try:
        assert wait_for(lambda: ap.sent["SYSTEM_TIME"] >= 2 and cam.system_id == 1, 5.0)
        time.sleep(0.2)
        assert cam.clock_offset_s is None
        assert "clock_offset_s" not in cam.snapshot()["gauges"]
    finally:
        ap.close()
        cam.close()


def test_the_track_list_counts_the_alerts_the_camera_finished() -> None:
    from gcs_plugin.decode import TrackListAssembler

    with _linked(track_list_period_s=0.2) as (cam, peer):
        _raise_alerts(cam, 3)
        asm = TrackListAssembler()
        t_end = time.monotonic() + 5.0
        done = -1
        while time.monotonic() < t_end and done != 3:
            m = peer.recv_match(type="TUNNEL", blocking=True, timeout=0.2)
            if m is not None:
                tl = asm.feed(m.get_srcSystem(), m.get_srcComponent(), m.payload_type,
                              bytes(m.payload), m.payload_length, 0.0)
                done = done if tl is None else tl.alerts_done
            peer.mav.heartbeat_send(6, 8, 0, 0, 4)  # keep the udpin side's reply address
        assert done == 3 and cam.alerts_done == 3


def test_a_requested_onboard_status_carries_the_health_flags_and_huge_intervals_are_denied(
) -> None:
    with _linked() as (cam, peer):
        cam.set_health({"disk_full": True})
        # a GCS asking for ONBOARD_COMPUTER_STATUS on connect (MAV_CMD_REQUEST_MESSAGE 390)
        peer.mav.command_long_send(1, 100, mav.MAV_CMD_REQUEST_MESSAGE, 0, 390, 0, 0, 0, 0, 0,
                                   0)
        ack = _ack(peer, mav.MAV_CMD_REQUEST_MESSAGE)
        assert ack is not None and ack.result == mav.MAV_RESULT_ACCEPTED
        status = peer.recv_match(type="ONBOARD_COMPUTER_STATUS", blocking=True, timeout=2.0)
        assert status is not None
        assert status.status_flags & mav.COMPUTER_STATUS_FLAGS_DISK_FULL  # before: 0
        # an interval MESSAGE_INTERVAL cannot carry (int32 µs) is refused, not accepted and
        # then unanswerable by GET_MESSAGE_INTERVAL
        peer.mav.command_long_send(1, 100, mav.MAV_CMD_SET_MESSAGE_INTERVAL, 0, 275, 3e9, 0,
                                   0, 0, 0, 0)
        ack = _ack(peer, mav.MAV_CMD_SET_MESSAGE_INTERVAL)
        assert ack is not None and ack.result == mav.MAV_RESULT_DENIED
        peer.mav.command_long_send(1, 100, mav.MAV_CMD_GET_MESSAGE_INTERVAL, 0, 275, 0, 0, 0,
                                   0, 0, 0)
        assert _ack(peer, mav.MAV_CMD_GET_MESSAGE_INTERVAL).result == mav.MAV_RESULT_ACCEPTED
        got = peer.recv_match(type="MESSAGE_INTERVAL", blocking=True, timeout=2.0)
        assert got is not None and got.message_id == 275


def test_link_telemetry_is_stamped_on_stream_time_without_the_processing_delay(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """A live run: 20 ms packages handed to update() 1-30 ms after their end (processing),
    position and attitude at 50 Hz. The stamps are early by about the shortest delay (1 ms),
    not the typical one, and never go back (before: 12.5 ms early on the median and some went
    back, which the geolocation's history then dropped)."""
    import random

    from payload.geolocation.telemetry import TelemetryHistory

    clock = [1000.0]
    monkeypatch.setattr(time, "monotonic", lambda: clock[0])
    cam = MavlinkCamera(MavlinkConfig(enabled=True, connection="udpin:127.0.0.1:1",
                                      system_id=1), SENSOR)

    def heard(msg: Any) -> Any:
        msg._header = mav.MAVLink_header(msg.id, srcSystem=1, srcComponent=1)
        return msg

    cam._on_msg(heard(mav.MAVLink_heartbeat_message(
        mav.MAV_TYPE_QUADROTOR, mav.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 4, 4, 3)))
    rng = random.Random(1)
    todo: list[tuple[float, str, float]] = []
    for k in range(1, 501):  # stream time = wall time: package k ends at k * 20 ms
        t_end = 1000.0 + k * 0.020
        todo.append((t_end + rng.uniform(0.001, 0.030), "update", t_end))
    for j in range(500):
        todo.append((1000.005 + j * 0.020, "pos", 0.0))
        todo.append((1000.006 + j * 0.020, "att", 0.0))
    todo.sort()
    errors, stamped = [], []
    # (wall, stamped on stream time) of the messages whose samples have not come yet: a
    # position's sample is made, at its own time, when the next ATTITUDE comes
    waiting: list[tuple[float, bool]] = []
    made = 0
    for wall, kind, t_end in todo:
        clock[0] = wall
        if kind == "update":
            cam.update([], round(t_end * 1e6))
            continue
        waiting.append((wall, cam.stream_anchored))
        cam._on_msg(heard(
            mav.MAVLink_global_position_int_message(0, 374100000, -60000000, 20000, 20000, 0,
                                                    0, 0, 0) if kind == "pos" else
            mav.MAVLink_attitude_message(0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)))
        n = cam.snapshot()["gauges"]["telemetry_samples"]
        if n > made:
            new = cam.telemetry_history()[made - n:]
            # each message made its sample but the first position (no attitude before it)
            assert len(new) == len(waiting) - (made == 0)
            for s, (w, anchored) in zip(new, waiting[-len(new):], strict=True):
                if anchored:
                    stamped.append(s)
                    errors.append(s.t_us / 1e6 - w)
            made = n
            waiting.clear()
    errors.sort()
    assert abs(errors[len(errors) // 2]) < 0.003, errors[len(errors) // 2]
    assert errors[0] > -0.006 and errors[-1] < 0.003, (errors[0], errors[-1])
    assert all(b.t_us > a.t_us for a, b in itertools.pairwise(stamped))
    hist = TelemetryHistory()
    hist.extend(stamped)
    assert hist.out_of_order == 0
