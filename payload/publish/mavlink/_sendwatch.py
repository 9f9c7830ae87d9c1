"""Send errors that pymavlink swallows, made visible (a private helper of the component).

pymavlink's UDP and TCP ``write`` catch every ``socket.error`` and drop it: a route that
went away (``ENETUNREACH`` when the radio's interface goes down), a broadcast address given
as ``udpout:`` (``EACCES``: broadcast needs ``udpbcast:``), a TCP peer that stopped reading
(``EAGAIN``) all looked like messages sent. Its TCP write also ignores how many bytes a
non-blocking ``send`` took: with the buffer nearly full a frame went out in part, and the
peer's parser lost it and the next (measured: 263-byte frames to a peer that stalls).
:class:`SendWatch` sits between the connection and its socket:

- every send error is kept for the caller to collect (:meth:`SendWatch.take_error`) and
  still raised to pymavlink, which goes on as before (a TCP reset still reconnects);
- the part of a TCP frame the socket did not take is sent first at the next send, before
  any new frame; while it cannot be, new frames are refused (``EAGAIN``, reported), so the
  peer only ever sees whole frames, and never waits on the MAVLink thread.
"""

from __future__ import annotations

import errno
import socket
from typing import Any

from payload.publish.mavlink._mav import mavutil


def describe(exc: OSError) -> str:
    """The error with what a user can do about it, for the log and the operator."""
    if exc.errno is None:
        return str(exc)
    text = f"[Errno {exc.errno}] {exc.strerror or exc}"
    if exc.errno == errno.EACCES:
        return f"{text} (a broadcast address needs 'udpbcast:', not 'udpout:')"
    if exc.errno in (errno.ENETUNREACH, errno.EHOSTUNREACH):
        return f"{text} (no route to the ground station: is the radio's interface up?)"
    if exc.errno in (errno.EAGAIN, errno.EWOULDBLOCK):
        return f"{text} (the TCP peer does not read: its buffer is full)"
    return text


class _WatchedSocket:
    """A socket whose sends report their errors to the :class:`SendWatch` (all else passes)."""

    def __init__(self, sock: socket.socket, watch: SendWatch) -> None:
        self._sock = sock
        self._watch = watch
        self._tail = b""  # the part of the last TCP frame not yet taken by the socket

    def __getattr__(self, name: str) -> Any:
        return getattr(self._sock, name)

    def sendto(self, data: bytes, *args: Any) -> int:
        try:
            return self._sock.sendto(data, *args)
        except OSError as exc:
            self._watch.error = exc
            raise

    def send(self, data: bytes, *args: Any) -> int:
        try:
            if self._tail:
                self._tail = self._tail[self._sock.send(self._tail):]
                if self._tail:
                    raise BlockingIOError(errno.EAGAIN, "TCP send buffer full")
            n = self._sock.send(data, *args)
        except OSError as exc:
            self._watch.error = exc
            raise
        if n < len(data):
            self._tail = bytes(data[n:])
            self._watch.partial_sends += 1
        return len(data)


class SendWatch:
    """Watch the sends of a pymavlink UDP/TCP connection (serial links report their own).

    Call :meth:`ensure` before each send (a TCP reconnect makes a new socket) and
    :meth:`take_error` after it.
    """

    def __init__(self, conn: Any) -> None:
        self.conn = conn
        self.error: OSError | None = None
        self.partial_sends = 0  # TCP frames the socket took in part (the rest went later)
        self.ensure()

    def ensure(self) -> None:
        port = getattr(self.conn, "port", None)
        if isinstance(port, socket.socket):
            self.conn.port = _WatchedSocket(port, self)

    def take_error(self) -> OSError | None:
        """The error of the last send, if any. A TCP client link without a socket (its
        peer went away; pymavlink reconnects) counts as one, and so does a ``tcpin:`` link
        whose peer went (``TcpServer.peer_lost``: the operator's GCS is not there to get
        the alerts); one waiting for its first peer does not (nobody to fail towards, as on
        ``udpin:``)."""
        err, self.error = self.error, None
        if err is None and getattr(self.conn, "port", 0) is None:
            if isinstance(self.conn, mavutil.mavtcp):
                err = OSError(errno.ENOTCONN, "TCP link down, reconnecting")
            elif getattr(self.conn, "peer_lost", False):
                err = OSError(errno.ENOTCONN, "TCP peer gone, listening for it again")
        return err
