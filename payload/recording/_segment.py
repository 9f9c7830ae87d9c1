"""One MCAP file of a log: the recorder writes one, or several when it rotates.

Every file stands alone: it starts with the log's metadata (config, recording, and which
segment of the log it is) and registers its own schemas and channels, so each opens in any
MCAP tool by itself. Only the recorder's writer thread touches a segment.
"""

from __future__ import annotations

import io
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import IO

from mcap.writer import CompressionType, Writer

from payload.config.schema import Compression, RecorderConfig
from payload.recording import _mcap_fast
from payload.recording import channels as ch

_COMPRESSION = {
    Compression.NONE: CompressionType.NONE,
    Compression.LZ4: CompressionType.LZ4,
    Compression.ZSTD: CompressionType.ZSTD,
}
FIXED_JSON_CHANNELS = ((ch.TRUTH_TOPIC, ch.TRUTH_SCHEMA),
                       (ch.TELEMETRY_TOPIC, ch.TELEMETRY_SCHEMA),
                       (ch.STATS_TOPIC, ch.STATS_SCHEMA))


def _new_writer(fh: IO[bytes], cfg: RecorderConfig) -> Writer:
    """An MCAP writer with chunk CRCs and, where mcap supports it, the data-section CRC
    (whole-file integrity for readers that check it, e.g. the Rust crate), with the chunk
    buffer and the fast CRC of :mod:`payload.recording._mcap_fast`."""
    kwargs = {"chunk_size": cfg.chunk_size_bytes, "compression": _COMPRESSION[cfg.compression]}
    try:
        writer = Writer(fh, enable_data_crcs=True, **kwargs)  # type: ignore[arg-type]
    except TypeError:  # mcap < 1.4 has no data-section CRC
        writer = Writer(fh, **kwargs)  # type: ignore[arg-type]
    _mcap_fast.install(writer, cfg.chunk_size_bytes)  # before any record enters a chunk
    return writer


def segment_path(first: Path, index: int) -> Path:
    """``run.mcap`` for index 0, then ``run_001.mcap``, ``run_002.mcap`` ..."""
    return first if index == 0 else first.with_name(f"{first.stem}_{index:03d}{first.suffix}")


class Segment:
    """An open MCAP file. Raises ``OSError`` when the disk refuses (the recorder handles it)."""

    def __init__(self, first: Path, index: int, cfg: RecorderConfig,
                 metadata: Mapping[str, Mapping[str, str]],
                 opener: Callable[[Path], IO[bytes]] | None) -> None:
        self.index = index
        self.path = segment_path(first, index)
        self.t_first_us: int | None = None
        fh: IO[bytes] = opener(self.path) if opener else open(self.path, "wb")  # noqa: SIM115
        # mcap would wrap a raw file in its own buffer, which our flush/close never reach
        self.fh = io.BufferedWriter(fh) if isinstance(fh, io.RawIOBase) else fh
        try:
            self.writer = _new_writer(self.fh, cfg)
            self.writer.start(profile=ch.PROFILE, library=ch.LIBRARY)
            for name, data in metadata.items():
                self.writer.add_metadata(name, dict(data))
            self.writer.add_metadata(ch.META_SEGMENT, {"index": str(index),
                                                       "stem": first.stem})
            self._channels: dict[str, tuple[int, str]] = {}
            ev_schema = self.writer.register_schema(
                ch.EVENTS_SCHEMA, ch.EVENTS_SCHEMA_ENCODING, ch.EVENTS_SCHEMA_TEXT)
            self._channels[ch.EVENTS_TOPIC] = (self.writer.register_channel(
                ch.EVENTS_TOPIC, ch.EVENTS_ENCODING, ev_schema), ch.EVENTS_SCHEMA)
            for topic, schema in FIXED_JSON_CHANNELS:
                self.json_channel(topic, schema)
            self.fh.flush()
        except BaseException:
            self.close_quietly()
            raise

    def channel_id(self, topic: str) -> int:
        return self._channels[topic][0]

    def json_channel(self, topic: str, schema_name: str) -> int | None:
        """Channel id of a JSON ``topic`` (registered on first use); None when the topic
        already carries another schema (a channel has exactly one)."""
        known = self._channels.get(topic)
        if known is None:
            sid = self.writer.register_schema(schema_name, ch.JSON_SCHEMA_ENCODING,
                                              ch.json_schema_bytes(schema_name))
            cid = self.writer.register_channel(topic, ch.JSON_ENCODING, sid)
            self._channels[topic] = (cid, schema_name)
            return cid
        return known[0] if known[1] == schema_name else None

    def bytes_on_disk(self) -> int:
        """Bytes handed to the file so far (the chunk being built is not included)."""
        return self.fh.tell()

    def close_chunk(self) -> None:
        """Write out the chunk being built (no-op when empty) and flush to the OS."""
        flush = getattr(self.writer, "flush", None)  # public since mcap 1.3
        if flush is None:
            self.writer._Writer__finalize_chunk()  # type: ignore[attr-defined]
        else:
            flush()
        self.fh.flush()

    def finish(self) -> None:
        """Write the summary and footer, close the file."""
        self.writer.finish()
        self.fh.close()

    def close_quietly(self) -> None:
        """After a disk error: finalise if the OS still lets us, never raise."""
        try:
            if hasattr(self, "writer"):
                self.writer.finish()
        except Exception:
            pass
        try:
            self.fh.close()
        except Exception:
            pass
