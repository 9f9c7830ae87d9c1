"""Two changes inside ``mcap.writer`` that keep the recorder thread off the GIL and the CPU.

The Python MCAP writer builds each chunk in a ``BytesIO``: every ``/events`` message (8 B per
event) is copied into it under the GIL, into freshly grown memory (page faults, also under
the GIL), and the chunk's two CRC-32s (uncompressed chunk, data section) run zlib's table
CRC at ~2.7 GB/s, ~5 ns per event of the recorder's ~17 (docs/mcap_log.md, "Writer cost").
With the processing loop on the other core, what the recorder holds the GIL for is wall time
the loop waits after each of its GIL-free kernels.

- :class:`BufferChunkBuilder` replaces the writer's chunk builder with one whose records go
  into one preallocated, reused numpy buffer: a large payload is copied by numpy, which
  releases the GIL, and the buffer's pages are touched once per file, not once per chunk.
  The writer's own record builder (every finished, compressed chunk passes through it on
  its way to the file) gets the same kind of buffer.
  The bytes written are exactly those of mcap's own builder (tests compare whole files).
- :data:`crc32` is zlib-ng's CRC-32 (same polynomial and results, PCLMUL/ARMv8 CRC:
  ~20 GB/s here) when the ``zlib-ng`` package is installed, else zlib's.

:func:`install` applies both to one ``mcap.writer.Writer``; a writer whose internals differ
from the ones known here (another mcap version) is left as it is, so logs stay correct and
only the speed-up is lost.
"""

from __future__ import annotations

import struct
import zlib
from types import SimpleNamespace
from typing import Any

import mcap.writer as _mcap_writer
import numpy as np
from mcap._chunk_builder import ChunkBuilder
from mcap.data_stream import RecordBuilder

try:  # ~8x faster CRC-32, identical values (optional dependency)
    from zlib_ng import zlib_ng as _zlib_ng

    crc32 = _zlib_ng.crc32
except ImportError:  # pragma: no cover - depends on the install
    crc32 = zlib.crc32

_LARGE_B = 4096  # payloads from this size on are copied by numpy, outside the GIL
_HEADER = struct.Struct("<BQ")
_LENGTH = struct.Struct("<Q")


class _BufferRecordBuilder(RecordBuilder):
    """mcap's ``RecordBuilder`` over a reusable numpy buffer (``capacity_b`` bytes, grown by
    doubling when a chunk outgrows it). ``end()`` returns a view of the bytes written and
    starts over; the view is valid until the next write (mcap's writer compresses and
    copies it before it adds the next record)."""

    def __init__(self, capacity_b: int) -> None:
        self._buf = np.empty(max(capacity_b, 1024), np.uint8)
        self._pos = 0
        self._record_start_offset = 0

    @property
    def count(self) -> int:
        return self._pos

    def _room(self, n: int) -> None:
        need = self._pos + n
        if need > self._buf.shape[0]:
            grown = np.empty(max(need, 2 * self._buf.shape[0]), np.uint8)
            grown[:self._pos] = self._buf[:self._pos]
            self._buf = grown

    def start_record(self, opcode: Any) -> None:
        self._room(_HEADER.size)
        self._record_start_offset = self._pos
        _HEADER.pack_into(self._buf.data, self._pos, int(opcode), 0)  # length filled in below
        self._pos += _HEADER.size

    def finish_record(self) -> None:
        length = self._pos - self._record_start_offset - _HEADER.size
        _LENGTH.pack_into(self._buf.data, self._record_start_offset + 1, length)

    def write(self, data: bytes | bytearray | memoryview) -> None:
        n = len(data) if isinstance(data, bytes | bytearray) else memoryview(data).nbytes
        self._room(n)
        end = self._pos + n
        if n >= _LARGE_B:
            self._buf[self._pos:end] = np.frombuffer(data, np.uint8, n)
        else:
            self._buf.data[self._pos:end] = memoryview(data).cast("B")
        self._pos = end

    def end(self) -> memoryview:  # type: ignore[override]
        out = self._buf.data[:self._pos]
        self._pos = 0
        return out


class BufferChunkBuilder(ChunkBuilder):
    """mcap's ``ChunkBuilder`` writing into a :class:`_BufferRecordBuilder` sized for one
    chunk plus one large message."""

    def __init__(self, capacity_b: int) -> None:
        super().__init__()
        self.record_writer = _BufferRecordBuilder(capacity_b)


def install(writer: _mcap_writer.Writer, chunk_size_b: int) -> bool:
    """Give ``writer`` (before its first record) buffer builders for its chunks and for the
    records it writes to the file (each finished chunk passes through the latter, ~4.5 B
    per event after lz4); True when the writer had the builders this module knows how to
    replace (else it is left as it is)."""
    chunks, records = "_Writer__chunk_builder", "_Writer__record_builder"
    old_records = getattr(writer, records, None)
    if (type(getattr(writer, chunks, None)) is not ChunkBuilder
            or type(old_records) is not RecordBuilder or old_records.count != 0):
        return False
    setattr(writer, chunks, BufferChunkBuilder(chunk_size_b + chunk_size_b // 4))
    setattr(writer, records, _BufferRecordBuilder(chunk_size_b + chunk_size_b // 4))
    return True


# The writer calls only ``zlib.crc32`` (chunk, data-section and summary CRCs).
_mcap_writer.zlib = SimpleNamespace(crc32=crc32)  # type: ignore[assignment]

__all__ = ["BufferChunkBuilder", "crc32", "install"]
