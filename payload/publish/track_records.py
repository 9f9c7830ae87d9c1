"""Compact track records for the MAVLink 2 ``TUNNEL`` message (id 385): the current track
list, with position and age, for a ground station that has no zenoh link.

MAVLink has no message for a whole track list (CAMERA_TRACKING_*_STATUS carry one primary
track). ``TUNNEL`` is the standard carrier for vendor payloads: ``payload_type`` values above
32767 are "local experiments" that need no registration, and its 128-byte payload holds an
8-byte header plus five 24-byte records. A list of N tracks takes ``ceil(N / 5)`` messages
(one with zero records for an empty list) that share ``list_seq``; ``part``/``n_parts`` let
the receiver know when the list is complete. docs/mavlink.md gives the reasons for the
choice. Pure stdlib (``struct``): the ground side imports this module without pymavlink.

Layout, little endian::

    header  u8 version | u8 list_seq | u8 part | u8 n_parts | u16 total | u16 alerts_done
    record  u16 track_id | u8 status | u8 flags | u16 cx | u16 cy | u16 w | u16 h
            | u32 age_ms | i32 lat_e7 | i32 lon_e7

``cx, cy, w, h`` are the box centre and size normalised to the sensor (0..65535 for 0..1,
top-left origin, like CAMERA_TRACKING_IMAGE_STATUS); ``age_ms`` is the track's age (ms,
saturating); ``lat_e7``/``lon_e7`` are degE7 and valid only when ``flags`` has
``FLAG_GEO``; ``FLAG_PRIMARY`` marks the track the camera reports as primary.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Sequence
from dataclasses import dataclass

FORMAT_VERSION = 1
PAYLOAD_TYPE_DEFAULT = 0xC350  # 50000: in TUNNEL's unregistered range (> 32767)
TUNNEL_PAYLOAD_BYTES = 128
HEADER = struct.Struct("<BBBBHH")
RECORD = struct.Struct("<HBBHHHHIii")
RECORDS_PER_MESSAGE = (TUNNEL_PAYLOAD_BYTES - HEADER.size) // RECORD.size  # 5
FLAG_GEO = 0x01
FLAG_PRIMARY = 0x02
STATUS_CODES = {"tentative": 0, "confirmed": 1, "coasting": 2, "deleted": 3}
STATUS_NAMES = {v: k for k, v in STATUS_CODES.items()}
_U16 = 65535
_U32 = 0xFFFFFFFF


class TrackRecordError(ValueError):
    """A TUNNEL payload is not a valid track-record part (what is wrong is in the text)."""


@dataclass(frozen=True, slots=True)
class TrackRecord:
    """One track as carried in a TUNNEL part.

    :param track_id: track id modulo 65536.
    :param status: ``tentative`` | ``confirmed`` | ``coasting`` | ``deleted``.
    :param cx: box centre x, normalised 0..1 (of the sensor width).
    :param cy: box centre y, normalised 0..1 (of the sensor height).
    :param w: box width, normalised 0..1.
    :param h: box height, normalised 0..1.
    :param age_ms: track age (ms).
    :param lat_deg: latitude (deg) or None without a fix.
    :param lon_deg: longitude (deg) or None without a fix.
    :param primary: the camera's primary track.
    """

    track_id: int
    status: str
    cx: float
    cy: float
    w: float
    h: float
    age_ms: int
    lat_deg: float | None = None
    lon_deg: float | None = None
    primary: bool = False


@dataclass(frozen=True, slots=True)
class Part:
    """One decoded TUNNEL message of a track list."""

    list_seq: int
    part: int
    n_parts: int
    total: int
    records: tuple[TrackRecord, ...]
    alerts_done: int = 0  # alerts the camera had finished (STATUSTEXT sent or dropped), mod 2^16


def _norm(v: float) -> int:
    if not math.isfinite(v):
        return 0
    return min(max(round(v * _U16), 0), _U16)


def pack_record(r: TrackRecord) -> bytes:
    geo = r.lat_deg is not None and r.lon_deg is not None
    flags = (FLAG_GEO if geo else 0) | (FLAG_PRIMARY if r.primary else 0)
    lat = round(r.lat_deg * 1e7) if geo and r.lat_deg is not None else 0
    lon = round(r.lon_deg * 1e7) if geo and r.lon_deg is not None else 0
    return RECORD.pack(r.track_id & 0xFFFF, STATUS_CODES[r.status], flags, _norm(r.cx),
                       _norm(r.cy), _norm(r.w), _norm(r.h), min(max(r.age_ms, 0), _U32),
                       lat, lon)


def pack_list(records: Sequence[TrackRecord], list_seq: int, alerts_done: int = 0
              ) -> list[bytes]:
    """The TUNNEL payloads (each <= 128 bytes) of one track list; at least one.
    ``alerts_done`` (the header's last u16, 0 before it was used) lets a ground station
    count the alerts that never reached it."""
    n_parts = max(1, math.ceil(len(records) / RECORDS_PER_MESSAGE))
    if n_parts > 255 or len(records) > _U16:
        raise ValueError(f"{len(records)} track records do not fit in 255 TUNNEL parts")
    out = []
    for part in range(n_parts):
        chunk = records[part * RECORDS_PER_MESSAGE:(part + 1) * RECORDS_PER_MESSAGE]
        head = HEADER.pack(FORMAT_VERSION, list_seq & 0xFF, part, n_parts, len(records),
                           alerts_done & 0xFFFF)
        out.append(head + b"".join(pack_record(r) for r in chunk))
    return out


def unpack_part(payload: bytes | bytearray | Sequence[int], length: int) -> Part:
    """Decode one TUNNEL payload of ``length`` valid bytes; :class:`TrackRecordError` if bad."""
    raw = bytes(payload)[:length]
    if length > TUNNEL_PAYLOAD_BYTES:
        # payload_length is a u8: a corrupt or foreign one up to 255 was reported as
        # "shorter than its header", the opposite of what is wrong
        raise TrackRecordError(f"track-record part payload_length {length} exceeds "
                               f"TUNNEL's {TUNNEL_PAYLOAD_BYTES}-byte payload")
    if len(raw) < length:
        raise TrackRecordError(f"track-record part payload_length {length} but only "
                               f"{len(raw)} bytes given")
    if length < HEADER.size:
        raise TrackRecordError(f"track-record part of {length} bytes is shorter than its "
                               f"{HEADER.size}-byte header")
    version, seq, part, n_parts, total, alerts_done = HEADER.unpack_from(raw)
    if version != FORMAT_VERSION:
        raise TrackRecordError(f"track-record format version {version}, expected "
                               f"{FORMAT_VERSION}")
    body = length - HEADER.size
    if body % RECORD.size:
        raise TrackRecordError(f"track-record part body of {body} bytes is not a multiple of "
                               f"{RECORD.size}")
    if not 0 <= part < n_parts:
        raise TrackRecordError(f"track-record part {part} outside 0..{n_parts - 1}")
    recs = []
    for off in range(HEADER.size, length, RECORD.size):
        tid, st, flags, cx, cy, w, h, age, lat, lon = RECORD.unpack_from(raw, off)
        if st not in STATUS_NAMES:
            raise TrackRecordError(f"track {tid}: unknown status code {st} at byte {off + 2}")
        geo = bool(flags & FLAG_GEO)
        recs.append(TrackRecord(tid, STATUS_NAMES[st], cx / _U16, cy / _U16, w / _U16,
                                h / _U16, age, lat * 1e-7 if geo else None,
                                lon * 1e-7 if geo else None, bool(flags & FLAG_PRIMARY)))
    return Part(seq, part, n_parts, total, tuple(recs), alerts_done)
