"""The recorder's chunk buffer and CRC (payload.recording._mcap_fast) change no byte of a log."""

from __future__ import annotations

import io
import zlib

import mcap.writer as mw
import numpy as np
import pytest
from mcap.reader import make_reader

from payload.recording import _mcap_fast


def _log(fast: bool, compression: mw.CompressionType, chunk_b: int) -> bytes:
    out = io.BytesIO()
    w = mw.Writer(out, chunk_size=chunk_b, compression=compression, enable_data_crcs=True)
    if fast:
        assert _mcap_fast.install(w, chunk_b)
    w.start("p", "l")
    sid = w.register_schema("s", "jsonschema", b"{}")
    big = w.register_channel("/big", "x", sid)
    small = w.register_channel("/small", "json", sid)
    rng = np.random.default_rng(7)
    for i in range(200):
        # payloads below and above the numpy-copy threshold, and larger than the buffer
        n = int(rng.choice([0, 100, 5000, 70_000, 3 * chunk_b]))
        w.add_message(big, i, rng.integers(0, 255, n, dtype=np.uint8).data, i)
        w.add_message(small, i, b'{"i":%d}' % i, i)
    w.finish()
    return out.getvalue()


@pytest.mark.parametrize("compression", list(mw.CompressionType))
def test_same_bytes_as_mcap_chunk_builder(compression: mw.CompressionType) -> None:
    chunk_b = 1 << 16
    ours = _log(True, compression, chunk_b)
    assert ours == _log(False, compression, chunk_b)
    reader = make_reader(io.BytesIO(ours), validate_crcs=True)
    assert sum(1 for _ in reader.iter_messages()) == 400


def test_crc32_matches_zlib() -> None:
    data = np.random.default_rng(3).integers(0, 255, 100_003, dtype=np.uint8).tobytes()
    assert _mcap_fast.crc32(data) == zlib.crc32(data)
    assert _mcap_fast.crc32(data[5:], 0x1234) == zlib.crc32(data[5:], 0x1234)


def test_install_refuses_a_writer_it_does_not_know() -> None:
    w = mw.Writer(io.BytesIO(), use_chunking=False)
    assert not _mcap_fast.install(w, 1 << 16)
