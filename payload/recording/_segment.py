"""One MCAP file of a log: the recorder writes one, or several when it rotates.

Every file stands alone: it starts with the log's metadata (config, recording, and which
segment of the log it is) and registers its own schemas and channels, so each opens in any
MCAP tool by itself. Only the recorder's writer thread touches a segment (but see
:meth:`Segment.sync_flushed`).

A segment also keeps count, by drop kind (``events``, ``truth``, ``telemetry``, ``imu``, a
JSON topic's kind), of the records handed to mcap's writer that may not be on disk yet: those
in the chunk being built and those in chunks passed to the file but maybe still in its buffer.
After a disk error :meth:`Segment.abandon` says which of them never reached a whole chunk on
disk, so the recorder counts them as dropped instead of logged.

:meth:`Segment.sync` makes what the file took durable (``fdatasync``): written is not yet
stored, the page cache holds it until writeback, and a power cut loses that. Its second half,
:meth:`Segment.sync_flushed`, is the one thing another thread may do with a segment (the
recorder's syncer): it touches the descriptor only, never the buffers.
"""

from __future__ import annotations

import errno
import io
import os
from collections import deque
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any

from mcap.opcode import Opcode
from mcap.writer import CompressionType, Writer

from payload.config.schema import Compression, RecorderConfig
from payload.recording import _mcap_fast
from payload.recording import channels as ch

if TYPE_CHECKING:
    from _typeshed import ReadableBuffer

_COMPRESSION = {
    Compression.NONE: CompressionType.NONE,
    Compression.LZ4: CompressionType.LZ4,
    Compression.ZSTD: CompressionType.ZSTD,
}
FIXED_JSON_CHANNELS = ((ch.TRUTH_TOPIC, ch.TRUTH_SCHEMA),
                       (ch.TELEMETRY_TOPIC, ch.TELEMETRY_SCHEMA),
                       (ch.STATS_TOPIC, ch.STATS_SCHEMA))
_CHUNK = int(Opcode.CHUNK)
# the data and the size, not the times: one disk write fewer than fsync (macOS has none)
_fdatasync = getattr(os, "fdatasync", os.fsync)


def _sync_folder(folder: Path) -> None:
    """fsync a folder: a new file's name in it is on disk only then (POSIX), and without it
    a power cut can take the whole synced file. A folder that cannot be opened or whose
    filesystem does not sync folders (EINVAL) is left: the file's own sync still holds on
    the journalled filesystems that commit its name with it (ext4)."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError as exc:
        if exc.errno not in (errno.EINVAL, errno.ENOTSUP):
            raise
    finally:
        os.close(fd)


class _CountingFile(io.RawIOBase):
    """The opened file, under the write buffer: counts the bytes the file took. After a
    failed write this count, not the writer's position, tells which chunks are whole on disk
    (the buffer may hold the tail of one that never got there). Exact for a raw file (the
    default, and ``io.FileIO`` test files); for a buffered one from the ``_open`` hook it is
    what that buffer took."""

    def __init__(self, inner: IO[bytes]) -> None:
        super().__init__()
        self.inner = inner
        self.written = 0

    def writable(self) -> bool:
        return True

    def write(self, b: ReadableBuffer, /) -> int | None:
        n = self.inner.write(b)  # type: ignore[arg-type]
        if n is not None:  # None: a non-blocking file took nothing
            self.written += n
        return n

    def tell(self) -> int:
        return self.written

    def flush(self) -> None:
        if not self.closed:
            self.inner.flush()

    def close(self) -> None:
        if self.closed:
            return
        try:
            super().close()  # flushes the inner file first
        finally:
            self.inner.close()


class _ChunkTracker:
    """What mcap's writer writes to: passes every record on to the buffered file and reports
    where each chunk record ends. mcap writes each chunk record with one ``write`` call of its
    own (it flushes the records before it first), so a write starting with the chunk opcode is
    exactly one chunk; no other record of the data section starts with it."""

    def __init__(self, out: io.BufferedIOBase, on_chunk: Callable[[int], None]) -> None:
        self.out = out
        self.pos = 0  # a new file: offsets from its first byte, as mcap's indexes need
        self._on_chunk = on_chunk

    def write(self, data: ReadableBuffer) -> int:
        view = memoryview(data).cast("B")
        n = view.nbytes
        if n and view[0] == _CHUNK:
            self._on_chunk(self.pos + n)  # before the write: it may fail half-way
        self.pos += n
        return self.out.write(view)

    def tell(self) -> int:
        return self.pos

    def flush(self) -> None:
        self.out.flush()


def _new_writer(stream: Any, cfg: RecorderConfig) -> Writer:
    """An MCAP writer with chunk CRCs and, where mcap supports it, the data-section CRC
    (whole-file integrity for readers that check it, e.g. the Rust crate), with the chunk
    buffer and the fast CRC of :mod:`payload.recording._mcap_fast`."""
    kwargs = {"chunk_size": cfg.chunk_size_bytes, "compression": _COMPRESSION[cfg.compression]}
    try:
        writer = Writer(stream, enable_data_crcs=True, **kwargs)  # type: ignore[arg-type]
    except TypeError:  # mcap < 1.4 has no data-section CRC
        writer = Writer(stream, **kwargs)  # type: ignore[arg-type]
    _mcap_fast.install(writer, cfg.chunk_size_bytes)  # before any record enters a chunk
    return writer


def segment_path(first: Path, index: int) -> Path:
    """``run.mcap`` for index 0, then ``run_001.mcap``, ``run_002.mcap`` ..."""
    return first if index == 0 else first.with_name(f"{first.stem}_{index:03d}{first.suffix}")


class Segment:
    """An open MCAP file. Raises ``OSError`` when the disk refuses (the recorder handles it).

    :param log_id: the log's id, the same in every file of it (``uas_payload.segment``
        metadata), so that a reader does not take another log's parts for this one's.
    """

    def __init__(self, first: Path, index: int, cfg: RecorderConfig,
                 metadata: Mapping[str, Mapping[str, str]],
                 opener: Callable[[Path], IO[bytes]] | None, log_id: str = "") -> None:
        self.index = index
        self.path = segment_path(first, index)
        self.t_first_us: int | None = None
        self.item: dict[str, int] = {}  # records of the current queue item handed to mcap
        self._open_kinds: dict[str, int] = {}  # records in the chunk being built, by kind
        # chunks passed to the file that may not all be on disk yet: (end offset, kinds)
        self._sent: deque[tuple[int, dict[str, int]]] = deque()
        # unbuffered: our buffer sits above the byte count (mcap would wrap a raw file in a
        # buffer of its own, which our flush and close never reach)
        fh: IO[bytes] = (opener(self.path) if opener
                         else open(self.path, "wb", buffering=0))  # noqa: SIM115
        self._folder_synced = False
        self.raw = _CountingFile(fh)
        self.fh = io.BufferedWriter(self.raw)
        self.stream = _ChunkTracker(self.fh, self._chunk_sent)
        try:
            self.writer = _new_writer(self.stream, cfg)
            self.writer.start(profile=ch.PROFILE, library=ch.LIBRARY)
            for name, data in metadata.items():
                self.writer.add_metadata(name, dict(data))
            self.writer.add_metadata(ch.META_SEGMENT, {"index": str(index),
                                                       "stem": first.stem, "log_id": log_id})
            self._channels: dict[str, tuple[int, str]] = {}
            ev_schema = self.writer.register_schema(
                ch.EVENTS_SCHEMA, ch.EVENTS_SCHEMA_ENCODING, ch.EVENTS_SCHEMA_TEXT)
            self._channels[ch.EVENTS_TOPIC] = (self.writer.register_channel(
                ch.EVENTS_TOPIC, ch.EVENTS_ENCODING, ev_schema), ch.EVENTS_SCHEMA)
            for topic, schema in FIXED_JSON_CHANNELS:
                self.json_channel(topic, schema)
            self.fh.flush()
        except BaseException:
            self.abandon()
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

    def add(self, channel_id: int, log_time_ns: int, data: ReadableBuffer, publish_time_ns: int,
            kind: str | None, n: int = 1) -> None:
        """Hand one message to the writer, counted as ``n`` items of drop ``kind`` (None:
        derived from another record, which is counted instead)."""
        if kind is not None:  # before the add: the chunk it completes is written inside it
            self._open_kinds[kind] = self._open_kinds.get(kind, 0) + n
            self.item[kind] = self.item.get(kind, 0) + n
        self.writer.add_message(channel_id, log_time_ns,
                                data, publish_time_ns)  # type: ignore[arg-type]

    def _chunk_sent(self, end: int) -> None:
        """mcap writes the chunk being built: its records are now in the file's hands."""
        if self._open_kinds:
            self._sent.append((end, self._open_kinds))
            self._open_kinds = {}
        on_disk = self.raw.written
        while self._sent and self._sent[0][0] <= on_disk:
            self._sent.popleft()

    def bytes_on_disk(self) -> int:
        """Bytes handed to the file so far (the chunk being built is not included)."""
        return self.stream.pos

    def close_chunk(self) -> None:
        """Write out the chunk being built (no-op when empty) and flush to the OS."""
        flush = getattr(self.writer, "flush", None)  # public since mcap 1.3
        if flush is None:
            self.writer._Writer__finalize_chunk()  # type: ignore[attr-defined]
        else:
            flush()
        self.fh.flush()

    def sync(self) -> None:
        """Hand the buffer to the OS and fdatasync the file (the first time also its folder):
        what the file took is then on the disk. Raises ``OSError`` as a failed write does
        (EIO from a failing card); the chunk being built is not included."""
        self.fh.flush()
        self.sync_flushed()

    def sync_flushed(self) -> None:
        """fdatasync what the file took by the last flush (and the folder, the first time),
        without flushing: any thread, while the writer thread goes on writing, but never two
        at once and never once the file is closing (the caller sees to both)."""
        _fdatasync(self.raw.inner.fileno())
        if not self._folder_synced:
            _sync_folder(self.path.parent)
            self._folder_synced = True

    def finish(self, sync: Callable[[Segment], None] | None = None) -> None:
        """Write the summary and footer, ``sync(self)`` when given (so the file is whole on
        the disk before the next one starts or the run ends), close the file."""
        self.writer.finish()
        if sync is not None:
            sync(self)
        self.fh.close()

    def abandon(self) -> dict[str, int]:
        """After a failed write: close the file as it stands (never raises) and return, by
        kind, the records handed to the writer that are not in a whole chunk on disk.

        The file is left without summary and footer. mcap's writer is half-way through the
        write that failed: finishing it wrote an empty chunk carrying the lost chunk's
        message indexes, statistics counting the lost messages and a data CRC over bytes
        never written, and readers then took the log for complete. Unfinished, a reader
        reports the damage and ``payload recover`` keeps every whole chunk.
        """
        try:
            self.fh.close()  # what the buffer holds may still reach the disk
        except Exception:
            pass  # the write error is the recorder's report; lost records are counted below
        on_disk = self.raw.written
        lost = self._open_kinds
        for end, kinds in self._sent:
            if end > on_disk:
                for kind, n in kinds.items():
                    lost[kind] = lost.get(kind, 0) + n
        self._open_kinds, self._sent = {}, deque()
        return lost
