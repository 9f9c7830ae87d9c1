"""A power cut keeps the log up to the last sync: the recorder fdatasyncs the file every
``recorder.fsync_period_s`` while records come (on its syncer thread, the writer thread goes
on writing) and as it finishes each file (rotation, close), counted in its gauges; a sync the
disk refuses stops the log as a failed write does.
On real files: the counts come from the recorder's stats, not from a mock of ``os``."""

from __future__ import annotations

import time
from pathlib import Path

import pytest

from payload.config.schema import RecorderConfig
from payload.events import EventBatch
from payload.recording import LogReader, McapRecorder, RecorderState, _segment
from tests.recording._helpers import INFO, SENSOR, SyncFails, make_batches, same_batch


@pytest.fixture(scope="module", autouse=True)
def _warm(tmp_path_factory: pytest.TempPathFactory) -> None:
    """The event packing kernel loaded (numba) before any timing: its first call held the
    writer thread ~0.5 s while the whole flight queued up behind it."""
    path = tmp_path_factory.mktemp("warm") / "w.mcap"
    with McapRecorder(path, RecorderConfig(fsync_period_s=0.0), SENSOR, INFO) as rec:
        rec.write_batch(make_batches(1, 100)[0])


def _fly(rec: McapRecorder, batches: list[EventBatch], pause_s: float) -> float:
    """Hand the batches over at a steady pace, as the run loop does; wall time taken."""
    t0 = time.monotonic()
    for b in batches:
        rec.write_batch(b)
        time.sleep(pause_s)
    elapsed_s = time.monotonic() - t0
    rec.close()
    return elapsed_s


def test_the_writer_syncs_at_the_configured_period(tmp_path: Path) -> None:
    # GIVEN records handed over for ~0.6 s with a sync due every 0.1 s
    cfg = RecorderConfig(chunk_size_bytes=64 * 1024, fsync_period_s=0.1)
    rec = McapRecorder(tmp_path / "s.mcap", cfg, SENSOR, INFO)
    batches = make_batches(60, 2000, seed=1)
    elapsed_s = _fly(rec, batches, 0.01)
    # THEN it synced about once a period (before: never; a power cut lost up to ~30 s of
    # page cache), plus once when the file was finished
    g = rec.stats.gauges
    assert 3 <= g["fsyncs"] <= elapsed_s / 0.1 + 2, (g, elapsed_s)
    assert 0 < g["fsync_ms_max"] <= g["fsync_ms_total"]
    out = list(LogReader(tmp_path / "s.mcap").iter_batches())
    assert len(out) == len(batches) and all(map(same_batch, batches, out))


def test_period_zero_never_syncs(tmp_path: Path) -> None:
    cfg = RecorderConfig(chunk_size_bytes=64 * 1024, flush_period_s=0.05, fsync_period_s=0.0)
    rec = McapRecorder(tmp_path / "s.mcap", cfg, SENSOR, INFO)
    batches = make_batches(30, 2000, seed=1)
    _fly(rec, batches, 0.01)
    g = rec.stats.gauges
    assert g["fsyncs"] == 0 and g["fsync_ms_total"] == 0  # not even at close
    assert LogReader(tmp_path / "s.mcap").summary().events == sum(len(b) for b in batches)


def test_each_file_is_synced_once_as_it_is_finished(tmp_path: Path) -> None:
    # GIVEN a rotating log whose period never comes during the run
    cfg = RecorderConfig(chunk_size_bytes=64 * 1024, rotate_bytes=200_000,
                         fsync_period_s=60.0)
    rec = McapRecorder(tmp_path / "run.mcap", cfg, SENSOR, INFO, block_when_full=True)
    batches = make_batches(40, 8000, seed=4)
    _fly(rec, batches, 0.0)
    # THEN every file was synced when finished: at each rotation before the next file
    # started, and the last at close
    assert len(rec.paths) >= 3
    assert rec.stats.gauges["fsyncs"] == len(rec.paths)
    assert LogReader(tmp_path / "run.mcap").summary().events == sum(len(b) for b in batches)


def test_a_sync_the_disk_refuses_stops_logging_like_a_failed_write(tmp_path: Path) -> None:
    # GIVEN a card that takes writes but refuses to sync once ~150 kB are written
    path = tmp_path / "s.mcap"
    cfg = RecorderConfig(chunk_size_bytes=64 * 1024, flush_period_s=0.05, fsync_period_s=0.05)
    rec = McapRecorder(path, cfg, SENSOR, INFO, _open=lambda p: SyncFails(p, 150_000))
    batches = make_batches(40, 6000, seed=9)
    polls = []
    for i, b in enumerate(batches):  # the loop: never raises
        rec.write_batch(b)
        polls.append(rec.poll_failure())
        time.sleep(0.01)
        if i == len(batches) // 2:  # ~300 kB handed over: a periodic sync has failed
            deadline = time.monotonic() + 5.0
            while not rec.failed and time.monotonic() < deadline:
                time.sleep(0.01)
    rec.close()
    polls.append(rec.poll_failure())
    # THEN logging stopped cleanly, reported once, the file named (before: never synced,
    # the log went on as if the data were safe)
    assert rec.state is RecorderState.FAILED
    assert rec.error is not None and "Invalid argument" in rec.error and str(path) in rec.error
    assert [p for p in polls if p is not None] == [rec.error]
    # and every event is in the file or counted as dropped, the file a readable prefix
    lost = rec.stats.dropped["recorder_failed_events"]
    assert lost > 0 and rec.stats.events_out + lost == sum(len(b) for b in batches)
    r = LogReader(path, strict=False)
    out = list(r.iter_batches())
    assert 0 < len(out) < len(batches) and all(map(same_batch, batches, out))
    assert sum(len(b) for b in out) == rec.stats.events_out
    assert not r.complete and r.damage is not None


def test_a_sync_refused_at_close_is_reported(tmp_path: Path) -> None:
    # GIVEN a card that refuses every sync, and no sync due before the end
    path = tmp_path / "s.mcap"
    cfg = RecorderConfig(fsync_period_s=60.0)
    rec = McapRecorder(path, cfg, SENSOR, INFO, _open=lambda p: SyncFails(p, 0))
    batches = make_batches(5, 2000, seed=2)
    _fly(rec, batches, 0.0)
    # THEN the closing sync's failure is the recorder's error: the log may not be on the card
    assert rec.state is RecorderState.FAILED and rec.poll_failure() == rec.error
    assert rec.error is not None and "Invalid argument" in rec.error
    assert rec.stats.events_out == sum(len(b) for b in batches)  # all of it reached the file


def test_a_slow_sync_does_not_hold_the_writer(tmp_path: Path,
                                              monkeypatch: pytest.MonkeyPatch) -> None:
    # GIVEN a card whose every sync takes 0.5 s (a real sync, made slow), a sync due every
    # 0.25 s, and a queue that holds only ~0.1 s of records
    real_sync = _segment._fdatasync

    def slow_sync(fd: int) -> None:
        time.sleep(0.5)
        real_sync(fd)

    monkeypatch.setattr(_segment, "_fdatasync", slow_sync)
    path = tmp_path / "s.mcap"
    cfg = RecorderConfig(chunk_size_bytes=64 * 1024, queue_max_items=10, fsync_period_s=0.25)
    rec = McapRecorder(path, cfg, SENSOR, INFO)
    # WHEN records come steadily for ~1.5 s
    batches = make_batches(150, 1000, seed=5)
    _fly(rec, batches, 0.01)
    # THEN none was dropped (before: the writer thread synced, the queue filled and ~0.4 s
    # of records per sync were dropped as queue_full_*), and the syncs happened meanwhile
    assert not rec.stats.dropped, rec.stats.dropped
    g = rec.stats.gauges
    assert g["fsyncs"] >= 3 and g["fsync_ms_max"] >= 500, g
    assert rec.state is RecorderState.CLOSED
    out = list(LogReader(path).iter_batches())
    assert len(out) == len(batches) and all(map(same_batch, batches, out))
