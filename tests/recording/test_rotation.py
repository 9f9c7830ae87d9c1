"""Rotation by size and by stream time; each file is a complete log; LogReader reads the set."""

from __future__ import annotations

import shutil
import time
from pathlib import Path

import pytest

from payload.config.schema import RecorderConfig
from payload.errors import ConfigError
from payload.recording import LogReader, McapRecorder, recover
from payload.recording import channels as ch
from tests.recording._helpers import INFO, SENSOR, make_batches, same_batch


def _record(path: Path, cfg: RecorderConfig, n: int = 40, per_batch: int = 8000) -> list:
    batches = make_batches(n, per_batch, seed=4)
    with McapRecorder(path, cfg, SENSOR, INFO, block_when_full=True) as rec:
        for i, b in enumerate(batches):
            rec.write_batch(b)
            rec.write_json("/alerts", "uas_payload.Alert", b.t_begin_us, {"i": i})
    assert rec.paths[0] == path
    return [batches, rec]


def test_rotation_by_size_gives_complete_files_read_back_as_one(tmp_path: Path) -> None:
    path = tmp_path / "flight.mcap"
    cfg = RecorderConfig(chunk_size_bytes=64 * 1024, rotate_bytes=200_000)
    batches, rec = _record(path, cfg)
    assert len(rec.paths) >= 3
    assert rec.paths[1] == tmp_path / "flight_001.mcap"
    assert rec.paths[2] == tmp_path / "flight_002.mcap"
    for i, p in enumerate(rec.paths):
        r = LogReader(p, follow_segments=False)  # each file opens alone, with the metadata
        s = r.summary()
        assert s.complete and s.messages[ch.EVENTS_TOPIC] > 0
        assert r.sensor == SENSOR and r.info == INFO
        assert r.metadata[ch.META_SEGMENT] == {"index": str(i), "stem": "flight"}
        # a file ends at most one chunk (plus one batch and the summary) past the limit
        assert p.stat().st_size < cfg.rotate_bytes + cfg.chunk_size_bytes + 200_000
    whole = LogReader(path)  # the first file finds the rest
    assert whole.paths == rec.paths
    out = list(whole.iter_batches())
    assert len(out) == len(batches) and all(map(same_batch, batches, out))
    assert [o["i"] for _, o in whole.iter_json("/alerts")] == list(range(len(batches)))
    s = whole.summary()
    assert s.complete and s.events == sum(len(b) for b in batches)
    listed = LogReader([str(p) for p in rec.paths])  # or the list of files
    assert sum(1 for _ in listed.iter_batches()) == len(batches)


def test_rotation_by_stream_time(tmp_path: Path) -> None:
    path = tmp_path / "t.mcap"
    _, rec = _record(path, RecorderConfig(rotate_s=0.1), n=35, per_batch=100)
    # 35 batches of 10 ms: a new file every 100 ms of stream time -> 4 files
    assert len(rec.paths) == 4
    spans = []
    for p in rec.paths:
        ts = [b.t_begin_us for b in LogReader(p, follow_segments=False).iter_batches()
              if len(b.events) or b.truth]
        spans.append((min(ts), max(ts)))
    assert spans[0] == (0, 90_000) and spans[1] == (100_000, 190_000)
    assert all(hi - lo < 100_000 for lo, hi in spans)


def test_a_missing_or_foreign_next_file_ends_the_set(tmp_path: Path) -> None:
    path = tmp_path / "a.mcap"
    _, rec = _record(path, RecorderConfig(chunk_size_bytes=64 * 1024, rotate_bytes=200_000))
    n = len(rec.paths)
    other = tmp_path / "b.mcap"
    _record(other, RecorderConfig(), n=2)
    shutil.copy(other, tmp_path / f"a_{n:03d}.mcap")  # right name, wrong segment metadata
    assert LogReader(path).paths == rec.paths
    rec.paths[1].unlink()
    assert LogReader(path).paths == [path]


def test_a_cut_file_ends_the_set_as_a_prefix_and_recovers(tmp_path: Path) -> None:
    path = tmp_path / "c.mcap"
    batches, rec = _record(path, RecorderConfig(chunk_size_bytes=64 * 1024,
                                                rotate_bytes=200_000))
    cut = rec.paths[1]  # a full-size file of several chunks, as a crash would leave it
    data = cut.read_bytes()
    cut.write_bytes(data[: len(data) // 2])
    r = LogReader(path, strict=False)
    out = list(r.iter_batches())
    assert r.damage is not None and r.damage.path == str(cut)
    n_first = sum(1 for _ in LogReader(path, follow_segments=False).iter_batches())
    assert n_first < len(out) < len(batches) and all(map(same_batch, batches, out))
    fixed = tmp_path / "fixed.mcap"
    rep = recover(cut, fixed)
    assert rep.was_damaged and rep.messages > 0 and rep.chunks >= 1
    mended = LogReader([path, fixed])
    assert mended.summary().complete
    assert sum(1 for _ in mended.iter_batches()) == len(out)


def test_time_based_flush_puts_chunks_on_disk_while_idle(tmp_path: Path) -> None:
    """Without the periodic flush a slow stream would sit in the open chunk (4 MiB) for
    minutes; with it a copy of the live file (what a crash leaves) holds the records."""
    path = tmp_path / "live.mcap"
    rec = McapRecorder(path, RecorderConfig(flush_period_s=0.1), SENSOR, INFO)
    try:
        batches = make_batches(5, 50)
        for b in batches:
            rec.write_batch(b)
        deadline = time.monotonic() + 5.0
        n = 0
        while time.monotonic() < deadline:
            time.sleep(0.05)
            shutil.copy(path, tmp_path / "snap.mcap")
            r = LogReader(tmp_path / "snap.mcap", strict=False)
            n = sum(1 for _ in r.iter_batches())
            if n == len(batches):
                break
        assert n == len(batches)
        assert r.damage is not None  # not finished yet: no footer
    finally:
        rec.close()


def test_rotate_bytes_below_the_chunk_size_is_rejected() -> None:
    with pytest.raises(ConfigError, match="recorder.rotate_bytes"):
        RecorderConfig(rotate_bytes=1000)
