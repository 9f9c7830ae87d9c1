"""The recorder never stalls or raises into the loop: a full queue and a full disk are counted."""

from __future__ import annotations

import errno
import io
import os
import struct
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import IO

import pytest

from payload.config.schema import RecorderConfig
from payload.events import EventBatch
from payload.recording import LogReader, McapRecorder, RecorderState
from tests.recording._helpers import INFO, SENSOR, FullDisk, make_batches, same_batch


class GatedFile(io.FileIO):
    """A real file whose writes block, once armed, until the test opens the gate."""

    def __init__(self, path: Path) -> None:
        super().__init__(path, "wb")
        self.armed = False
        self.blocked = threading.Event()
        self.gate = threading.Event()

    def write(self, b: bytes) -> int:  # type: ignore[override]
        if self.armed:
            self.blocked.set()
            self.gate.wait(10)
        return super().write(b)


def test_full_queue_drops_and_counts_by_kind(tmp_path: Path) -> None:
    files: list[GatedFile] = []

    def opener(p: Path) -> IO[bytes]:
        files.append(GatedFile(p))
        return files[-1]

    cfg = RecorderConfig(queue_max_items=2, chunk_size_bytes=64 * 1024)
    rec = McapRecorder(tmp_path / "q.mcap", cfg, SENSOR, INFO, _open=opener)
    batches = make_batches(6, 20_000, seed=2)
    big = [b for b in batches if len(b) > 10_000]  # each overflows a 64 KiB chunk
    f = files[0]
    f.armed = True
    rec.write_batch(big[0])
    assert f.blocked.wait(5)  # the thread is now stuck writing the first chunk
    t0 = time.perf_counter()
    rec.write_batch(big[1])
    rec.write_batch(big[2])  # queue now full
    rec.write_batch(big[3])
    rec.write_stats([{"stage": "x"}], 0.0)
    rec.write_json("/alerts", "uas_payload.Alert", 5, {"a": 1})
    assert time.perf_counter() - t0 < 1.0  # the loop was never held by the stuck disk
    f.armed = False
    f.gate.set()
    rec.close()
    d = rec.stats.dropped
    assert d["queue_full_events"] == len(big[3])
    assert d["queue_full_truth"] == 1 and d["queue_full_telemetry"] == 1
    assert d["queue_full_stats"] == 1 and d["queue_full_alerts"] == 1
    out = list(LogReader(tmp_path / "q.mcap").iter_batches())
    assert len(out) == 3 and all(same_batch(a, b) for a, b in zip(big[:3], out, strict=True))
    assert rec.stats.events_in == sum(len(b) for b in big[:4])
    assert rec.stats.events_out == sum(len(b) for b in big[:3])


def test_disk_full_stops_logging_cleanly(tmp_path: Path) -> None:
    path = tmp_path / "full.mcap"
    cfg = RecorderConfig(chunk_size_bytes=64 * 1024)
    rec = McapRecorder(path, cfg, SENSOR, INFO, _open=lambda p: FullDisk(p, 300_000))
    batches = make_batches(60, 6000, seed=9)
    for b in batches:
        rec.write_batch(b)  # never raises, even after the disk is full
        time.sleep(0.001)
    rec.close()
    rec.close()
    assert rec.state is RecorderState.FAILED
    assert rec.error is not None and "No space left" in rec.error
    lost = rec.stats.dropped["recorder_failed_events"]
    assert lost > 0 and rec.stats.events_out + lost == sum(len(b) for b in batches)
    assert path.stat().st_size <= 300_000
    r = LogReader(path, strict=False)  # what reached the disk is a readable prefix
    out = list(r.iter_batches())
    assert 0 < len(out) < len(batches)
    # finalised when the small closing records still fitted, else reported as damaged
    assert r.complete or r.damage is not None
    assert all(same_batch(a, b) for a, b in zip(batches, out, strict=False))


def test_unwritable_path_fails_at_construction(tmp_path: Path) -> None:
    from payload.errors import RecorderError

    (tmp_path / "afile").write_text("x")
    with pytest.raises(RecorderError, match="cannot start the MCAP log"):
        McapRecorder(tmp_path / "afile" / "x.mcap", RecorderConfig(), SENSOR, INFO)


def _thread_cpu_s(native_id: int) -> float:
    with open(f"/proc/self/task/{native_id}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


@pytest.mark.skipif(not Path("/proc/self/task").exists(), reason="Linux /proc")
def test_a_failed_recorder_waits_idle_instead_of_spinning(tmp_path: Path) -> None:
    # GIVEN a recorder whose disk fills while a chunk is being built (a flush deadline set,
    # which passes 0.2 s later)
    cfg = RecorderConfig(chunk_size_bytes=64 * 1024, flush_period_s=0.2)
    rec = McapRecorder(tmp_path / "full.mcap", cfg, SENSOR, INFO,
                       _open=lambda p: FullDisk(p, 150_000))
    try:
        for b in make_batches(40, 6000, seed=3):
            rec.write_batch(b)
            time.sleep(0.002)
        deadline = time.monotonic() + 5.0
        while not rec.failed and time.monotonic() < deadline:
            time.sleep(0.01)
        assert rec.failed
        # WHEN nothing more comes
        time.sleep(0.2)
        c0 = _thread_cpu_s(rec.thread_id)
        time.sleep(1.0)
        # THEN its thread sleeps (it spun a whole core before, stealing the loop's GIL)
        assert _thread_cpu_s(rec.thread_id) - c0 < 0.2
    finally:
        rec.close()


class NoSpace(io.FileIO):
    """A file on a disk that is already full: every write fails."""

    def write(self, b: bytes) -> int:  # type: ignore[override]
        raise OSError(errno.ENOSPC, "No space left on device")


def _rotating(tmp_path: Path, opener: Callable[[Path], IO[bytes]],
              batches: list[EventBatch]) -> McapRecorder:
    # chunks cut by size only, the same every run (a periodic sync writes the chunk being
    # built too); each file is still synced as it is finished
    cfg = RecorderConfig(chunk_size_bytes=64 * 1024, rotate_bytes=200_000,
                         flush_period_s=60.0, fsync_period_s=60.0)
    rec = McapRecorder(tmp_path / "run.mcap", cfg, SENSOR, INFO, block_when_full=True,
                       _open=opener)
    for b in batches:
        rec.write_batch(b)
    rec.close()
    return rec


def test_a_next_file_that_cannot_be_written_is_the_one_the_error_names(tmp_path: Path) -> None:
    # GIVEN a disk that fills exactly when the recorder rotates to run_001.mcap
    def opener(p: Path) -> IO[bytes]:
        return NoSpace(p, "wb") if p.name == "run_001.mcap" else io.FileIO(p, "wb")

    batches = make_batches(40, 8000, seed=4)
    rec = _rotating(tmp_path, opener, batches)
    # THEN the error names that file (before: run.mcap, finished and intact)
    assert rec.failed and rec.error is not None and "No space left" in rec.error
    assert f"(writing {tmp_path / 'run_001.mcap'})" in rec.error
    assert rec.paths == [tmp_path / "run.mcap"]
    # and the first file is whole, holding exactly what is counted as logged
    s = LogReader(tmp_path / "run.mcap").summary()
    assert s.complete and s.events == rec.stats.events_out > 0
    lost = rec.stats.dropped["recorder_failed_events"]
    assert rec.stats.events_out + lost == sum(len(b) for b in batches)


def test_a_disk_that_fills_while_a_file_is_finished_leaves_it_unfinished(tmp_path: Path) -> None:
    batches = make_batches(40, 8000, seed=4)
    # GIVEN a disk that fills just after the first file's data section, while the recorder
    # finishes it to rotate (found by a run on a disk with room)
    (tmp_path / "ref").mkdir()
    ref = _rotating(tmp_path / "ref", lambda p: io.FileIO(p, "wb"), batches)
    data = ref.paths[0].read_bytes()
    summary_start = struct.unpack_from("<Q", data, len(data) - 8 - 29 + 9)[0]
    rec = _rotating(tmp_path, lambda p: FullDisk(p, summary_start + 100), batches)
    # THEN the error names the file being finished; it is left without footer (before: a
    # second finish() was attempted on the failed writer), still readable up to the damage
    assert rec.failed and rec.error is not None
    assert f"(writing {tmp_path / 'run.mcap'})" in rec.error
    assert rec.paths == [tmp_path / "run.mcap"]
    r = LogReader(tmp_path / "run.mcap", strict=False)
    s = r.summary()
    assert not s.complete and r.damage is not None
    assert s.events == rec.stats.events_out > 0
    lost = rec.stats.dropped["recorder_failed_events"]
    assert rec.stats.events_out + lost == sum(len(b) for b in batches)
