"""A `tcp:` MAVLink link whose peer goes away and comes back: the component counts and tells
the sends that fail meanwhile, reconnects by itself without pymavlink's blocking retries, and
its heartbeats reach the new peer. Real pymavlink `tcpin:` peers on loopback."""

from __future__ import annotations

import time
from typing import Any

import pytest

from payload._net import free_local_port
from payload.config.schema import MavlinkConfig
from payload.events import Sensor
from payload.publish.mavlink import MavlinkCamera
from payload.publish.mavlink._mav import mavutil
from tests.publish.mavlink_helpers import wait_for


def _heartbeats(peer: object, seconds: float) -> int:
    n, t_end = 0, time.monotonic() + seconds
    while time.monotonic() < t_end:
        m = peer.recv_match(type="HEARTBEAT", blocking=True, timeout=0.2)  # type: ignore[attr-defined]
        n += m is not None and m.get_srcComponent() == 100
    return n


def _camera(port: int) -> MavlinkCamera:
    return MavlinkCamera(MavlinkConfig(enabled=True, connection=f"tcp:127.0.0.1:{port}",
                                       system_id=1), Sensor(346, 260, "DAVIS346"))


def _peer_is_back(cam: MavlinkCamera, port: int) -> Any:
    """The peer (re)opens on ``port``: the camera connects by itself and its heartbeats
    arrive. Returns the peer, for the caller to close."""
    gcs = mavutil.mavlink_connection(f"tcpin:127.0.0.1:{port}", source_system=255)
    assert wait_for(lambda: cam.send_failure is None, 8.0)
    assert _heartbeats(gcs, 2.5) >= 2
    assert cam.snapshot()["gauges"]["tcp_reconnects"] == 1
    return gcs


def test_a_tcp_peer_that_restarts_gets_the_camera_back(capfd: pytest.CaptureFixture[str]
                                                       ) -> None:
    port = free_local_port()
    gcs = mavutil.mavlink_connection(f"tcpin:127.0.0.1:{port}", source_system=255)
    cam = _camera(port)
    cam.start()
    try:
        assert _heartbeats(gcs, 2.5) >= 2
        # WHEN the peer goes away for 3 s (mavlink-router restarting)
        gcs.close()
        time.sleep(3.0)
        # THEN the sends due meanwhile are counted as failed, and why is known
        snap = cam.snapshot()
        assert snap["dropped"].get("send_error", 0) >= 2
        assert cam.send_failure is not None and "TCP link down" in cam.send_failure
        # AND the thread was not asleep in pymavlink's retries: it answers a snapshot and
        # keeps counting at once
        n0 = cam.snapshot()["dropped"]["send_error"]
        assert wait_for(lambda: cam.snapshot()["dropped"]["send_error"] > n0, 2.5)
        # WHEN the peer is back on the same port, THEN the camera reconnects by itself
        gcs = _peer_is_back(cam, port)
    finally:
        cam.close()
        gcs.close()
    out = capfd.readouterr().out
    assert "sleeping" not in out and "Attempting reconnect" not in out  # pymavlink's retries


def test_a_camera_started_before_its_tcp_peer_connects_once_the_peer_is_up() -> None:
    # GIVEN the payload booting before mavlink-router: nothing listens on the port yet
    port = free_local_port()
    cam = _camera(port)
    t0 = time.monotonic()
    cam.start()  # before: pymavlink tried 6 times 1 s apart, then the run ended with exit 2
    gcs = None
    try:
        assert time.monotonic() - t0 < 1.0
        # THEN it runs, counting its sends as failed and saying why
        assert wait_for(lambda: cam.send_failure is not None, 3.0)
        assert "TCP link down" in cam.send_failure
        # WHEN the peer comes up, THEN the camera connects and its heartbeats arrive
        gcs = _peer_is_back(cam, port)
    finally:
        cam.close()
        if gcs is not None:
            gcs.close()
