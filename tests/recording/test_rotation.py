"""Rotation by size and by stream time; each file is a complete log; LogReader reads the set."""

from __future__ import annotations

import shutil
import time
from pathlib import Path

import pytest

from payload.config.schema import RecorderConfig
from payload.errors import ConfigError, CorruptFileError
from payload.evaluation.cli import _flights
from payload.recording import LogReader, McapRecorder, recover, writer
from payload.recording import channels as ch
from payload.recording.reader import _segment_meta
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
    ids: set[str] = set()  # one log id, in every file of the log
    for i, p in enumerate(rec.paths):
        r = LogReader(p, follow_segments=False)  # each file opens alone, with the metadata
        s = r.summary()
        assert s.complete and s.messages[ch.EVENTS_TOPIC] > 0
        assert r.sensor == SENSOR and r.info == INFO
        seg = r.metadata[ch.META_SEGMENT]
        assert {"index": seg["index"], "stem": seg["stem"]} == {"index": str(i), "stem": "flight"}
        ids.add(seg["log_id"])
        # a file ends at most one chunk (plus one batch and the summary) past the limit
        assert p.stat().st_size < cfg.rotate_bytes + cfg.chunk_size_bytes + 200_000
    assert len(ids) == 1 and len(ids.pop()) == 16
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


def test_a_foreign_or_missing_next_file_ends_the_set(tmp_path: Path) -> None:
    path = tmp_path / "a.mcap"
    _, rec = _record(path, RecorderConfig(chunk_size_bytes=64 * 1024, rotate_bytes=200_000))
    n = len(rec.paths)
    other = tmp_path / "b.mcap"
    _record(other, RecorderConfig(), n=2)
    shutil.copy(other, tmp_path / f"a_{n:03d}.mcap")  # right name, wrong segment metadata
    r = LogReader(path)
    assert r.paths == rec.paths and r.summary().complete
    rec.paths[-1].unlink()  # the last part gone: the set is shorter, with no hole in it
    r = LogReader(path)
    assert r.paths == rec.paths[:-1] and r.summary().complete


def test_a_missing_middle_part_is_damage_naming_it_and_the_parts_not_read(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    # GIVEN a log in several parts whose second is lost (say, copying off the SD card)
    path = tmp_path / "flight.mcap"
    _, rec = _record(path, RecorderConfig(chunk_size_bytes=64 * 1024, rotate_bytes=200_000))
    n = len(rec.paths)
    assert n >= 4
    first = list(LogReader(path, follow_segments=False).iter_batches())
    rec.paths[1].unlink()
    # WHEN the set is read from its first file
    r = LogReader(path, strict=False)
    s = r.summary()
    # THEN it reads up to the hole and says so (before: complete, the later parts unread)
    assert r.paths == [path] and s.events == sum(len(b) for b in first)
    assert not s.complete and r.damage is not None and r.damage.path == str(rec.paths[1])
    assert (f"flight_001.mcap is missing: flight_002.mcap..{rec.paths[-1].name} ({n - 2} files) "
            "of the same log after it not read") in (s.damage or "")
    out: list = []
    with pytest.raises(CorruptFileError, match="flight_001.mcap is missing"):
        for b in LogReader(path).iter_batches():  # strict: the batches, then the error
            out.append(b)
    assert len(out) == len(first) and all(map(same_batch, first, out))
    # and scoring the folder scores the parts past the hole too, saying why
    assert _flights([tmp_path]) == [path, rec.paths[2]]
    err = capsys.readouterr().err
    assert f"{rec.paths[2]} is part 2 of the rotated log {path}, which stops before it" in err
    assert "scored without the start of its flight" in err


@pytest.mark.parametrize("keep", [8, 100])


def test_a_middle_part_cut_before_its_metadata_is_named_cut_not_foreign(
        tmp_path: Path, keep: int) -> None:
    # GIVEN a log in several parts whose second holds only its magic (or a few bytes more)
    path = tmp_path / "flight.mcap"
    _, rec = _record(path, RecorderConfig(chunk_size_bytes=64 * 1024, rotate_bytes=200_000))
    cut = rec.paths[1]
    cut.write_bytes(cut.read_bytes()[:keep])
    # THEN the damage says it is unreadable, where it is cut (before: "belongs to another
    # log", as for a foreign file)
    r = LogReader(path, strict=False)
    s = r.summary()
    assert not s.complete and r.damage is not None and r.damage.path == str(cut)
    assert "flight_001.mcap is unreadable (" in r.damage.reason
    assert "another log" not in r.damage.reason and "flight_002.mcap" in r.damage.reason


def test_parts_left_by_an_earlier_log_at_the_same_path_are_not_read(tmp_path: Path) -> None:
    # GIVEN a log in several parts, then a short one written to the same path
    path = tmp_path / "case.mcap"
    _, old = _record(path, RecorderConfig(chunk_size_bytes=64 * 1024, rotate_bytes=200_000))
    assert len(old.paths) >= 3
    batches, rec = _record(path, RecorderConfig(), n=3, per_batch=100)
    assert rec.paths == [path]
    # THEN reading it gives the new log alone (before: the earlier log's parts followed it)
    r = LogReader(path)
    assert r.paths == [path]
    out = list(r.iter_batches())
    assert len(out) == len(batches) and all(map(same_batch, batches, out))
    s = r.summary()
    assert s.complete and s.damage is None


def test_parts_of_a_log_without_log_ids_are_still_followed(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    assert _segment_meta({ch.META_SEGMENT: {"index": "2", "stem": "x"}}) == (2, "x", "")
    monkeypatch.setattr(writer.secrets, "token_hex", lambda n: "")  # as logs before the id
    path = tmp_path / "old.mcap"
    batches, rec = _record(path, RecorderConfig(chunk_size_bytes=64 * 1024,
                                                rotate_bytes=200_000))
    assert len(rec.paths) >= 3
    assert LogReader(path, follow_segments=False).metadata[ch.META_SEGMENT]["log_id"] == ""
    r = LogReader(path)
    assert r.paths == rec.paths and r.summary().complete
    assert sum(1 for _ in r.iter_batches()) == len(batches)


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
