"""TCP MAVLink links that neither hold the MAVLink thread nor keep a dead peer (a private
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

A peer that vanishes without closing (a telemetry radio cut, a GCS laptop asleep, a cable
pulled) sends no FIN or RST: with Linux defaults its socket looked alive until ~15 retries
of the unacknowledged data failed (``tcp_retries2``, ~15 min), or forever while the link was
idle; the payload kept "sending" alerts into the kernel's buffer and a ``tcpin:`` link never
accepted the GCS when it came back. :func:`set_dead_after` has the kernel give up on such a
peer after ``mavlink.tcp_dead_after_s`` (keepalive probes while idle, ``TCP_USER_TIMEOUT``
on unacknowledged data); the error it then reports runs the lost-link path (reconnect for
``tcp:``, listen again for ``tcpin:``, :class:`TcpServer`), counted ``tcp_link_dead``.
"""

from __future__ import annotations

import errno
import logging
import math
import socket
import time
from typing import Any

from payload.publish.mavlink._mav import mavutil

_log = logging.getLogger(__name__)
CONNECT_TIMEOUT_S = 0.5  # one attempt's longest hold of the thread (an unreachable host)
START_TIMEOUT_S = 2.0  # the first try, before the thread runs: a slow network's handshake
BACKOFF_S = (0.5, 5.0)  # between attempts, doubling while the peer stays away
KEEPALIVE_PROBES_IN_BOUND = 5  # keepalive step = bound / 5: a live peer has 5 chances
# what a TCP socket reports once the kernel gave up on a silent peer: the timeout, or the
# ICMP error it saw while retrying (a router that says the radio's network is gone)
DEAD_ERRNOS = frozenset((errno.ETIMEDOUT, errno.EHOSTUNREACH, errno.ENETUNREACH,
                         errno.EHOSTDOWN))
_CLOSED_ERRNOS = frozenset((errno.ECONNRESET, errno.EPIPE, errno.ECONNABORTED))


def set_dead_after(sock: socket.socket, dead_after_s: float) -> None:
    """Have the kernel declare the peer of ``sock`` dead once it has not answered for about
    ``dead_after_s`` (0: the OS defaults, no keepalive). Sent data unacknowledged that long
    aborts the connection (``TCP_USER_TIMEOUT``, Linux); an idle link is probed (keepalive)
    after ``dead_after_s / 5`` of silence and again at that interval, the probes alone
    ending it within about the same bound where there is no user timeout (with one, Linux
    ends it at the first probe due once the user timeout has passed). Options a platform lacks
    are left out (macOS and Windows spell some differently)."""
    if dead_after_s <= 0:
        return
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_KEEPALIVE, 1)
    step_s = max(1, round(dead_after_s / KEEPALIVE_PROBES_IN_BOUND))  # whole s (the API's)
    probes = max(1, math.ceil((dead_after_s - step_s) / step_s))
    for name, value in (("TCP_KEEPIDLE", step_s), ("TCP_KEEPINTVL", step_s),
                        ("TCP_KEEPCNT", probes),
                        ("TCP_USER_TIMEOUT", max(1, round(dead_after_s * 1000)))):
        opt = getattr(socket, name, None)
        if opt is not None:
            sock.setsockopt(socket.IPPROTO_TCP, opt, value)


def _connect(addr: tuple[str, int], timeout_s: float, dead_after_s: float) -> socket.socket:
    """What pymavlink's ``do_connect`` sets up, in one bounded try (Python sockets are
    close-on-exec already), and the dead-peer bound."""
    sock = socket.create_connection(addr, timeout=timeout_s)
    sock.setblocking(False)
    sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    set_dead_after(sock, dead_after_s)
    return sock


class _StartsDown(mavutil.mavtcp):  # type: ignore[misc]
    """pymavlink's TCP client link whose first connect is one bounded try; refused (or no
    answer within ``START_TIMEOUT_S``), the link starts down (a placeholder socket gives
    pymavlink's constructor its fd) and :class:`TcpRelink` connects it once the peer is
    there. pymavlink's own tried 6 times 1 s apart, each blocking without a timeout.

    A socket error that means the peer went silent (``DEAD_ERRNOS``) calls
    :meth:`handle_dead`: pymavlink raised it from ``recv`` (a receive error, not a loss)
    and swallowed it in ``write``, and only the next write's EPIPE made it reconnect."""

    started_down: OSError | None = None
    port: Any  # pymavlink's socket, or None while down

    def __init__(self, device: str, dead_after_s: float, **kwargs: Any) -> None:
        self.dead_after_s = dead_after_s
        super().__init__(device, **kwargs)

    def do_connect(self) -> None:
        try:
            self.port = _connect(self.destination_addr, START_TIMEOUT_S, self.dead_after_s)
        except OSError as exc:
            self.started_down = exc
            self.port = socket.socket(socket.AF_INET, socket.SOCK_STREAM)

    def handle_dead(self, exc: OSError) -> None:
        self.handle_disconnect()  # TcpRelink puts its own in (counted, logged)

    def recv(self, n: int | None = None) -> Any:
        try:
            return super().recv(n)
        except OSError as exc:
            if exc.errno not in DEAD_ERRNOS:
                raise
            self.handle_dead(exc)
            return b""

    def write(self, buf: bytes) -> None:
        if self.port is None:
            return  # down: the thread reconnects (TcpRelink), the send counts as failed
        try:
            self.port.send(buf)
        except OSError as exc:  # the SendWatch has it for the caller (EAGAIN included)
            if exc.errno in DEAD_ERRNOS:
                self.handle_dead(exc)
            elif exc.errno in _CLOSED_ERRNOS:
                self.handle_disconnect()


def open_tcp(address: str, source_system: int, source_component: int,
             dead_after_s: float = 0.0) -> Any:
    """A ``tcp:host:port`` link that starts even when the peer is not up yet (mavlink-router
    starting after the payload at boot): the run records and publishes on zenoh meanwhile,
    and the sends count as failed until the link is there. ``dead_after_s``:
    :func:`set_dead_after` on every socket it connects."""
    conn = _StartsDown(address, dead_after_s, autoreconnect=True, source_system=source_system,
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
        self.dead = 0  # peers declared dead by the kernel's bound (set_dead_after)
        self.down_since: float | None = time.monotonic() if conn.port is None else None
        self._next_try = 0.0
        self._backoff_s = 0.0
        # pymavlink calls these on EOF, ECONNRESET and EPIPE (the first two print, then
        # call reconnect): all three only mark the link down now
        conn.reconnect = conn.handle_disconnect = conn.handle_eof = self._lost
        conn.handle_dead = self._dead

    @staticmethod
    def applies(conn: Any) -> bool:
        return isinstance(conn, mavutil.mavtcp)

    @property
    def down(self) -> bool:
        return self.conn.port is None

    def gauges(self) -> dict[str, int]:
        return {"tcp_reconnects": self.reconnects, "tcp_link_dead": self.dead}

    def _dead(self, exc: OSError) -> None:
        if self.down_since is not None:
            return
        self.dead += 1
        host, p = self.conn.destination_addr
        _log.warning("MAVLink TCP peer %s:%s declared dead: no answer within %.0f s (%s); "
                     "reconnecting every %.1f-%.0f s", host, p,
                     getattr(self.conn, "dead_after_s", 0.0), exc.strerror or exc, *BACKOFF_S)
        self._lost(told=True)

    def _lost(self, told: bool = False) -> None:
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
            if not told:
                host, p = self.conn.destination_addr
                _log.warning("MAVLink TCP peer %s:%s went away; reconnecting every "
                             "%.1f-%.0f s", host, p, *BACKOFF_S)

    def poll(self, now: float) -> bool:
        """True when the link is up (after a reconnect, if one was due and worked)."""
        if not self.down:
            return True
        if now < self._next_try:
            return False
        try:
            sock = _connect(self.conn.destination_addr, CONNECT_TIMEOUT_S,
                            getattr(self.conn, "dead_after_s", 0.0))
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


class TcpServer(mavutil.mavtcpin):  # type: ignore[misc]
    """pymavlink's ``tcpin:`` link, listening again whenever its peer goes.

    pymavlink's kept a peer that closed (``recv`` returned its EOF as "nothing yet", and
    ``select`` saw the socket readable: the MAVLink thread spun a core until a write got
    EPIPE) and one that vanished (nothing to notice until the kernel's ~15 min retries;
    the GCS coming back waited in the listen backlog meanwhile). Here an EOF, a reset or a
    peer declared dead (:func:`set_dead_after` on each accepted socket, ``tcp_link_dead``)
    closes the socket and the next ``recv`` accepts whoever connects. Once a peer has gone,
    sends count as failed until the next one is there (the ``SendWatch`` asks
    :attr:`peer_lost`); before the first, as on ``udpin:``, there is nobody to fail towards.
    """

    port: Any  # the accepted socket, or None while listening

    def __init__(self, device: str, dead_after_s: float, **kwargs: Any) -> None:
        self.dead_after_s = dead_after_s
        self.accepts = 0
        self.dead = 0  # peers declared dead by the kernel's bound
        self.peer_lost = False
        self._peer: tuple[str, int] | None = None
        self._lost_mono = 0.0
        super().__init__(device, **kwargs)

    def gauges(self) -> dict[str, int]:
        return {"tcp_accepts": self.accepts, "tcp_link_dead": self.dead}

    def _accept(self) -> bool:
        try:
            sock, addr = self.listen.accept()
        except OSError:  # nobody waiting (EAGAIN), or a connection reset before its accept
            return False
        sock.setblocking(False)
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        set_dead_after(sock, self.dead_after_s)
        self.port, self.fd, self._peer = sock, sock.fileno(), addr[:2]
        self.accepts += 1
        if self.peer_lost:
            _log.warning("MAVLink TCP peer %s:%s connected, %.1f s after the last one went",
                         *self._peer, time.monotonic() - self._lost_mono)
        else:
            _log.info("MAVLink TCP peer %s:%s connected", *self._peer)
        self.peer_lost = False
        return True

    def _drop_peer(self, exc: OSError | None) -> None:
        port, self.port = self.port, None
        self.fd = self.listen.fileno()
        try:
            port.close()
        except OSError:
            pass
        self.peer_lost, self._lost_mono = True, time.monotonic()
        host, p = self._peer or ("?", 0)
        peer = f"{host}:{p}"
        if exc is not None and exc.errno in DEAD_ERRNOS:
            self.dead += 1
            _log.warning("MAVLink TCP peer %s declared dead: no answer within %.0f s (%s); "
                         "listening for it again", peer, self.dead_after_s,
                         exc.strerror or exc)
        else:
            _log.warning("MAVLink TCP peer %s %s; listening for it again", peer,
                         "closed the link" if exc is None else f"went away ({exc})")

    def recv(self, n: int | None = None) -> bytes:
        if self.port is None and not self._accept():
            return b""
        if n is None:
            n = self.mav.bytes_needed()
        try:
            data = self.port.recv(n)
        except (BlockingIOError, InterruptedError):
            return b""
        except OSError as exc:
            self._drop_peer(exc)
            return b""
        if not data:
            self._drop_peer(None)
        return data

    def write(self, buf: bytes) -> None:
        if self.port is None:
            return
        try:
            self.port.send(buf)
        except OSError as exc:  # the SendWatch has it for the caller (EAGAIN included)
            if exc.errno in DEAD_ERRNOS or exc.errno in _CLOSED_ERRNOS:
                self._drop_peer(exc)
