"""A free loopback port, for the benchmarks that start their own links."""

from __future__ import annotations

import socket


def free_local_port(kind: str = "tcp") -> int:
    """A port on 127.0.0.1 that nothing listens on now (``kind``: ``"tcp"`` or ``"udp"``)."""
    sock_type = {"tcp": socket.SOCK_STREAM, "udp": socket.SOCK_DGRAM}[kind]
    with socket.socket(socket.AF_INET, sock_type) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])
