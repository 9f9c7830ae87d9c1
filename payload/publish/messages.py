"""The zenoh wire schema: versioned JSON envelopes, one kind per key expression.

Every message is one UTF-8 JSON object (zenoh encoding ``application/json``)::

    {"schema": "uas_payload.<Kind>", "version": N, "vehicle": "uas1",
     "t_us": <stream time µs>, "wall_time_ns": <Unix ns when the payload produced it>,
     "seq": <per-kind counter from 0>, ...kind fields...}

Event frames put the JPEG image in the zenoh *attachment* (raw bytes, no base64: +33 % size
and a decode per frame saved) and describe it in the JSON; ``image.bytes`` lets a receiver
check it got the whole picture. ``docs/zenoh_schema.md`` documents every kind.

A reader accepts a message whose version is not newer than the one it knows, so an old
ground station refuses (loudly) what it might misread. Pure stdlib.
"""

from __future__ import annotations

import json
import math
import reprlib
import sys
import time
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from enum import Enum
from typing import Any, Protocol

from payload import _json
from payload.errors import PublishError

SCHEMA_PREFIX = "uas_payload."


class Kind(str, Enum):
    """Message kinds; the value is the schema name after ``uas_payload.``."""

    TRACKS = "TrackList"
    DETECTIONS = "DetectionList"
    ALERT = "AlertMessage"
    HEALTH = "Health"
    FRAME = "EventFrame"
    STATUS = "Status"
    CONFIG = "ResolvedConfig"


VERSIONS: dict[Kind, int] = {k: 1 for k in Kind}
"""Newest envelope version of each kind this code writes and understands."""

KEY_SUFFIX: dict[Kind, str] = {
    Kind.TRACKS: "tracks", Kind.DETECTIONS: "detections", Kind.ALERT: "alerts",
    Kind.HEALTH: "health", Kind.FRAME: "frames", Kind.STATUS: "status", Kind.CONFIG: "config",
}
ALIVE_SUFFIX = "alive"
ALERT_HISTORY_SUFFIX = "alerts/history"  # queryable: the alert envelopes kept, ?since=<seq>

_ENVELOPE_FIELDS = ("schema", "version", "vehicle", "t_us", "wall_time_ns", "seq")
RUN_ID_FIELD = "run_id"
"""Optional envelope field: a random id drawn when the publisher starts. A ground station
that sees it change knows the payload restarted, however long it was not listening (a seq
that goes back says so only while the new run's counters are below the old ones)."""


class SchemaError(PublishError, ValueError):
    """A received message is not a valid envelope of the expected kind and version."""


class _Jsonable(Protocol):
    def to_json(self) -> dict[str, Any]: ...


def key_expr(prefix: str, vehicle: str, kind: Kind | str) -> str:
    """``<prefix>/<vehicle>/payload/<suffix>``; ``kind`` a :class:`Kind` or a raw suffix."""
    suffix = KEY_SUFFIX[kind] if isinstance(kind, Kind) else kind
    for part, name in ((prefix, "key_prefix"), (vehicle, "vehicle")):
        if not part or any(c in part for c in "/*$?#"):
            raise PublishError(f"zenoh {name} {part!r} must be a non-empty name without / * $ ? #")
    return f"{prefix}/{vehicle}/payload/{suffix}"


@dataclass(frozen=True, slots=True)
class Health:
    """The payload's state as a whole, published at ~1 Hz and fed to the alert rules.

    :param t_us: stream time (µs) of the report.
    :param event_rate_hz: events per second reaching the pipeline (before rate control).
    :param discard_fraction: share of events rate control discards now, in [0, 1].
    :param recorder_state: ``open`` | ``failed`` | ``closed`` | ``off`` (MCAP recorder).
    :param camera_state: ``ok`` | ``lost`` | ``none`` (no live camera: file or simulator).
    :param stages: ``StageStats.snapshot()`` of every stage (and of the publisher).
    :param uptime_s: wall time (s) since the payload started.
    :param extra: anything else worth showing (free-form, JSON-able).
    :param wall_time_s: the host's clock (Unix s) at the report; None when not known.
    :param clock_offset_s: the autopilot's GPS time minus the host's clock (s), from its
        SYSTEM_TIME; None without an autopilot or before its GPS has the time.
    :param mavlink_send_error: why the MAVLink link's sends fail now (e.g. "[Errno 101]
        Network is unreachable ..."); None while they go out, or without a MAVLink link.
    :param vehicle_position: where the vehicle is, from its latest telemetry: ``t_us``,
        ``lat_deg``, ``lon_deg``, ``alt_m``, ``yaw_deg``; None before any telemetry.
    """

    t_us: int
    event_rate_hz: float = 0.0
    discard_fraction: float = 0.0
    recorder_state: str = "off"
    camera_state: str = "none"
    stages: tuple[Mapping[str, Any], ...] = ()
    uptime_s: float = 0.0
    extra: Mapping[str, Any] = field(default_factory=dict)
    wall_time_s: float | None = None
    clock_offset_s: float | None = None
    mavlink_send_error: str | None = None
    vehicle_position: Mapping[str, float] | None = None

    def to_json(self) -> dict[str, Any]:
        return {
            "event_rate_hz": self.event_rate_hz, "discard_fraction": self.discard_fraction,
            "recorder_state": self.recorder_state, "camera_state": self.camera_state,
            "stages": [dict(s) for s in self.stages], "uptime_s": self.uptime_s,
            "extra": dict(self.extra), "wall_time_s": self.wall_time_s,
            "clock_offset_s": self.clock_offset_s,
            "mavlink_send_error": self.mavlink_send_error,
            "vehicle_position": None if self.vehicle_position is None
            else dict(self.vehicle_position),
        }

    @staticmethod
    def from_json(t_us: int, d: Mapping[str, Any]) -> Health:
        """Inverse of :meth:`to_json`; a float field that is null (a NaN the publisher wrote
        as null, docs/zenoh_schema.md) reads as NaN, an optional one as None. A body that is
        not a Health raises :class:`SchemaError` naming the field."""
        for k in ("event_rate_hz", "discard_fraction", "recorder_state", "camera_state"):
            if k not in d:
                raise SchemaError(f"Health: lacks {k!r}")
        stages = d.get("stages", ())
        if not isinstance(stages, list | tuple) or not all(isinstance(s, dict) for s in stages):
            raise SchemaError(f"Health: stages {_short(stages)} is not a list of objects")
        extra = d.get("extra", {})
        if not isinstance(extra, dict):
            raise SchemaError(f"Health: extra {_short(extra)} is not an object")
        err = d.get("mavlink_send_error")
        pos = d.get("vehicle_position")
        return Health(
            t_us=int(t_us), event_rate_hz=_num(d, "event_rate_hz"),
            discard_fraction=_num(d, "discard_fraction"),
            recorder_state=_str(d, "recorder_state"), camera_state=_str(d, "camera_state"),
            stages=tuple(stages), uptime_s=_num(d, "uptime_s", 0.0), extra=dict(extra),
            wall_time_s=_opt_num(d, "wall_time_s"), clock_offset_s=_opt_num(d, "clock_offset_s"),
            mavlink_send_error=None if err is None else _str(d, "mavlink_send_error"),
            vehicle_position=None if not isinstance(pos, dict)
            else {k: _num(pos, k, name=f"vehicle_position.{k}") for k in pos},
        )


_REPR = reprlib.Repr()  # bounded in length and depth: a message may hold anything
_REPR.maxlevel, _REPR.maxstring, _REPR.maxlong, _REPR.maxother = 2, 40, 40, 40


def _short(v: Any) -> str:
    return _REPR.repr(v)


def _num(d: Mapping[str, Any], key: str, default: float = math.nan, *,
         name: str | None = None) -> float:
    """``d[key]`` as a float: absent -> ``default``, null -> NaN (unknown, as sent)."""
    v = d.get(key, default)
    if v is None:
        return math.nan
    if isinstance(v, bool) or not isinstance(v, int | float):
        raise SchemaError(f"Health: {name or key} {_short(v)} is not a number")
    return float(v)


def _opt_num(d: Mapping[str, Any], key: str) -> float | None:
    return None if d.get(key) is None else _num(d, key)


def _str(d: Mapping[str, Any], key: str) -> str:
    v = d[key]
    if not isinstance(v, str):
        raise SchemaError(f"Health: {key} {_short(v)} is not a string")
    return v


@dataclass(frozen=True, slots=True)
class Message:
    """A decoded envelope: header fields plus the kind's own fields in ``body``."""

    kind: Kind
    version: int
    vehicle: str
    t_us: int
    wall_time_ns: int
    seq: int
    body: dict[str, Any]
    run_id: str | None = None  # None: sent by a payload from before run ids


def envelope(kind: Kind, vehicle: str, t_us: int, body: Mapping[str, Any], *, seq: int = 0,
             wall_time_ns: int | None = None, run_id: str | None = None) -> dict[str, Any]:
    """The JSON object of one message (header first, then ``body``); ``run_id`` (the
    publisher's, random per start) is left out when None."""
    out: dict[str, Any] = {
        "schema": SCHEMA_PREFIX + kind.value, "version": VERSIONS[kind], "vehicle": vehicle,
        "t_us": int(t_us),
        "wall_time_ns": time.time_ns() if wall_time_ns is None else int(wall_time_ns),
        "seq": int(seq),
    }
    if run_id is not None:
        out[RUN_ID_FIELD] = run_id
    clash = [k for k in body if k in out]
    if clash:
        raise PublishError(f"{kind.value} body redefines envelope fields {clash}")
    out.update(body)
    return out


def encode(obj: Mapping[str, Any]) -> bytes:
    """Compact UTF-8 JSON; NaN/inf written as null (see :func:`encode_counted`)."""
    return encode_counted(obj)[0]


def encode_counted(obj: Mapping[str, Any]) -> tuple[bytes, int]:
    """Compact UTF-8 JSON and the number of NaN/inf written as null: JSON has neither, a
    ground parser would refuse the token, and refusing the message lost it (every health
    report, while one gauge was NaN). Other unserialisable content raises PublishError."""
    try:
        return _json.dumps(obj)
    except (TypeError, ValueError) as exc:
        raise PublishError(f"{obj.get('schema')}: not valid JSON ({exc})") from None


def tracks_body(tracks: Iterable[_Jsonable]) -> dict[str, Any]:
    items = [t.to_json() for t in tracks]
    return {"count": len(items), "tracks": items}


def detections_body(detections: Iterable[_Jsonable]) -> dict[str, Any]:
    items = [d.to_json() for d in detections]
    return {"count": len(items), "detections": items}


def alert_body(alert: _Jsonable) -> dict[str, Any]:
    return {"alert": alert.to_json()}


def frame_body(t_begin_us: int, t_end_us: int, width_px: int, height_px: int, n_on: int,
               n_off: int, jpeg_bytes: int, track_ids: Iterable[int]) -> dict[str, Any]:
    """Frame metadata; the JPEG itself travels as the zenoh attachment."""
    return {
        "t_begin_us": int(t_begin_us), "t_end_us": int(t_end_us),
        "n_on": int(n_on), "n_off": int(n_off), "track_ids": [int(i) for i in track_ids],
        "image": {"format": "jpeg", "in": "attachment", "width_px": int(width_px),
                  "height_px": int(height_px), "bytes": int(jpeg_bytes)},
    }


class _LongInt:
    """Stands for a JSON integer too long for ``int()`` (Python's ``int_max_str_digits``,
    4300 by default) until :func:`decode` finds which field holds it."""

    __slots__ = ("digits",)

    def __init__(self, digits: int) -> None:
        self.digits = digits


def _where(obj: Any, cls: type) -> tuple[str, Any]:
    """Dotted path and value of the first ``cls`` instance in ``obj`` (iterative: the
    object may be as deep as the JSON parser allowed)."""
    stack: list[tuple[str, Any]] = [("", obj)]
    while stack:
        path, v = stack.pop()
        if isinstance(v, cls):
            return path or "message", v
        if isinstance(v, dict):
            stack.extend((f"{path}.{k}" if path else str(k), c) for k, c in v.items())
        elif isinstance(v, list):
            stack.extend((f"{path}[{i}]", c) for i, c in enumerate(v))
    raise AssertionError("not found")  # pragma: no cover: only called after one was seen


def decode(data: bytes | bytearray | memoryview | str, expect: Kind | None = None) -> Message:
    """Parse and check one message; :class:`SchemaError` says what is wrong."""
    too_long: list[_LongInt] = []

    def parse_int(text: str) -> int | _LongInt:
        try:
            return int(text)
        except ValueError:  # beyond int_max_str_digits: named below, with its field
            too_long.append(_LongInt(len(text.lstrip("-"))))
            return too_long[-1]

    try:
        obj = json.loads(bytes(data) if not isinstance(data, str) else data,
                         parse_int=parse_int)
    except ValueError as exc:  # JSONDecodeError and UnicodeDecodeError are ValueErrors
        raise SchemaError(f"message is not UTF-8 JSON: {exc}") from None
    except RecursionError:
        raise SchemaError("message is JSON nested too deeply to parse") from None
    if too_long:
        path, v = _where(obj, _LongInt)
        raise SchemaError(f"{path}: an integer of {v.digits} digits, more than "
                          f"{sys.get_int_max_str_digits()} (not a value of this schema)")
    return decode_obj(obj, expect)


def _int_field(obj: Mapping[str, Any], key: str, schema: str) -> int:
    v = obj[key]
    # bool is an int subclass, and int() of a float, a string or null took them as integers
    # (or raised TypeError / OverflowError at the receiver)
    if isinstance(v, bool) or not isinstance(v, int):
        raise SchemaError(f"{schema}: {key} {_short(v)} is not an integer")
    return v


def decode_obj(obj: Any, expect: Kind | None = None) -> Message:
    """Check one already-parsed message (see :func:`decode`)."""
    if not isinstance(obj, dict):
        raise SchemaError(f"message is a JSON {type(obj).__name__}, expected an object")
    missing = [f for f in _ENVELOPE_FIELDS if f not in obj]
    if missing:
        raise SchemaError(f"envelope lacks {missing}")
    schema = obj["schema"]
    if not isinstance(schema, str) or not schema.startswith(SCHEMA_PREFIX):
        raise SchemaError(f"schema {_short(schema)} is not a {SCHEMA_PREFIX}* schema")
    try:
        kind = Kind(schema[len(SCHEMA_PREFIX):])
    except ValueError:
        raise SchemaError(f"unknown schema {_short(schema)}") from None
    if expect is not None and kind is not expect:
        raise SchemaError(f"got {schema!r}, expected {SCHEMA_PREFIX + expect.value!r}")
    version = obj["version"]
    if isinstance(version, bool) or not isinstance(version, int) or version < 1:
        raise SchemaError(f"{schema}: version {_short(version)} is not a positive integer")
    if version > VERSIONS[kind]:
        raise SchemaError(f"{schema}: version {version} is newer than {VERSIONS[kind]}, "
                          "which this reader understands")
    vehicle = obj["vehicle"]
    if not isinstance(vehicle, str):
        raise SchemaError(f"{schema}: vehicle {_short(vehicle)} is not a string")
    t_us, wall_ns, seq = (_int_field(obj, k, schema) for k in ("t_us", "wall_time_ns", "seq"))
    run_id = obj.get(RUN_ID_FIELD)
    if run_id is not None and (not isinstance(run_id, str) or not run_id):
        raise SchemaError(f"{schema}: run_id {_short(run_id)} is not a non-empty string")
    body = {k: v for k, v in obj.items() if k not in _ENVELOPE_FIELDS and k != RUN_ID_FIELD}
    return Message(kind, version, vehicle, t_us, wall_ns, seq, body, run_id)
