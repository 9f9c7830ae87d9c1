"""Logs cut by a crash or damaged on disk: every complete chunk is read, then a clear error."""

from __future__ import annotations

import errno
import io
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path
from typing import Any

import pytest
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.reader import make_reader

from payload.config.schema import RecorderConfig
from payload.errors import CorruptFileError
from payload.events import EventBatch
from payload.recording import LogReader, McapRecorder, recover
from payload.recording import channels as ch
from payload.recording import reader as reader_module
from payload.recording._event_codec import decode_header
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


def test_a_log_cut_inside_its_metadata_names_the_cut_and_its_offset(tmp_path: Path) -> None:
    # GIVEN a log cut a few KB in, inside its first metadata record (the resolved config:
    # several KB, written before the recording metadata), as a crash right after start leaves
    path = tmp_path / "run.mcap"
    with McapRecorder(path, CFG, SENSOR, INFO, config_toml="key = 1\n" * 1000):
        pass
    data = path.read_bytes()
    at = 8 + 9 + int.from_bytes(data[9:17], "little")  # the record after the Header
    assert data[at] == Opcode.METADATA
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[:at + 3000])
    # THEN the error names where the file is cut and how (before: byte 8, "not a payload
    # log, or cut before it"), for the reader and for recover alike
    for open_it in (LogReader, lambda p: recover(p, tmp_path / "fixed.mcap")):
        with pytest.raises(CorruptFileError) as ei:
            open_it(cut)
        assert ei.value.path == str(cut) and ei.value.offset == at
        assert "truncated record" in ei.value.reason
        assert "uas_payload.recording" in ei.value.reason


class BadSector(io.FileIO):
    """A real file whose bytes from ``bad_at`` on cannot be read (EIO), as on a failing SD
    card."""

    def __init__(self, path: Path, bad_at: int) -> None:
        super().__init__(path, "rb")
        self.bad_at = bad_at

    def read(self, size: int | None = -1) -> bytes:  # type: ignore[override]
        end = self.tell() + (size if size is not None and size >= 0 else 1 << 62)
        if end > self.bad_at:
            raise OSError(errno.EIO, "Input/output error")
        return super().read(size)

    def readinto(self, b: Any) -> int:  # type: ignore[override]
        if self.tell() + len(b) > self.bad_at:
            raise OSError(errno.EIO, "Input/output error")
        return super().readinto(b)


def test_a_read_error_is_damage_at_its_offset_and_recover_keeps_the_prefix(
        tmp_path: Path, log: tuple[Path, list[EventBatch]],
        monkeypatch: pytest.MonkeyPatch) -> None:
    # GIVEN a log on a card with a bad sector inside its third chunk
    path, _ = log
    bad = tmp_path / "badsector.mcap"
    bad.write_bytes(path.read_bytes())
    chunk = sorted(_chunk_ends(path))[2]
    real_open = open

    def card_open(p: Any, mode: str = "r", *args: Any, **kwargs: Any) -> Any:
        if Path(p) == bad and mode == "rb":
            return BadSector(bad, chunk + 500)
        return real_open(p, mode, *args, **kwargs)

    monkeypatch.setattr(reader_module, "open", card_open, raising=False)
    before = sum(decode_header(m.data)[3] for m in LogReader(path).iter_messages(
        {ch.EVENTS_TOPIC}) if m.offset < chunk)
    # THEN the reader reports damage at the chunk it could not read, after every batch
    # before it (before: a bare OSError, also from summary(), which never raises on damage)
    out, err = _read_until_error(bad)
    assert err is not None and err.path == str(bad) and err.offset == chunk
    assert "Input/output error" in err.reason
    assert sum(len(b) for b in out) == before > 0
    s = LogReader(bad, strict=False).summary()
    assert not s.complete and s.events == before
    # and recover keeps that prefix (before: the OSError, which `payload recover` printed
    # as "cannot write the recovered log", blaming the output, and wrote nothing)
    rep = recover(bad, tmp_path / "fixed.mcap")
    assert rep.was_damaged and rep.damage_offset == chunk and rep.events == before
    assert LogReader(tmp_path / "fixed.mcap").summary().events == before
