"""A TCP MAVLink peer that vanishes without closing, for real: run inside a private network
namespace (``unshare -rn``; tests/publish/test_mavlink_tcp_dead.py starts it), where a
blackhole rule drops every packet sent to the peer's address 127.0.0.2: no ACK, no RST, no
FIN, what a telemetry radio cut or a pulled cable does. On plain loopback a peer's kernel
ACKs whatever its application does, so this cannot be shown there. The namespace is the
process's own: the rules never touch the host's network.

Prints one JSON line: ``{"skip": why}`` when the namespace cannot be set up, else the
scenario's timings (seconds from the blackhole on) and the camera's gauges.
"""

from __future__ import annotations

import argparse
import json
import socket
import subprocess
import time
from collections.abc import Callable
from typing import Any

PEER = "127.0.0.2"  # the vanishing side; the camera (or the GCS coming back) is 127.0.0.1
DEAD_S = 1.0  # the tests' bound (--dead-s: another, e.g. the default 10 s, to measure it)


def _ip(*args: str) -> None:
    subprocess.run(["ip", *args], check=True, capture_output=True, timeout=5)


def _setup() -> str | None:
    """Loopback up, and the local table's rule moved behind where the blackhole goes (the
    rule at pref 0 would deliver 127.0.0.2 locally before any other is looked at)."""
    try:
        _ip("link", "set", "lo", "up")
        _ip("rule", "del", "pref", "0")
        _ip("rule", "add", "pref", "10", "lookup", "local")
    except (OSError, subprocess.SubprocessError) as exc:
        return f"cannot set up the namespace's routing: {exc}"
    return None


def _blackhole(on: bool) -> None:
    _ip("rule", "add" if on else "del", "pref", "5", "to", PEER, "blackhole")


def _wait(pred: Callable[[], bool], timeout_s: float) -> float | None:
    """Seconds until ``pred()`` held, or None."""
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout_s:
        if pred():
            return time.monotonic() - t0
        time.sleep(0.01)
    return None


def _heard(sock: socket.socket, timeout_s: float) -> bool:
    """Some bytes from the camera within ``timeout_s`` (its heartbeats)."""
    sock.settimeout(timeout_s)
    try:
        return bool(sock.recv(4096))
    except OSError:
        return False


def _camera(connection: str, dead_s: float, **kw: Any) -> Any:
    from payload.config.schema import MavlinkConfig
    from payload.events import Sensor
    from payload.publish.mavlink import MavlinkCamera

    cfg = MavlinkConfig(enabled=True, connection=connection, tcp_dead_after_s=dead_s, **kw)
    return MavlinkCamera(cfg, Sensor(346, 260, "DAVIS346"))


def _gauge(cam: Any, name: str) -> int:
    return int(cam.snapshot()["gauges"].get(name, 0))


def tcp_client(sending: bool, dead_s: float) -> dict[str, Any]:
    """``tcp:`` camera to a peer on 127.0.0.2 that vanishes, then comes back. ``sending``:
    heartbeats at 10 Hz (retransmissions time out); else the camera is silent (no system
    id yet) and the peer too, and only the keepalive probes can tell."""
    srv = socket.create_server((PEER, 0))
    srv.settimeout(8.0)
    port = srv.getsockname()[1]
    cam = _camera(f"tcp:{PEER}:{port}", dead_s, system_id=1 if sending else 0,
                  heartbeat_hz=10.0)
    cam.start()
    try:
        peer, _ = srv.accept()  # kept open, never read again: the peer vanished
        heard = _heard(peer, 2.0) if sending else None
        if not sending:
            time.sleep(1.2)  # keepalive probes answered meanwhile: a live idle link stays
        alive = _gauge(cam, "tcp_link_dead") == 0
        _blackhole(True)
        took_s = _wait(lambda: _gauge(cam, "tcp_link_dead") >= 1, dead_s + 7.0)
        time.sleep(0.7)  # reconnect attempts while the peer is still away fail
        reconnected_while_away = _gauge(cam, "tcp_reconnects")
        _blackhole(False)
        t1 = time.monotonic()
        try:
            back, _ = srv.accept()
            back_s: float | None = time.monotonic() - t1
            # the accept returns once the handshake is done, the camera counts its reconnect
            # a moment later (after its connect call returns): wait for it, bounded
            _wait(lambda: _gauge(cam, "tcp_reconnects") >= 1, 2.0)
            back.close()
        except OSError:
            back_s = None
        return {"heard": heard, "alive_before": alive, "dead_s": took_s,
                "reconnected_while_away": reconnected_while_away, "back_s": back_s,
                "tcp_link_dead": _gauge(cam, "tcp_link_dead"),
                "tcp_reconnects": _gauge(cam, "tcp_reconnects")}
    finally:
        cam.close()
        srv.close()


def tcp_server(dead_s: float) -> dict[str, Any]:
    """``tcpin:`` camera whose GCS (from 127.0.0.2) vanishes; a GCS connecting anew (from
    127.0.0.1: the laptop back on another route) waits in the listen backlog meanwhile."""
    from payload._net import free_local_port

    port_n = free_local_port()
    cam = _camera(f"tcpin:127.0.0.1:{port_n}", dead_s, system_id=1, heartbeat_hz=10.0)
    cam.start()
    try:
        gcs1 = socket.create_connection(("127.0.0.1", port_n), timeout=2.0,
                                        source_address=(PEER, 0))
        heard = _heard(gcs1, 2.0)
        _blackhole(True)
        gcs2 = socket.create_connection(("127.0.0.1", port_n), timeout=2.0)
        t0 = time.monotonic()
        served = _heard(gcs2, dead_s + 7.0)
        served_s = time.monotonic() - t0 if served else None
        return {"heard": heard, "served_s": served_s,
                "tcp_link_dead": _gauge(cam, "tcp_link_dead"),
                "tcp_accepts": _gauge(cam, "tcp_accepts")}
    finally:
        cam.close()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("scenario", choices=("tcp_sending", "tcp_idle", "tcpin"))
    ap.add_argument("--dead-s", type=float, default=DEAD_S, help="mavlink.tcp_dead_after_s")
    args = ap.parse_args()
    why = _setup()
    if why is not None:
        print(json.dumps({"skip": why}), flush=True)
        return
    if args.scenario == "tcpin":
        out = tcp_server(args.dead_s)
    else:
        out = tcp_client(args.scenario == "tcp_sending", args.dead_s)
    print(json.dumps(out), flush=True)


if __name__ == "__main__":
    main()
