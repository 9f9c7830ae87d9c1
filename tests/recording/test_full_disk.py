"""A full disk: logging stops cleanly, the run loop goes on, the failure is polled once, the
first part of the log reads back, and every record is either in it or counted as dropped. On a
real full filesystem (a 1 MiB tmpfs, mounted as root) and on a file that fails at a set size."""

from __future__ import annotations

import os
import subprocess
from collections.abc import Iterator
from io import BytesIO
from pathlib import Path

import pytest
from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import Chunk

from payload.config import load_config
from payload.config.schema import RecorderConfig
from payload.events import EventBatch
from payload.recording import LogReader, McapRecorder, RecorderState, recover
from payload.runner import run
from tests.recording._helpers import INFO, SENSOR, FullDisk, make_batches, same_batch


@pytest.fixture
def small_disk(tmp_path: Path) -> Iterator[Path]:
    """A 1 MiB tmpfs; skipped where mounting is not allowed (not root, no CAP_SYS_ADMIN)."""
    mnt = tmp_path / "disk"
    mnt.mkdir()
    if os.geteuid() != 0:
        pytest.skip("mounting a small tmpfs needs root")
    res = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=1m", "tmpfs", str(mnt)],
                         capture_output=True, text=True)
    if res.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {res.stderr.strip()}")
    try:
        yield mnt
    finally:
        subprocess.run(["umount", "-l", str(mnt)], check=False)


def test_recorder_on_a_full_tmpfs_fails_once_and_keeps_a_readable_prefix(small_disk: Path) -> None:
    path = small_disk / "full.mcap"
    rec = McapRecorder(path, RecorderConfig(chunk_size_bytes=64 * 1024), SENSOR, INFO)
    batches = make_batches(80, 8000, seed=5)  # ~5 MB of events for a 1 MiB disk
    polls = []
    for b in batches:  # the loop: never raises, never blocks
        rec.write_batch(b)
        polls.append(rec.poll_failure())
    rec.close()
    polls.append(rec.poll_failure())
    assert rec.failed and rec.state is RecorderState.FAILED
    assert rec.error is not None and "No space left" in rec.error and str(path) in rec.error
    texts = [p for p in polls if p is not None]
    assert texts == [rec.error]  # reported exactly once: one PAYLOAD_DEGRADED alert
    lost = rec.stats.dropped["recorder_failed_events"]
    assert rec.stats.events_out + lost == sum(len(b) for b in batches)
    r = LogReader(path, strict=False)
    out = list(r.iter_batches())
    assert 0 < len(out) < len(batches) and all(map(same_batch, batches, out))
    # logged means in the file: what the chunk being written held is counted as lost
    assert sum(len(b) for b in out) == rec.stats.events_out
    assert not r.complete and r.damage is not None  # left unfinished: reported as damage


def _full_disk_log(path: Path, limit: int) -> tuple[McapRecorder, list[EventBatch]]:
    """A log of 60 batches and 60 /alerts records on a disk that fills after ``limit``
    bytes, somewhere inside a chunk's write (64 KiB chunks)."""
    rec = McapRecorder(path, RecorderConfig(chunk_size_bytes=64 * 1024), SENSOR, INFO,
                       block_when_full=True, _open=lambda p: FullDisk(p, limit))
    batches = make_batches(60, 6000, seed=9)
    for i, b in enumerate(batches):
        rec.write_batch(b)
        rec.write_json("/alerts", "uas_payload.Alert", b.t_begin_us, {"i": i})
    rec.close()
    assert rec.failed and rec.error is not None and "No space left" in rec.error
    return rec, batches


@pytest.mark.parametrize("limit", [90_000, 150_000, 222_222, 300_000, 410_000])
def test_every_record_is_in_the_log_or_counted_when_a_chunk_write_fails(
        tmp_path: Path, limit: int) -> None:
    # GIVEN a disk that fills while the recorder writes a chunk
    path = tmp_path / "full.mcap"
    rec, batches = _full_disk_log(path, limit)
    d = rec.stats.dropped
    # THEN every event offered is logged or counted as dropped (before: the earlier records
    # of the failing chunk were counted as logged, and were not in the file)
    assert rec.stats.events_out + d["recorder_failed_events"] == sum(len(b) for b in batches)
    # and logged means readable, kind by kind
    s = LogReader(path, strict=False).summary()
    assert s.events == rec.stats.events_out
    for topic, kind in (("/truth", "truth"), ("/telemetry", "telemetry"), ("/alerts", "alerts")):
        assert s.messages.get(topic, 0) + d[f"recorder_failed_{kind}"] == len(batches)


def _whole_chunks(path: Path) -> list[int]:
    """Uncompressed sizes of the chunk records wholly in the file, walking record headers."""
    data = path.read_bytes()
    sizes, off = [], 8
    while off + 9 <= len(data):
        length = int.from_bytes(data[off + 1:off + 9], "little")
        if off + 9 + length > len(data):
            break
        if data[off] == Opcode.CHUNK:
            body = ReadDataStream(BytesIO(data[off + 9:off + 9 + length]))
            sizes.append(Chunk.read(body).uncompressed_size)
        off += 9 + length
    return sizes


def test_a_failed_chunk_write_leaves_a_damaged_log_and_recover_keeps_every_whole_chunk(
        tmp_path: Path) -> None:
    # GIVEN a log whose disk filled while a chunk was written
    path = tmp_path / "full.mcap"
    rec, _ = _full_disk_log(path, 300_000)
    # THEN it is not taken for a complete log (before: finish() on the failed writer added
    # an empty chunk with the lost one's indexes, a footer, and the reader said complete)
    r = LogReader(path, strict=False)
    assert not r.summary().complete and r.damage is not None
    chunks = _whole_chunks(path)
    assert chunks and 0 not in chunks
    # and recover copies every whole chunk: all that was counted as logged
    rep = recover(path, tmp_path / "fixed.mcap")
    assert rep.was_damaged and rep.chunks == len(chunks)
    fixed = LogReader(tmp_path / "fixed.mcap").summary()
    assert fixed.complete and fixed.events == rep.events == rec.stats.events_out > 0


@pytest.mark.slow
def test_run_loop_goes_on_when_the_log_disk_fills(small_disk: Path) -> None:
    cfg = load_config(None, ["run.duration_s=1.0", "recorder.chunk_size_bytes=65536",
                             "zenoh.enabled=false"])  # the log's test: no port 7447 needed
    summary = run(cfg, small_disk / "run.mcap")
    assert summary.recorder["state"] == "failed"
    assert "No space left" in (summary.recorder["error"] or "")
    assert summary.stream_s == pytest.approx(1.0, abs=0.05)  # processed to the end
    assert summary.packages > 0 and summary.events_processed > 0
    dropped = summary.recorder["dropped"]
    assert dropped.get("recorder_failed_events", 0) > 0
    r = LogReader(small_disk / "run.mcap", strict=False)
    s = r.summary()
    assert s.events > 0 and s.t_last_us is not None and s.t_last_us < 1_000_000 + s.t_first_us
