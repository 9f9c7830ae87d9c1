"""A TCP MAVLink peer that stops answering without closing (a telemetry radio cut, a GCS
laptop asleep, a cable pulled) is declared dead within ``mavlink.tcp_dead_after_s`` and the
lost-link path runs: ``tcp:`` reconnects, ``tcpin:`` accepts the GCS again. Before, the dead
socket looked alive for the ~15 min of Linux's retransmissions (forever on an idle link).

What loopback can show: a peer process that only stops reading still has a kernel that
ACKs, so the kernel never sees it vanish. Hence three kinds of test:

- the options on every socket the camera uses (getsockopt: the client, the one a reconnect
  makes, the accepted one);
- on plain loopback, a peer that stops reading with a tiny receive window (a hung GCS or
  router): the camera's data then waits on a zero window, which ``TCP_USER_TIMEOUT`` ends
  as it ends unacknowledged data (Linux), through the same lost-link path;
- the vanished peer itself, in a private network namespace where a blackhole rule drops
  everything sent to it (``tcp_blackhole_process.py``): a sending link (retransmissions
  time out), an idle one (only the keepalive probes can tell), a ``tcpin:`` GCS. Skipped
  where ``unshare -rn`` (user namespaces) is not allowed.
"""

from __future__ import annotations

import json
import shutil
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest

from payload._net import free_local_port
from payload.alerts import Alert, AlertKind, Severity
from payload.config.schema import MavlinkConfig
from payload.events import Sensor
from payload.publish.mavlink import MavlinkCamera
from payload.publish.mavlink._mav import mavlink as mav
from payload.publish.mavlink._mav import mavutil
from payload.publish.mavlink._tcp import set_dead_after
from tests.publish.mavlink_helpers import wait_for

SENSOR = Sensor(346, 260, "DAVIS346")
REPO = Path(__file__).resolve().parents[2]
_TCP_OPTS = ("TCP_KEEPIDLE", "TCP_KEEPINTVL", "TCP_KEEPCNT", "TCP_USER_TIMEOUT")
# the default bound (10 s): probes after 2 s of silence, every 2 s, 4 of them; 10 s of
# unacknowledged data
TEN_S = {"SO_KEEPALIVE": 1, "TCP_KEEPIDLE": 2, "TCP_KEEPINTVL": 2, "TCP_KEEPCNT": 4,
         "TCP_USER_TIMEOUT": 10_000}
FAST = {"tcp_dead_after_s": 1.0, "stream_at_start": True, "image_status_interval_s": 0.01,
        "heartbeat_hz": 10.0}  # 1 s bound; ~100 messages/s fill a small window at once

pytestmark = pytest.mark.skipif(not all(hasattr(socket, n) for n in _TCP_OPTS),
                                reason="Linux TCP options")


def _options(sock: Any) -> dict[str, int]:
    got = {"SO_KEEPALIVE": sock.getsockopt(socket.SOL_SOCKET, socket.SO_KEEPALIVE)}
    for name in _TCP_OPTS:
        got[name] = sock.getsockopt(socket.IPPROTO_TCP, getattr(socket, name))
    return got


def _camera(connection: str, **kw: Any) -> MavlinkCamera:
    return MavlinkCamera(MavlinkConfig(enabled=True, connection=connection, system_id=1, **kw),
                         SENSOR)


def _listener(rcvbuf: int = 0) -> socket.socket:
    srv = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    if rcvbuf:  # inherited by the accepted socket: its window stays this small
        srv.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, rcvbuf)
    srv.bind(("127.0.0.1", 0))
    srv.listen(2)
    srv.settimeout(5.0)
    return srv


def _heartbeat(sock: socket.socket, timeout_s: float = 3.0) -> bool:
    """A camera HEARTBEAT arrives on ``sock`` within ``timeout_s``."""
    parser = mav.MAVLink(None)
    parser.robust_parsing = True
    sock.settimeout(0.1)
    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end:
        try:
            data = sock.recv(65536)
        except TimeoutError:
            continue
        if not data:
            return False
        for m in parser.parse_buffer(data) or []:
            if m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 100:
                return True
    return False


def _gauges(cam: MavlinkCamera) -> dict[str, Any]:
    return dict(cam.snapshot()["gauges"])


# ---- the options ------------------------------------------------------------------------


def test_the_bound_maps_onto_keepalive_and_user_timeout() -> None:
    with socket.socket() as s:
        set_dead_after(s, 10.0)
        assert _options(s) == TEN_S
    with socket.socket() as s:  # long bounds: probes stay within it, 5 chances
        set_dead_after(s, 600.0)
        assert _options(s) == {"SO_KEEPALIVE": 1, "TCP_KEEPIDLE": 120, "TCP_KEEPINTVL": 120,
                               "TCP_KEEPCNT": 4, "TCP_USER_TIMEOUT": 600_000}
    with socket.socket() as s:  # 0: the OS defaults, nothing set
        before = _options(s)
        set_dead_after(s, 0.0)
        assert _options(s) == before and before["SO_KEEPALIVE"] == 0


def test_the_tcp_client_socket_and_the_one_a_reconnect_makes_have_the_bound() -> None:
    srv = _listener()
    cam = _camera(f"tcp:127.0.0.1:{srv.getsockname()[1]}")  # the default bound, 10 s
    cam.start()
    try:
        peer, _ = srv.accept()
        assert _options(cam._conn.port) == TEN_S
        # WHEN the peer restarts, THEN the socket of the reconnect has it too
        peer.close()
        peer, _ = srv.accept()
        assert wait_for(lambda: _gauges(cam).get("tcp_reconnects") == 1)
        assert _options(cam._conn.port) == TEN_S
        peer.close()
    finally:
        cam.close()
        srv.close()


def test_the_socket_a_tcpin_camera_accepts_has_the_bound() -> None:
    port = free_local_port()
    cam = _camera(f"tcpin:127.0.0.1:{port}", heartbeat_hz=10.0)
    cam.start()
    try:
        with socket.create_connection(("127.0.0.1", port), timeout=2.0) as gcs:
            assert _heartbeat(gcs)  # accepted and served
            assert _options(cam._conn.port) == TEN_S
    finally:
        cam.close()


def test_a_bound_of_zero_leaves_the_os_defaults() -> None:
    srv = _listener()
    cam = _camera(f"tcp:127.0.0.1:{srv.getsockname()[1]}", tcp_dead_after_s=0.0)
    cam.start()
    try:
        peer, _ = srv.accept()
        got = _options(cam._conn.port)
        assert got["SO_KEEPALIVE"] == 0 and got["TCP_USER_TIMEOUT"] == 0
        peer.close()
    finally:
        cam.close()
        srv.close()


# ---- a peer that stops reading, on loopback ---------------------------------------------


def test_a_tcp_peer_that_stops_reading_and_never_closes_is_declared_dead_and_reconnected(
        caplog: pytest.LogCaptureFixture) -> None:
    # GIVEN a peer with a small receive window and a camera streaming at ~100 messages/s
    srv = _listener(rcvbuf=2048)
    cam = _camera(f"tcp:127.0.0.1:{srv.getsockname()[1]}", **FAST)
    cam.start()
    try:
        with caplog.at_level("WARNING", logger="payload.publish.mavlink._tcp"):
            peer, _ = srv.accept()
            assert _heartbeat(peer)
            # WHEN it stops reading, its socket left open (its kernel answers, with a zero
            # window: before, the camera waited on it for good)
            t0 = time.monotonic()
            # THEN the camera gives it up and connects again: the window fills within a few
            # tenths of a second, 1 s of zero window, then the first reconnect try (0.5 s)
            new, _ = srv.accept()
            took_s = time.monotonic() - t0
            assert took_s < 3.5, took_s
            assert _heartbeat(new)
        g = _gauges(cam)
        assert g["tcp_link_dead"] == 1 and g["tcp_reconnects"] == 1
        # AND it is told once (the failing sends meanwhile are the send watch's, once too)
        told = [r for r in caplog.records if "declared dead" in r.getMessage()]
        assert len(told) == 1, [r.getMessage() for r in caplog.records]
        peer.close()
        new.close()
    finally:
        cam.close()
        srv.close()


def test_a_tcpin_gcs_that_stops_reading_is_let_go_and_the_one_connecting_anew_served(
) -> None:
    port = free_local_port()
    cam = _camera(f"tcpin:127.0.0.1:{port}", **FAST)
    cam.start()
    gcs1 = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    gcs1.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 2048)  # before connect: the window
    gcs2 = None
    try:
        gcs1.connect(("127.0.0.1", port))
        assert _heartbeat(gcs1)
        # WHEN that GCS stops reading and another connects (the laptop woke and QGC made a
        # new connection, the old one left half-open)
        t0 = time.monotonic()
        gcs2 = socket.create_connection(("127.0.0.1", port), timeout=2.0)
        # THEN the new one is served within the bound (before: it waited in the listen
        # backlog for as long as the old one looked alive)
        assert _heartbeat(gcs2, timeout_s=5.0)
        assert time.monotonic() - t0 < 3.5
        g = _gauges(cam)
        assert g["tcp_link_dead"] == 1 and g["tcp_accepts"] == 2
    finally:
        cam.close()
        gcs1.close()
        if gcs2 is not None:
            gcs2.close()


def _thread_cpu_s(cam: MavlinkCamera) -> float:
    assert cam._thread is not None
    stat = Path(f"/proc/self/task/{cam._thread.native_id}/stat").read_text()
    fields = stat.rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / 100.0  # utime + stime, clock ticks


@pytest.mark.skipif(not Path("/proc/self/task").is_dir(), reason="Linux /proc")
def test_a_tcpin_gcs_that_closes_is_let_go_at_once_and_alerts_meanwhile_count_as_failed(
) -> None:
    # GIVEN a tcpin camera that sends rarely (a heartbeat every 5 s, no streams)
    port = free_local_port()
    cam = _camera(f"tcpin:127.0.0.1:{port}", heartbeat_hz=0.2, onboard_status_period_s=0.0,
                  track_list_period_s=0.0)
    cam.start()
    try:
        gcs = mavutil.mavlink_connection(f"tcp:127.0.0.1:{port}", source_system=255)
        gcs.mav.heartbeat_send(6, 8, 0, 0, 4)
        assert wait_for(lambda: cam.msgs_in > 0)
        # WHEN the GCS closes its connection
        gcs.close()
        cpu0 = _thread_cpu_s(cam)
        time.sleep(1.0)
        # THEN the thread does not spin on the closed socket (before: ~1 s of CPU per s,
        # select() saw its EOF as data until a send got EPIPE)
        assert _thread_cpu_s(cam) - cpu0 < 0.3
        # AND an alert sent meanwhile is counted as failed, not as gone out
        assert cam.alert(Alert(1, 0, AlertKind.INTRUDER_NEW, Severity.WARNING, "Intruder #1"))
        assert wait_for(lambda: cam.send_failure is not None, 2.0)
        assert "TCP peer gone" in cam.send_failure
        assert cam.snapshot()["dropped"].get("send_error", 0) >= 1
        # AND the next GCS is accepted at once
        gcs = mavutil.mavlink_connection(f"tcp:127.0.0.1:{port}", source_system=255)
        gcs.mav.heartbeat_send(6, 8, 0, 0, 4)
        assert wait_for(lambda: cam.msgs_in > 1, 1.0)
        assert _gauges(cam)["tcp_accepts"] == 2
        gcs.close()
    finally:
        cam.close()


# ---- the vanished peer, in a private network namespace ----------------------------------


def _in_namespace(scenario: str) -> dict[str, Any]:
    """Run ``tcp_blackhole_process.py scenario`` under ``unshare -rn``; skip where the
    namespace cannot be made."""
    if shutil.which("unshare") is None or shutil.which("ip") is None:
        pytest.skip("needs unshare and ip (util-linux, iproute2)")
    try:
        proc = subprocess.run(
            ["unshare", "-rn", sys.executable, str(REPO / "tests/publish/tcp_blackhole_process.py"),
             scenario], capture_output=True, text=True, timeout=30, cwd=REPO,
            env={"PYTHONPATH": str(REPO), "PATH": "/usr/sbin:/usr/bin:/sbin:/bin"})
    except subprocess.TimeoutExpired as exc:
        raise AssertionError(f"{scenario} did not finish: {exc.stderr!r}") from exc
    if proc.returncode != 0 and not proc.stdout.strip():
        if "unshare" in proc.stderr and "Operation not permitted" in proc.stderr:
            pytest.skip(f"no user namespaces here: {proc.stderr.strip()}")
        raise AssertionError(proc.stderr)
    out: dict[str, Any] = json.loads(proc.stdout.strip().splitlines()[-1])
    if "skip" in out:
        pytest.skip(out["skip"])
    return out


def test_a_tcp_peer_that_vanishes_while_the_camera_sends_is_declared_dead_within_the_bound(
) -> None:
    out = _in_namespace("tcp_sending")  # a 1 s bound, heartbeats at 10 Hz
    assert out["heard"] and out["alive_before"]
    # THEN its unacknowledged heartbeats time out: declared dead within the bound (plus
    # the retransmission timer's step), where Linux alone took ~15 min
    assert out["dead_s"] is not None and out["dead_s"] < 2.5, out
    # AND the camera reconnects once the peer is reachable again, not before
    assert out["reconnected_while_away"] == 0
    assert out["back_s"] is not None and out["back_s"] < 3.0, out
    assert out["tcp_link_dead"] == 1 and out["tcp_reconnects"] == 1


def test_an_idle_tcp_link_whose_peer_vanishes_is_declared_dead_by_the_keepalive() -> None:
    # GIVEN a camera that sends nothing (no autopilot heard yet) and a peer that sends
    # nothing: only keepalive probes can tell (before: it looked alive forever)
    out = _in_namespace("tcp_idle")
    assert out["alive_before"]  # answered probes keep a live idle link
    assert out["dead_s"] is not None and out["dead_s"] < 3.0, out
    assert out["back_s"] is not None and out["back_s"] < 3.0, out
    assert out["tcp_link_dead"] == 1


def test_a_tcpin_gcs_that_vanishes_is_declared_dead_and_the_returning_one_served() -> None:
    out = _in_namespace("tcpin")
    assert out["heard"]
    assert out["served_s"] is not None and out["served_s"] < 2.5, out
    assert out["tcp_link_dead"] == 1 and out["tcp_accepts"] == 2
