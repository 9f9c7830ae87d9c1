"""A TCP client MAVLink link that reconnects without holding the MAVLink thread (a private
helper of the component).

pymavlink's ``tcp:`` link reconnects inside ``recv``/``write``: ``do_connect`` tries 6 times
with a 1 s sleep between, printing "Connection refused sleeping" to stdout. While a peer
(mavlink-router, a GCS on the companion computer's network) was gone, the component's thread
sat there, up to 6 s per attempt: no receive, no send counted, no alert. :class:`TcpRelink`
replaces the connection's ``reconnect`` with one that only marks the link down; the thread
then tries one bounded connect (``CONNECT_TIMEOUT_S``) at a backing-off pace and hands the
new socket back to pymavlink, while the sends due meanwhile are counted as failed. A peer
not up at start-up (mavlink-router after the payload at boot) likewise leaves the link
down instead of ending the run (:func:`open_tcp`).
"""

from __future__ import annotations

import logging
import socket
import time
from typing import Any

from payload.publish.mavlink._mav import mavutil

_log = logging.getLogger(__name__)
CONNECT_TIMEOUT_S = 0.5  # one attempt's longest hold of the thread (an unreachable host)
START_TIMEOUT_S = 2.0  # the first try, before the thread runs: a slow network's handshake
BACKOFF_S = (0.5, 5.0)  # between attempts, doubling while the peer stays away


def _connect(addr: tuple[str, int], timeout_s: float) -> socket.socket:
    """What pymavlink's ``do_connect`` sets up, in one bounded try (Python sockets are
    close-on-exec already)."""
    sock = socket.create_connection(addr, timeout=timeout_s)
    sock.setblocking(False)
    sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    return sock


class _StartsDown(mavutil.mavtcp):  # type: ignore[misc]
    """pymavlink's TCP client link whose first connect is one bounded try; refused (or no
    answer within ``START_TIMEOUT_S``), the link starts down (a placeholder socket gives
    pymavlink's constructor its fd) and :class:`TcpRelink` connects it once the peer is
    there. pymavlink's own tried 6 times 1 s apart, each blocking without a timeout."""

    started_down: OSError | None = None
    port: Any  # pymavlink's socket, or None while down

    def do_connect(self) -> None:
        try:
            self.port = _connect(self.destination_addr, START_TIMEOUT_S)
        except OSError as exc:
            self.started_down = exc
            self.port = socket.socket(socket.AF_INET, socket.SOCK_STREAM)


def open_tcp(address: str, source_system: int, source_component: int) -> Any:
    """A ``tcp:host:port`` link that starts even when the peer is not up yet (mavlink-router
    starting after the payload at boot): the run records and publishes on zenoh meanwhile,
    and the sends count as failed until the link is there."""
    conn = _StartsDown(address, autoreconnect=True, source_system=source_system,
                       source_component=source_component)
    if conn.started_down is not None:
        conn.port.close()
        conn.port = None
        _log.warning("MAVLink TCP peer %s is not there (%s): starting without it; connecting "
                     "every %.1f-%.0f s", address, conn.started_down, *BACKOFF_S)
    return conn


class TcpRelink:
    """Reconnects ``conn`` (a pymavlink ``mavtcp``) from :meth:`poll`, never blocking long."""

    def __init__(self, conn: Any) -> None:
        self.conn = conn
        self.reconnects = 0
        self.down_since: float | None = time.monotonic() if conn.port is None else None
        self._next_try = 0.0
        self._backoff_s = 0.0
        # pymavlink calls these on EOF, ECONNRESET and EPIPE (the first two print, then
        # call reconnect): all three only mark the link down now
        conn.reconnect = conn.handle_disconnect = conn.handle_eof = self._lost

    @staticmethod
    def applies(conn: Any) -> bool:
        return isinstance(conn, mavutil.mavtcp)

    @property
    def down(self) -> bool:
        return self.conn.port is None

    def _lost(self) -> None:
        port, self.conn.port = self.conn.port, None
        if port is not None:
            try:
                port.close()
            except OSError:
                pass
        if self.down_since is None:
            self.down_since = time.monotonic()
            self._backoff_s = 0.0
            self._next_try = self.down_since + BACKOFF_S[0]
            host, p = self.conn.destination_addr
            _log.warning("MAVLink TCP peer %s:%s went away; reconnecting every %.1f-%.0f s",
                         host, p, *BACKOFF_S)

    def poll(self, now: float) -> bool:
        """True when the link is up (after a reconnect, if one was due and worked)."""
        if not self.down:
            return True
        if now < self._next_try:
            return False
        try:
            sock = _connect(self.conn.destination_addr, CONNECT_TIMEOUT_S)
        except OSError:
            lo, hi = BACKOFF_S
            self._backoff_s = min(max(2 * self._backoff_s, lo), hi)
            self._next_try = time.monotonic() + self._backoff_s
            return False
        self.conn.port = sock
        self.conn.fd = sock.fileno()
        self.reconnects += 1
        down_s = 0.0 if self.down_since is None else time.monotonic() - self.down_since
        self.down_since = None
        _log.warning("MAVLink TCP peer %s:%s back after %.1f s", *self.conn.destination_addr,
                     down_s)
        return True
