"""Logs cut by a crash or damaged on disk: every complete chunk is read, then a clear error."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
from mcap.exceptions import McapError
from mcap.reader import make_reader

from payload.config.schema import RecorderConfig
from payload.errors import CorruptFileError
from payload.events import EventBatch
from payload.recording import LogReader, McapRecorder, recover
from payload.recording import channels as ch
from tests.conftest import REPO_ROOT
from tests.recording._helpers import INFO, SENSOR, make_batches, same_batch

CFG = RecorderConfig(chunk_size_bytes=64 * 1024)


@pytest.fixture(scope="module")
def log(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list[EventBatch]]:
    path = tmp_path_factory.mktemp("log") / "full.mcap"
    batches = make_batches(40, 6000, seed=11)
    with McapRecorder(path, CFG, SENSOR, INFO) as rec:
        for b in batches:
            rec.write_batch(b)
    return path, batches


def _chunk_ends(path: Path) -> dict[int, int]:
    with open(path, "rb") as fh:
        summary = make_reader(fh).get_summary()
    assert summary is not None
    return {c.chunk_start_offset: c.chunk_start_offset + c.chunk_length
            for c in summary.chunk_indexes}


def _read_until_error(path: Path) -> tuple[list[EventBatch], CorruptFileError | None]:
    out: list[EventBatch] = []
    try:
        for b in LogReader(path).iter_batches():
            out.append(b)
    except CorruptFileError as exc:
        return out, exc
    return out, None


@pytest.mark.parametrize("fraction", [0.2, 0.45, 0.5, 0.77, 0.999])


def test_cut_log_yields_every_complete_chunk_then_names_the_offset(
        tmp_path: Path, log: tuple[Path, list[EventBatch]], fraction: float) -> None:
    path, batches = log
    data = path.read_bytes()
    cut = int(len(data) * fraction)
    cut_path = tmp_path / "cut.mcap"
    cut_path.write_bytes(data[:cut])
    ends = _chunk_ends(path)
    expected = sum(1 for m in LogReader(path).iter_messages({ch.EVENTS_TOPIC})
                   if ends[m.offset] <= cut)
    out, err = _read_until_error(cut_path)
    assert len(out) == expected > 0
    assert all(same_batch(a, b) for a, b in zip(batches, out, strict=False))
    assert err is not None and err.path == str(cut_path)
    assert err.offset <= cut and err.offset >= max(e for e in ends.values() if e <= cut)
    assert f"at byte {err.offset}" in str(err)


def test_non_strict_reader_keeps_the_damage(tmp_path: Path, log: tuple[Path, list]) -> None:
    path, batches = log
    cut_path = tmp_path / "cut.mcap"
    cut_path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    r = LogReader(cut_path, strict=False)
    out = list(r.iter_batches())
    assert 0 < len(out) < len(batches) and r.damage is not None
    s = r.summary()
    assert not s.complete and s.damage is not None and "truncated" in s.damage


def test_cut_inside_the_metadata_is_a_clear_error(tmp_path: Path, log: tuple[Path, list]) -> None:
    path, _ = log
    p = tmp_path / "head.mcap"
    p.write_bytes(path.read_bytes()[:60])
    with pytest.raises(CorruptFileError, match=r"no .uas_payload\.recording. metadata"):
        LogReader(p)
    p.write_bytes(b"not an mcap file at all")
    with pytest.raises(CorruptFileError, match="bad magic") as ei:
        LogReader(p)
    assert ei.value.offset == 0


def test_corrupted_chunk_stops_at_its_offset(tmp_path: Path, log: tuple[Path, list]) -> None:
    path, batches = log
    data = bytearray(path.read_bytes())
    starts = sorted(_chunk_ends(path))
    bad = starts[2]
    data[bad + 200: bad + 240] = bytes(40)  # inside the compressed payload
    p = tmp_path / "bad.mcap"
    p.write_bytes(bytes(data))
    out, err = _read_until_error(p)
    assert err is not None and err.offset == bad and "unreadable record" in err.reason
    n_before = sum(1 for m in LogReader(path).iter_messages({ch.EVENTS_TOPIC}) if m.offset < bad)
    assert len(out) == n_before
    assert all(same_batch(a, b) for a, b in zip(batches, out, strict=False))


def test_recover_writes_a_valid_log_of_the_prefix(tmp_path: Path, log: tuple[Path, list]) -> None:
    path, batches = log
    cut_path = tmp_path / "cut.mcap"
    cut_path.write_bytes(path.read_bytes()[: int(path.stat().st_size * 0.6)])
    prefix, err = _read_until_error(cut_path)
    assert err is not None
    fixed = tmp_path / "fixed.mcap"
    report = recover(cut_path, fixed)
    assert report.was_damaged and report.damage_offset == err.offset
    assert report.events == sum(len(b) for b in prefix)
    r = LogReader(fixed, strict=True)
    out = list(r.iter_batches())
    assert r.complete and len(out) == len(prefix)
    assert all(same_batch(a, b) for a, b in zip(prefix, out, strict=True))
    assert r.info == INFO
    with open(fixed, "rb") as fh:  # the stock reader, which needs a footer, reads it too
        assert make_reader(fh).get_summary() is not None
    report2 = recover(path, tmp_path / "again.mcap")
    assert not report2.was_damaged and report2.events == sum(len(b) for b in batches)


@pytest.mark.parametrize("cut", [1, 4, 8])


def test_a_log_cut_in_its_closing_magic_is_damaged_not_complete(
        tmp_path: Path, log: tuple[Path, list], cut: int) -> None:
    # GIVEN a finished log whose last bytes never reached the disk (the closing magic is
    # the last write of the final flush): every record is there, but the stock reader
    # refuses the file
    path, batches = log
    data = path.read_bytes()
    cut_path = tmp_path / "nomagic.mcap"
    cut_path.write_bytes(data[:-cut])
    with open(cut_path, "rb") as fh, pytest.raises(McapError):
        make_reader(fh).get_summary()
    # THEN every batch reads, then the damage at the magic (before: complete, no damage)
    out, err = _read_until_error(cut_path)
    assert len(out) == len(batches) and all(map(same_batch, batches, out))
    assert err is not None and err.offset == len(data) - 8 and "closing magic" in err.reason
    s = LogReader(cut_path, strict=False).summary()
    assert not s.complete and s.events == sum(len(b) for b in batches)
    # and recover says so and keeps everything
    report = recover(cut_path, tmp_path / "fixed.mcap")
    assert report.was_damaged and report.damage_offset == len(data) - 8
    assert report.events == sum(len(b) for b in batches)
    assert LogReader(tmp_path / "fixed.mcap").summary().complete

_CHILD = textwrap.dedent("""
    import sys, time
    from payload.config.schema import RecorderConfig
    from payload.recording import McapRecorder
    from tests.recording._helpers import INFO, SENSOR, make_batches
    rec = McapRecorder(sys.argv[1], RecorderConfig(chunk_size_bytes=64 * 1024), SENSOR, INFO)
    for b in make_batches(600, 6000, seed=5):
        rec.write_batch(b)
        time.sleep(0.005)
    time.sleep(60)  # never closes: the parent kills it first
""")


def test_log_of_a_process_killed_with_sigkill_is_readable(tmp_path: Path) -> None:
    path = tmp_path / "killed.mcap"
    env = {**os.environ, "PYTHONPATH": str(REPO_ROOT)}
    proc = subprocess.Popen([sys.executable, "-c", _CHILD, str(path)], cwd=REPO_ROOT, env=env)
    try:
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and (not path.exists() or path.stat().st_size < 400_000):
            assert proc.poll() is None, "writer child exited early"
            time.sleep(0.01)
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    assert proc.returncode == -signal.SIGKILL
    out, err = _read_until_error(path)
    assert err is not None and err.path == str(path)
    assert len(out) > 10
    expected = make_batches(600, 6000, seed=5)
    assert all(same_batch(a, b) for a, b in zip(expected, out, strict=False))
    report = recover(path, tmp_path / "fixed.mcap")
    assert len(list(LogReader(tmp_path / "fixed.mcap").iter_batches())) == len(out)
    assert report.damage_offset == err.offset


def test_damaged_recording_metadata_is_damage_naming_the_file(tmp_path: Path,
                                                              log: tuple[Path, list]) -> None:
    # GIVEN a log whose recording metadata (no CRC guards it) has one byte overwritten
    # inside its JSON
    path, _ = log
    data = bytearray(path.read_bytes())
    at = data.index(b'"sensor_name"')
    data[at] = ord("#")
    bad = tmp_path / "badmeta.mcap"
    bad.write_bytes(bytes(data))
    # THEN opening it is a CorruptFileError naming the file (before: json's own error)
    with pytest.raises(CorruptFileError, match="badmeta.mcap") as ei:
        LogReader(bad)
    assert "metadata" in ei.value.reason
