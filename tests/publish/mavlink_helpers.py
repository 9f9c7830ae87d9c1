"""Shared helpers for the MAVLink tests: free UDP ports, tracks with known geometry, a
started camera linked to a ground-station peer."""

from __future__ import annotations

import contextlib
import socket
import time
from collections.abc import Callable, Iterator
from typing import Any

from payload.track import GeoFix, Track, TrackStatus

EYE = ((1.0, 0.0, 0.0, 0.0), (0.0, 1.0, 0.0, 0.0), (0.0, 0.0, 1.0, 0.0), (0.0, 0.0, 0.0, 1.0))


def free_udp_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return int(port)


def track(track_id: int, cx: float, cy: float, half: float = 10.0, age_us: int = 500_000,
          status: TrackStatus = TrackStatus.CONFIRMED, geo: GeoFix | None = None) -> Track:
    return Track(track_id, 1_000_000, (cx, cy, 0.0, 0.0), EYE,
                 (cx - half, cy - half, cx + half, cy + half), status, 10, age_us, geo=geo)


def wait_for(pred: Callable[[], bool], timeout_s: float = 5.0) -> bool:
    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end:
        if pred():
            return True
        time.sleep(0.01)
    return pred()


class UdpHub:
    """A MAVLink router's fan-out on loopback (what mavlink-router or MAVProxy does on a
    vehicle): every datagram from one client goes to every other client seen so far and to
    the fixed ``endpoints`` (a component listening with ``udpin:``, as a router's configured
    endpoint). Peers connect with ``udpout:127.0.0.1:<port>``. Without the hub a udpin
    camera would answer only the peer it heard last, and it must reach the GCS and the
    autopilot both."""

    def __init__(self, endpoints: tuple[tuple[str, int], ...] = ()) -> None:
        import threading

        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.05)
        self.port = int(self.sock.getsockname()[1])
        self._clients: set[tuple[str, int]] = set(endpoints)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="udp-hub", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                data, addr = self.sock.recvfrom(65536)
            except (TimeoutError, OSError):
                continue
            self._clients.add(addr)
            for c in list(self._clients):
                if c != addr:
                    try:
                        self.sock.sendto(data, c)
                    except OSError:
                        pass

    def close(self) -> None:
        self._stop.set()
        self._thread.join(1.0)
        self.sock.close()


@contextlib.contextmanager
def heard_by_camera(cam: Any, port: int) -> Iterator[Any]:
    """Start ``cam`` (listening ``udpin`` on ``port``) with a GCS peer (255/190) that it has
    heard from, so the udpin side knows where to send; both closed on exit."""
    from payload.publish.mavlink._mav import mavutil

    peer = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=255,
                                      source_component=190)
    cam.start()
    try:
        peer.mav.heartbeat_send(6, 8, 0, 0, 4)
        assert wait_for(lambda: cam.msgs_in > 0)
        yield peer
    finally:
        cam.close()
        peer.close()
