"""Binary encoding of one :class:`~payload.events.EventBatch` for the ``/events`` channel.

Layout (little-endian, message encoding ``uas_events_v1``; documented in ``docs/mcap_log.md``)::

    offset size  field
    0      4     magic b"UEVB"
    4      2     version u16 (= 1)
    6      2     flags u16 (0; reserved)
    8      8     t_base_us i64   (first event's t, or t_begin_us when empty)
    16     8     t_begin_us i64  (batch interval, inclusive)
    24     8     t_end_us i64    (batch interval, exclusive)
    32     4     count u32       (n events)
    36     2     width_px u16
    38     2     height_px u16
    40     4n    dt_us u32[n]    (t - t_base_us)
    ..     2n    x u16[n]        (bit pattern of the int16 x)
    ..     2n    y u16[n]
    ..     ceil(n/8)  p bits, numpy ``packbits(bitorder="little")`` (bit i of byte k = event 8k+i)

8.125 bytes per event instead of 16. Columns rather than records because each column is
smooth on its own (dt grows slowly, x/y repeat near each other), which is what lz4/zstd chunk
compression exploits. Encoding is one compiled pass (``_kernels.pack_columns``), decoding
whole-array numpy operations.
"""

from __future__ import annotations

import struct

import numpy as np

from payload.events import EVENT_DTYPE, EventArray, EventBatch, Sensor
from payload.imu import in_interval, split_imu
from payload.recording import _kernels

MAGIC = b"UEVB"
VERSION = 1
HEADER = struct.Struct("<4sHHqqqIHH")
HEADER_SIZE = HEADER.size  # 40
MAX_SPAN_US = 2**32 - 1
"""Largest ``t - t_base_us`` a u32 holds (71 min); longer batches are split by the writer."""


class EventCodecError(ValueError):
    """A ``/events`` message cannot be decoded (wrong magic, version or length)."""


def encoded_size(n_events: int) -> int:
    """Bytes of an encoded batch of ``n_events``."""
    return HEADER_SIZE + 8 * n_events + (n_events + 7) // 8


def encode_batch(batch: EventBatch) -> bytes:
    """Encode ``batch`` (events sorted by t, span <= ``MAX_SPAN_US``) as bytes.

    :raises ValueError: if the events span more than ``MAX_SPAN_US`` µs (use
        :func:`split_for_codec` first) or the sensor is larger than u16.
    """
    return encode_array(batch).tobytes()


def encode_array(batch: EventBatch) -> np.ndarray:
    """:func:`encode_batch` into a fresh uint8 array (no copy to ``bytes``: the recorder
    hands ``memoryview(array)`` to the MCAP writer). Columns are packed by one compiled pass
    (:func:`payload.recording._kernels.pack_columns`)."""
    ev = batch.events
    n = int(ev.shape[0])
    t = ev["t"]
    t_base = int(t[0]) if n else int(batch.t_begin_us)
    if n and int(t[-1]) - t_base > MAX_SPAN_US:
        raise ValueError(f"batch spans {int(t[-1]) - t_base} µs > {MAX_SPAN_US}; split it first")
    out = np.empty(encoded_size(n), np.uint8)
    HEADER.pack_into(out.data, 0, MAGIC, VERSION, 0, t_base, int(batch.t_begin_us),
                     int(batch.t_end_us), n, batch.sensor.width_px, batch.sensor.height_px)
    if n:
        o = HEADER_SIZE  # 40: every column below starts aligned to its item size
        _kernels.pack_columns(t, ev["x"], ev["y"], ev["p"], t_base,
                              out[o:o + 4 * n].view("<u4"),
                              out[o + 4 * n:o + 6 * n].view("<i2"),
                              out[o + 6 * n:o + 8 * n].view("<i2"), out[o + 8 * n:])
    return out


def decode_header(data: bytes | memoryview) -> tuple[int, int, int, int, int, int]:
    """``(t_base_us, t_begin_us, t_end_us, count, width_px, height_px)`` of a message."""
    if len(data) < HEADER_SIZE:
        raise EventCodecError(f"message of {len(data)} bytes is shorter than the {HEADER_SIZE}-byte header")
    magic, version, _flags, t_base, t_begin, t_end, n, w, h = HEADER.unpack_from(data, 0)
    if magic != MAGIC:
        raise EventCodecError(f"bad magic {magic!r}, expected {MAGIC!r}")
    if version != VERSION:
        raise EventCodecError(f"unsupported version {version}, this reader knows {VERSION}")
    if len(data) != encoded_size(n):
        raise EventCodecError(f"message has {len(data)} bytes, header says {n} events = "
                              f"{encoded_size(n)} bytes")
    return t_base, t_begin, t_end, n, w, h


def decode_batch(data: bytes | memoryview, sensor: Sensor | None = None) -> EventBatch:
    """Inverse of :func:`encode_batch`. ``sensor`` is reused when its size matches the header
    (saves one object per message); otherwise a ``Sensor`` is built from the header."""
    t_base, t_begin, t_end, n, w, h = decode_header(data)
    if sensor is None or (sensor.width_px, sensor.height_px) != (w, h):
        sensor = Sensor(w, h)
    out: EventArray = np.empty(n, dtype=EVENT_DTYPE)
    if n:
        buf = memoryview(data)
        o = HEADER_SIZE
        dt = np.frombuffer(buf, "<u4", n, o)
        o += 4 * n
        out["t"] = dt
        out["t"] += t_base
        out["x"] = np.frombuffer(buf, "<u2", n, o).view("<i2")
        o += 2 * n
        out["y"] = np.frombuffer(buf, "<u2", n, o).view("<i2")
        o += 2 * n
        pbits = np.frombuffer(buf, np.uint8, (n + 7) // 8, o)
        out["p"] = np.unpackbits(pbits, count=n, bitorder="little")
    return EventBatch(out, sensor, t_begin, t_end)


def split_for_codec(batch: EventBatch) -> list[EventBatch]:
    """Cut ``batch`` into sub-batches whose events span at most ``MAX_SPAN_US`` each; the
    sub-intervals tile ``[t_begin_us, t_end_us)``. Truth and telemetry stay on the first part,
    IMU samples go to the part that holds their time."""
    ev = batch.events
    n = len(ev)
    if n == 0 or int(ev["t"][-1]) - int(ev["t"][0]) <= MAX_SPAN_US:
        return [batch]
    t = ev["t"]
    parts: list[EventBatch] = []
    i = 0
    t_begin = batch.t_begin_us
    while i < n:
        j = int(np.searchsorted(t, int(t[i]) + MAX_SPAN_US, side="right"))
        t_end = int(t[j]) if j < n else batch.t_end_us
        side = (batch.truth, batch.telemetry) if not parts else ((), ())
        # IMU samples by their time (a batch's samples must lie before its end)
        imu = (split_imu(batch.imu, t_end)[0] if not parts
               else in_interval(batch.imu, t_begin, t_end))
        parts.append(EventBatch(ev[i:j], batch.sensor, t_begin, t_end, *side, imu))
        t_begin = t_end
        i = j
    return parts
