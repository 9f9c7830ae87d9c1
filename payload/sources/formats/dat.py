"""Prophesee / Chronocam DAT files (``.dat``, TD "Event2d" / CD events).

Layout: ``% key value`` header lines; for ``% Version`` >= 1 two bytes follow (event type,
event size, which must be 8); then 8-byte little-endian records ``uint32 t_us, uint32 data``
with ``x = data & 0x3FFF``, ``y = (data >> 14) & 0x3FFF``, ``p = (data >> 28) & 1``.
Geometry from ``% Width`` / ``% Height`` (or ``% geometry WxH``); old ATIS files (N-CARS,
N-Caltech) have none and come from the 304x240 ATIS.

Decoding is stateless, so it is done with whole-array numpy operations (no kernel needed);
the only state is the 32-bit time-stamp wrap (every 71.6 min), unwrapped across chunks.
"""

from __future__ import annotations

import re
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from payload.errors import CorruptFileError, UnsupportedFormatError
from payload.events import EVENT_DTYPE, MAX_HEIGHT_PX, MAX_WIDTH_PX, EventArray, Sensor
from payload.records import RecordingInfo
from payload.sources.file_base import FileSource, sort_if_needed
from payload.sources.formats._geometry import infer_sensor
from payload.sources.formats.evt import raw_version, read_raw_header
from payload.sources.registry import FileFormat, register_reader

CHUNK_RECORDS = 1 << 20
_MAX_HEADER_BYTES = 1 << 20
_RECORD = np.dtype([("t", "<u4"), ("data", "<u4")])
_TD_TYPES = (0x00, 0x0C)  # Event2d (TD) and EventCD: same 8-byte layout
ATIS_SENSOR = Sensor(304, 240, "ATIS")


def _size(value: str) -> int:
    """A header width/height; -1 when it is not a number (damage, refused with the file)."""
    return int(value) if value.strip().isdigit() else -1


def _sniff(head: bytes, path: Path) -> bool:
    if not head.startswith(b"%"):
        return False
    fields, _ = read_raw_header(head)
    if raw_version(fields) is not None:
        return False  # an EVT .raw file
    text = head[:4096].lower()
    return b"event2d" in text or b"eventcd" in text or (
        "version" in fields and path.suffix.lower() == ".dat")


def decode_dat_records(rec: np.ndarray, wrap_base_us: int, last_t: int) -> tuple[EventArray, int, int]:
    """Records -> events; returns (events, new wrap base, last raw time stamp)."""
    t = rec["t"].astype(np.int64)
    if len(t):
        prev = np.empty_like(t)
        prev[0] = last_t if last_t >= 0 else t[0]
        prev[1:] = t[:-1]
        wraps = np.cumsum(prev - t > (1 << 31)) * (1 << 32)
        t += wrap_base_us + wraps
        wrap_base_us += int(wraps[-1])
        last_t = int(rec["t"][-1])
    d = rec["data"]
    out = np.empty(len(rec), dtype=EVENT_DTYPE)
    out["t"] = t
    out["x"] = d & 0x3FFF
    out["y"] = (d >> 14) & 0x3FFF
    out["p"] = (d >> 28) & 1
    return out, wrap_base_us, last_t


class DatFileSource(FileSource):
    """A Prophesee DAT file. ``width_px``/``height_px`` override the geometry."""

    format_name = "dat"

    def __init__(self, path: str | Path, *, width_px: int | None = None,
                 height_px: int | None = None) -> None:
        super().__init__(path)
        with self.path.open("rb") as fh:
            head = fh.read(_MAX_HEADER_BYTES)
        fields, offset = read_raw_header(head)
        if offset == 0:
            raise UnsupportedFormatError(str(self.path), ["dat (Prophesee DAT with '%' header)"])
        version = int(re.sub(r"\D", "", fields.get("version", "0")) or 0)
        ev_type, ev_size = 0, 8
        if version >= 1:
            if len(head) < offset + 2:
                raise CorruptFileError(str(self.path), offset, "file ends before event type/size")
            ev_type, ev_size = head[offset], head[offset + 1]
            offset += 2
            if ev_type not in _TD_TYPES or ev_size != 8:
                raise CorruptFileError(
                    str(self.path), offset - 2,
                    f"event type 0x{ev_type:02X} / size {ev_size}: only 8-byte TD/CD events "
                    "are supported")
        self._data_offset = offset
        w, h, how = self._geometry(fields)
        w, h = width_px or w, height_px or h
        try:
            self._sensor = Sensor(w, h, ATIS_SENSOR.name if how == "default ATIS" else "Prophesee")
        except ValueError as exc:  # a damaged header size, named with the file
            said = {k: fields[k][:40] for k in ("geometry", "width", "height") if k in fields}
            raise CorruptFileError(str(self.path), 0, f"header geometry {w}x{h} (from {how}: "
                                   f"{said}) is not a sensor size: {exc}") from None
        self._info = RecordingInfo(
            source_kind="file", sensor_name=self._sensor.name, width_px=w, height_px=h,
            extra={"format": "dat", "dat_version": version, "event_type": ev_type,
                   "geometry_from": how, "data_offset": offset},
        )
        self._load_sidecar()

    def _geometry(self, fields: dict[str, str]) -> tuple[int, int, str]:
        if m := re.match(r"\s*(\d+)\s*x\s*(\d+)", fields.get("geometry", "")):
            return int(m[1]), int(m[2]), "geometry"
        if "width" in fields and "height" in fields:
            return _size(fields["width"]), _size(fields["height"]), "width/height"
        # No geometry: the ATIS unless events reach beyond it (then the smallest known fit).
        # Read a chunk at a time: a whole multi-GB recording was loaded for two maxima.
        mx = my = 0
        with self.path.open("rb") as fh:
            fh.seek(self._data_offset)
            while raw := fh.read(CHUNK_RECORDS * 8):
                data = np.frombuffer(raw, dtype=_RECORD, count=len(raw) // 8)["data"]
                x, y = data & 0x3FFF, (data >> 14) & 0x3FFF
                # A coordinate no sensor has is damage, reported at its offset when read:
                # infer from the records before it (a 16383 made Sensor() refuse the file,
                # unnamed, unread).
                impossible = np.flatnonzero((x >= MAX_WIDTH_PX) | (y >= MAX_HEIGHT_PX))
                n_ok = int(impossible[0]) if len(impossible) else len(x)
                if n_ok:
                    mx, my = max(mx, int(x[:n_ok].max())), max(my, int(y[:n_ok].max()))
                if n_ok < len(x):
                    break
        if mx < ATIS_SENSOR.width_px and my < ATIS_SENSOR.height_px:
            return ATIS_SENSOR.width_px, ATIS_SENSOR.height_px, "default ATIS"
        s = infer_sensor(mx, my)
        return s.width_px, s.height_px, "inferred from events"

    def _chunks(self) -> Iterator[EventArray]:
        w, h = self._sensor.width_px, self._sensor.height_px
        base, last = 0, -1
        offset = self._data_offset
        with self.path.open("rb") as fh:
            fh.seek(offset)
            while raw := fh.read(CHUNK_RECORDS * 8):
                n_rec = len(raw) // 8
                rec = np.frombuffer(raw, dtype=_RECORD, count=n_rec)
                ev, base, last = decode_dat_records(rec, base, last)
                bad = np.flatnonzero((ev["x"] >= w) | (ev["y"] >= h))
                if len(bad):
                    i = int(bad[0])
                    if i:
                        yield sort_if_needed(ev[:i])
                    raise CorruptFileError(
                        str(self.path), offset + 8 * i,
                        f"event at x={int(ev['x'][i])}, y={int(ev['y'][i])} is outside the "
                        f"{w}x{h} sensor")
                if n_rec:
                    yield sort_if_needed(ev)
                if len(raw) % 8:
                    raise CorruptFileError(
                        str(self.path), offset + 8 * n_rec,
                        f"truncated: file ends {len(raw) % 8} byte(s) into an 8-byte record")
                offset += len(raw)


def open_dat(path: Path, **options: Any) -> DatFileSource:
    return DatFileSource(path, **options)


register_reader(FileFormat(
    name="dat",
    extensions=(".dat",),
    description="Prophesee DAT (TD / CD 8-byte events)",
    sniff=_sniff,
    open=open_dat,
))

__all__ = ["DatFileSource", "decode_dat_records"]
