"""A TCP client MAVLink link that reconnects without holding the MAVLink thread (a private
helper of the component).

pymavlink's ``tcp:`` link reconnects inside ``recv``/``write``: ``do_connect`` tries 6 times
with a 1 s sleep between, printing "Connection refused sleeping" to stdout. While a peer
(mavlink-router, a GCS on the companion computer's network) was gone, the component's thread
sat there, up to 6 s per attempt: no receive, no send counted, no alert. :class:`TcpRelink`
replaces the connection's ``reconnect`` with one that only marks the link down; the thread
then tries one bounded connect (``CONNECT_TIMEOUT_S``) at a backing-off pace and hands the
new socket back to pymavlink, while the sends due meanwhile are counted as failed.
"""

from __future__ import annotations

import logging
import socket
import time
from typing import Any

from payload.publish.mavlink._mav import mavutil

_log = logging.getLogger(__name__)
CONNECT_TIMEOUT_S = 0.5  # one attempt's longest hold of the thread (an unreachable host)
BACKOFF_S = (0.5, 5.0)  # between attempts, doubling while the peer stays away


class TcpRelink:
    """Reconnects ``conn`` (a pymavlink ``mavtcp``) from :meth:`poll`, never blocking long."""

    def __init__(self, conn: Any) -> None:
        self.conn = conn
        self.reconnects = 0
        self.down_since: float | None = None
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
            sock = socket.create_connection(self.conn.destination_addr,
                                            timeout=CONNECT_TIMEOUT_S)
        except OSError:
            lo, hi = BACKOFF_S
            self._backoff_s = min(max(2 * self._backoff_s, lo), hi)
            self._next_try = time.monotonic() + self._backoff_s
            return False
        sock.setblocking(False)
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.conn.port = sock
        self.conn.fd = sock.fileno()
        self.reconnects += 1
        down_s = 0.0 if self.down_since is None else time.monotonic() - self.down_since
        self.down_since = None
        _log.warning("MAVLink TCP peer %s:%s back after %.1f s", *self.conn.destination_addr,
                     down_s)
        return True

    def wait_s(self, now: float) -> float | None:
        """Seconds until the next attempt while down (None: up)."""
        return max(self._next_try - now, 0.0) if self.down else None
