"""pymavlink, always as MAVLink 2, plus connection and signing-key helpers.

pymavlink picks its wire protocol when ``mavutil`` is first imported: without ``MAVLINK20=1``
it speaks MAVLink 1, where messages above id 255 (CAMERA_TRACKING_*_STATUS, 275/276;
ONBOARD_COMPUTER_STATUS, 390) do not exist and STATUSTEXT has no ``id``/``chunk_seq``. This
module sets the variable before the import and re-selects the dialect if someone imported
pymavlink earlier without it. Import ``mavutil``/``mavlink`` from here, never directly.
"""

from __future__ import annotations

import logging
import os
import socket
from pathlib import Path
from typing import Any

os.environ["MAVLINK20"] = "1"

from pymavlink import mavutil

if getattr(mavutil.mavlink, "WIRE_PROTOCOL_VERSION", "1.0") != "2.0":
    mavutil.set_dialect(mavutil.current_dialect)

from payload.errors import ConfigError, PublishError

mavlink: Any = mavutil.mavlink

SIGNING_KEY_BYTES = 32
# A command handler's result when the command's parameters name something this component
# does not have (a message it never sends, another camera): a broadcast (target_component 0)
# is left unanswered for the component that has it (a DENIED from here raced the autopilot's
# ACCEPTED, and a GCS takes the first ACK of the command); one addressed here is DENIED.
NOT_OURS = -1
_log = logging.getLogger(__name__)
_PREFIXES = ("udpin:", "udpout:", "udp:", "tcp:", "tcpin:", "udpbcast:")


_URL_KINDS = {"udp": "udpin", "udpin": "udpin", "udpout": "udpout", "tcp": "tcp",
              "tcpout": "tcp", "tcpin": "tcpin"}


def parse_connection(connection: str, key: str = "mavlink.connection") -> tuple[str, int]:
    """``(pymavlink device string, baud)`` of a user's connection string.

    pymavlink / MAVProxy forms: ``udpin:0.0.0.0:14550``, ``udpout:127.0.0.1:14550``,
    ``tcp:127.0.0.1:5760``, ``tcpin:0.0.0.0:5760``, serial ``/dev/ttyACM0,57600`` (or
    ``/dev/ttyACM0`` at 57600). MAVSDK's URLs are accepted too: ``udp://:14540`` and
    ``udpin://0.0.0.0:14540`` (listen), ``udpout://host:14550``, ``tcp://host:5760`` (connect),
    ``tcpin://0.0.0.0:5760``, ``serial:///dev/ttyACM0:57600``.
    :raises ConfigError: a malformed string, naming ``key``.
    """
    s = connection.strip()
    scheme, sep, rest = s.partition("://")
    if sep:
        if scheme == "serial":
            s = rest if rest.startswith("/") else "/" + rest
            dev, colon, rate = s.rpartition(":")
            s = f"{dev},{rate}" if colon and rate.isdigit() else s
        elif scheme in _URL_KINDS:
            host, _, port = rest.rpartition(":")
            s = f"{_URL_KINDS[scheme]}:{host or '0.0.0.0'}:{port}"
        else:
            raise ConfigError(key, f"unknown connection scheme {scheme!r} in {connection!r}")
    elif s.startswith("serial:"):  # serial:/dev/ttyACM0:57600
        dev, colon, rate = s[len("serial:"):].rpartition(":")
        s = f"{dev},{rate}" if colon and rate.isdigit() else s[len("serial:"):]
    baud = 57600
    if s.startswith(_PREFIXES):
        host_port = s.split(":", 1)[1]
        host, _, port = host_port.rpartition(":")
        if not host or not port.isdigit() or not 0 < int(port) < 65536:
            raise ConfigError(key, f"expected <kind>:<host>:<port>, got {connection!r}")
        return s, baud
    if s.startswith(("/dev/", "COM")) or os.path.exists(s.split(",")[0]):
        device, _, b = s.partition(",")
        if b:
            if not b.isdigit():
                raise ConfigError(key, f"serial baud rate must be an integer, got {b!r}")
            baud = int(b)
        return device, baud
    raise ConfigError(key, f"unknown connection {connection!r}; use udpin:/udpout:/tcp:/"
                           "tcpin:<host>:<port>, a serial device '/dev/ttyX,baud', or a "
                           "MAVSDK URL (udp://:14540, serial:///dev/ttyX:57600)")


def open_connection(connection: str, source_system: int, source_component: int,
                    key: str = "mavlink.connection", *, tcp_dead_after_s: float = 0.0) -> Any:
    """Open a pymavlink connection from a user string (:func:`parse_connection`).

    ``tcp_dead_after_s``: a TCP peer silent this long is declared dead (``_tcp``; 0: the
    OS defaults). Raises :class:`ConfigError` for a malformed string and
    :class:`PublishError` when the port cannot be opened.
    """
    device, baud = parse_connection(connection, key)
    if device.startswith("udpout:"):
        # pymavlink swallows send errors: an unknown host name would look like a quiet link
        host, _, port = device[len("udpout:"):].rpartition(":")
        try:
            socket.getaddrinfo(host, int(port), type=socket.SOCK_DGRAM)
        except OSError as exc:
            _log.warning("MAVLink host %r does not resolve (%s): nothing reaches it until it "
                         "does", host, exc)
    from payload.publish.mavlink._tcp import TcpServer, open_tcp

    if device.startswith("tcp:"):
        return open_tcp(device[len("tcp:"):], source_system, source_component,
                        tcp_dead_after_s)
    try:
        if device.startswith("tcpin:"):
            return TcpServer(device[len("tcpin:"):], tcp_dead_after_s,
                             source_system=source_system, source_component=source_component)
        conn = mavutil.mavlink_connection(device, baud=baud, source_system=source_system,
                                          source_component=source_component,
                                          autoreconnect=True, robust_parsing=True)
    except OSError as exc:
        raise PublishError(f"cannot open MAVLink connection {connection!r}: {exc}") from exc
    return conn


def load_signing_key(path: str, key: str = "mavlink.signing_key_path") -> bytes:
    """Read a 32-byte MAVLink 2 signing key: the raw bytes or 64 hex characters."""
    p = Path(path)
    try:
        data = p.read_bytes()
    except OSError as exc:
        raise ConfigError(key, f"cannot read signing key {path!r}: {exc}") from exc
    if len(data) == SIGNING_KEY_BYTES:
        return data
    text = data.strip()
    if len(text) == 2 * SIGNING_KEY_BYTES:
        try:
            return bytes.fromhex(text.decode("ascii"))
        except (UnicodeDecodeError, ValueError):
            pass
    raise ConfigError(key, f"{path!r} holds {len(data)} bytes; expected 32 raw bytes or "
                           "64 hex characters")
