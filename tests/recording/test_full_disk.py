"""A real full filesystem (a 1 MiB tmpfs, mounted as root): logging stops cleanly, the run
loop goes on, the failure is polled once, and the first part of the log reads back."""

from __future__ import annotations

import os
import subprocess
from collections.abc import Iterator
from pathlib import Path

import pytest

from payload.config import load_config
from payload.config.schema import RecorderConfig
from payload.recording import LogReader, McapRecorder, RecorderState
from payload.runner import run
from tests.recording._helpers import INFO, SENSOR, make_batches, same_batch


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
