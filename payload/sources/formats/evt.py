"""Prophesee RAW files, EVT 2.0 and EVT 3.0, and streaming decoders for both encodings.

EVT 2.1 files (``% format EVT21``) are recognised and refused: they are not decoded.

:class:`Evt3Decoder` and :class:`Evt2Decoder` are stateful: feed them a byte stream cut
anywhere (ROS ``EventPacket`` payloads, file chunks, UDP datagrams) and each call returns the
events completed so far (``EVENT_DTYPE``, t in µs of the sensor clock). A partial word at the
end of a buffer is kept for the next call.

A ``.raw`` file is ``% key value`` header lines then the word stream. The geometry comes from
``% geometry WxH`` or ``% format EVT3;height=H;width=W``; old files have neither and the
sensor is inferred from ``% plugin_name`` (gen3 -> VGA, gen41/imx636 -> HD).
"""

from __future__ import annotations

import re
from abc import ABC, abstractmethod
from collections.abc import Iterator
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from payload.errors import CorruptFileError, SourceError, UnsupportedFormatError
from payload.events import EVENT_DTYPE, EventArray, Sensor
from payload.records import RecordingInfo
from payload.sources.file_base import FileSource, sort_if_needed
from payload.sources.formats import _evt_kernels as _k
from payload.sources.registry import FileFormat, register_reader

_NO_LIMIT_PX = 1 << 11  # both encodings carry 11-bit coordinates
CHUNK_BYTES = 8 << 20


class EvtDecodeError(SourceError):
    """A strict decoder met a bad word.

    :param offset: byte offset of the bad word in the stream fed to the decoder.
    :param reason: what was wrong.
    :param events: the events decoded from the same ``decode`` call before the bad word.
    """

    def __init__(self, offset: int, reason: str, events: EventArray) -> None:
        self.offset = offset
        self.reason = reason
        self.events = events
        super().__init__(f"bad EVT word at byte {offset}: {reason}")


class _WordDecoder(ABC):
    """Shared buffer handling: words from arbitrary byte cuts, output growth, counters."""

    word_bytes: ClassVar[int]
    word_dtype: ClassVar[str]
    encoding: ClassVar[str]

    def __init__(self, width_px: int = _NO_LIMIT_PX, height_px: int = _NO_LIMIT_PX,
                 *, strict: bool = False) -> None:
        """:param width_px, height_px: events outside are counted (``out_of_range``) and
        dropped, or raise :class:`EvtDecodeError` when ``strict``.
        :param strict: raise on undefined word types and out-of-sensor events (files use
            this to detect damage); streams from a live driver may prefer counting."""
        if not (1 <= width_px <= _NO_LIMIT_PX and 1 <= height_px <= _NO_LIMIT_PX):
            raise ValueError(f"sensor {width_px}x{height_px} outside 1..{_NO_LIMIT_PX} px")
        self.width_px = int(width_px)
        self.height_px = int(height_px)
        self.strict = strict
        self.reset()

    def reset(self) -> None:
        """Forget all state (time base, pending bytes, counters)."""
        self._state = _k.new_state()
        self._tail = b""
        self._words_done = 0

    @property
    def bytes_consumed(self) -> int:
        """Bytes of complete words decoded so far."""
        return self._words_done * self.word_bytes

    @property
    def pending_bytes(self) -> int:
        """Bytes of an incomplete word kept for the next call (non-zero at a cut stream)."""
        return len(self._tail)

    @property
    def counters(self) -> dict[str, int]:
        """Words and events that did not become events, by reason."""
        s = self._state
        return {
            "ext_trigger_words": int(s[_k.S_TRIGGERS]),
            "other_words": int(s[_k.S_OTHERS]),
            "unknown_words": int(s[_k.S_UNKNOWN]),
            "out_of_range_events": int(s[_k.S_OUT_OF_RANGE]),
            "words_before_time": int(s[_k.S_NO_TIME]),
        }

    @abstractmethod
    def _kernel(self, words: np.ndarray, start: int, out: np.ndarray, n: int) -> tuple[int, int]:
        ...

    def decode(self, buf: bytes | bytearray | memoryview | np.ndarray) -> EventArray:
        """Decode the next piece of the stream; returns the events it completes."""
        data = np.frombuffer(buf, dtype=np.uint8) if not isinstance(buf, np.ndarray) \
            else buf.reshape(-1).view(np.uint8)
        if self._tail:
            data = np.concatenate([np.frombuffer(self._tail, dtype=np.uint8), data])
        ws = self.word_bytes
        n_words = data.shape[0] // ws
        self._tail = data[n_words * ws:].tobytes()
        words = data[: n_words * ws].view(self.word_dtype)
        if not words.flags.aligned or not words.flags.c_contiguous:
            words = words.copy()
        out = np.empty(n_words + 16, dtype=EVENT_DTYPE)
        i = n = 0
        while True:
            i, n = self._kernel(words, i, out, n)
            bad = int(self._state[_k.S_BAD_AT])
            if bad >= 0:
                offset = (self._words_done + bad) * ws
                kind = int(self._state[_k.S_BAD_KIND])
                self._state[_k.S_BAD_AT] = -1
                self._words_done += bad + 1
                self._tail = b""
                w = int(words[bad])
                if kind == _k.BAD_UNKNOWN_TYPE:
                    reason = f"undefined {self.encoding} word type 0x{w >> (8 * ws - 4):X} (word 0x{w:0{2 * ws}X})"
                else:
                    reason = (f"{self.encoding} event outside the {self.width_px}x"
                              f"{self.height_px} sensor (word 0x{w:0{2 * ws}X})")
                raise EvtDecodeError(offset, reason, out[:n])
            if i >= n_words:
                break
            grown = np.empty(2 * out.shape[0] + 16, dtype=EVENT_DTYPE)
            grown[:n] = out[:n]
            out = grown
        self._words_done += n_words
        return out[:n]


class Evt3Decoder(_WordDecoder):
    """Streaming EVT 3.0 decoder (16-bit little-endian words). See the module docstring."""

    word_bytes = 2
    word_dtype = "<u2"
    encoding = "EVT3"

    def _kernel(self, words: np.ndarray, start: int, out: np.ndarray, n: int) -> tuple[int, int]:
        return _k.decode_evt3(words, start, self._state, out, n,  # type: ignore[no-any-return]
                             self.width_px, self.height_px, int(self.strict))


class Evt2Decoder(_WordDecoder):
    """Streaming EVT 2.0 decoder (32-bit little-endian words). See the module docstring."""

    word_bytes = 4
    word_dtype = "<u4"
    encoding = "EVT2"

    def _kernel(self, words: np.ndarray, start: int, out: np.ndarray, n: int) -> tuple[int, int]:
        return _k.decode_evt2(words, start, self._state, out, n,  # type: ignore[no-any-return]
                             self.width_px, self.height_px, int(self.strict))


# ----------------------------------------------------------------------------- .raw files

# Sensors by plugin name, for headers without geometry (OpenEB's plugin naming).
_PLUGIN_GEOMETRY: tuple[tuple[str, int, int], ...] = (
    ("gen41", 1280, 720), ("imx636", 1280, 720), ("gen4", 1280, 720), ("imx5", 1280, 720),
    ("gen31", 640, 480), ("gen3", 640, 480), ("imx8", 640, 512), ("genx320", 320, 320),
)
_MAX_HEADER_BYTES = 1 << 20
MAX_ADDRESS = 1 << 11  # EVT 2.0 / 3.0 x and y fields are 11 bits


def read_raw_header(head: bytes) -> tuple[dict[str, str], int]:
    """Parse ``% key value`` lines; returns (keys lower-cased, offset of the first word)."""
    fields: dict[str, str] = {}
    pos = 0
    while pos < len(head) and head[pos : pos + 1] == b"%":
        nl = head.find(b"\n", pos)
        if nl < 0:
            break
        line = head[pos + 1 : nl].decode("latin-1").strip()
        pos = nl + 1
        if line.lower() == "end":
            break
        key, _, value = line.partition(" ")
        if key:
            fields[key.lower()] = value.strip()
    return fields, pos


EVT21 = 21  # raw_version of an EVT 2.1 file


def raw_version(fields: dict[str, str]) -> int | None:
    """2 or 3 from ``% evt 2.0`` / ``% format EVT3;...``, :data:`EVT21` from ``% evt 2.1`` /
    ``% format EVT21;...``; None when not stated."""
    fmt = fields.get("format", "").upper()
    if fmt.split(";")[0].strip() == "EVT21" or fields.get("evt", "").startswith("2.1"):
        # 64-bit vectorised words: its "2." and "EVT2" prefixes read as EVT 2.0
        return EVT21
    for v in (2, 3):
        if fmt.startswith(f"EVT{v}") or fields.get("evt", "").startswith(f"{v}."):
            return v
    return None


def _size(value: str) -> int:
    """A header width/height; -1 when it is not a number (a damaged header: refused by
    :class:`EvtFileSource` with the value, instead of a bare ``ValueError`` from ``int``)."""
    return int(value) if value.strip().isdigit() else -1


def raw_geometry(fields: dict[str, str], version: int) -> tuple[int, int, str]:
    """(width, height, how it was found) from the header, the plugin name or the default."""
    if m := re.match(r"\s*(\d+)\s*x\s*(\d+)", fields.get("geometry", "")):
        return int(m[1]), int(m[2]), "geometry"
    fmt = dict(
        kv.split("=", 1) for kv in fields.get("format", "").split(";") if "=" in kv
    )
    if "width" in fmt and "height" in fmt:
        return _size(fmt["width"]), _size(fmt["height"]), "format"
    if "width" in fields and "height" in fields:
        return _size(fields["width"]), _size(fields["height"]), "width/height"
    plugin = fields.get("plugin_name", "").lower()
    for key, w, h in _PLUGIN_GEOMETRY:
        if key in plugin:
            return w, h, f"plugin {plugin}"
    return (640, 480, "default EVT2") if version == 2 else (1280, 720, "default EVT3")


def _sniff_raw(head: bytes, path: Path) -> bool:
    if not head.startswith(b"%"):
        return False
    fields, _ = read_raw_header(head)
    return raw_version(fields) is not None


class EvtFileSource(FileSource):
    """A Prophesee ``.raw`` file (EVT 2.0 or 3.0).

    :param chunk_bytes: bytes read per decoded chunk (the natural batch size).
    :param width_px, height_px: override the header geometry.
    """

    format_name = "evt"

    def __init__(self, path: str | Path, *, chunk_bytes: int = CHUNK_BYTES,
                 width_px: int | None = None, height_px: int | None = None) -> None:
        super().__init__(path)
        with self.path.open("rb") as fh:
            head = fh.read(_MAX_HEADER_BYTES)
        fields, self._data_offset = read_raw_header(head)
        version = raw_version(fields)
        if version is None:
            raise UnsupportedFormatError(
                str(self.path), ["evt (Prophesee .raw with '% evt 2.0|3.0' or '% format EVT2|EVT3')"])
        if version == EVT21:
            raise UnsupportedFormatError(
                str(self.path), ["evt (Prophesee .raw EVT 2.0 or EVT 3.0)"],
                "is Prophesee EVT 2.1 (64-bit vectorised words), which is not decoded: only "
                "EVT 2.0 and EVT 3.0 are")
        self.version = version
        w, h, how = raw_geometry(fields, version)
        w, h = width_px or w, height_px or h
        if not (0 < w <= MAX_ADDRESS and 0 < h <= MAX_ADDRESS):
            # EVT 2/3 addresses are 11 bits: any other size is a damaged header, and would
            # size every per-pixel map downstream
            said = {k: fields[k][:60] for k in ("geometry", "format", "width", "height")
                    if k in fields}
            raise CorruptFileError(
                str(self.path), 0, f"header geometry {w}x{h} (from {how}: {said}) is not a "
                f"sensor size of 1..{MAX_ADDRESS} pixels a side")
        self.chunk_bytes = max(16, int(chunk_bytes)) // 4 * 4
        name = fields.get("plugin_name") or fields.get("sensor_name") or f"Prophesee EVT{version}"
        self._sensor = Sensor(w, h, name)
        self._info = RecordingInfo(
            source_kind="file", sensor_name=name, width_px=w, height_px=h,
            extra={"format": f"evt{version}", "geometry_from": how,
                   "header": fields, "data_offset": self._data_offset},
        )
        self._load_sidecar()

    def make_decoder(self) -> Evt2Decoder | Evt3Decoder:
        cls = Evt3Decoder if self.version == 3 else Evt2Decoder
        return cls(self._sensor.width_px, self._sensor.height_px, strict=True)

    def _chunks(self) -> Iterator[EventArray]:
        dec = self.make_decoder()
        with self.path.open("rb") as fh:
            fh.seek(self._data_offset)
            while chunk := fh.read(self.chunk_bytes):
                try:
                    ev = dec.decode(chunk)
                except EvtDecodeError as exc:
                    self._info.extra.update(dec.counters)
                    if len(exc.events):
                        yield sort_if_needed(exc.events)
                    raise CorruptFileError(str(self.path), self._data_offset + exc.offset,
                                           exc.reason) from None
                yield sort_if_needed(ev)
        self._info.extra.update(dec.counters)
        if dec.pending_bytes:
            raise CorruptFileError(
                str(self.path), self._data_offset + dec.bytes_consumed,
                f"truncated: file ends {dec.pending_bytes} byte(s) into a "
                f"{dec.word_bytes}-byte EVT{self.version} word")


def open_raw(path: Path, **options: Any) -> EvtFileSource:
    return EvtFileSource(path, **options)


register_reader(FileFormat(
    name="evt",
    extensions=(".raw",),
    description="Prophesee RAW, EVT 2.0 / EVT 3.0",
    sniff=_sniff_raw,
    open=open_raw,
))

__all__ = ["Evt2Decoder", "Evt3Decoder", "EvtDecodeError", "EvtFileSource", "read_raw_header"]
