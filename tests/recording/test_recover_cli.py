"""``payload recover``: what it prints, what it writes, how it fails."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from mcap.reader import make_reader

from payload.cli import main
from payload.config.schema import RecorderConfig
from payload.errors import PayloadError
from payload.recording import LogReader, McapRecorder, recover
from payload.recording.cli import recover_main
from tests.recording._helpers import INFO, SENSOR, make_batches


def _cut_log(tmp_path: Path) -> tuple[Path, int]:
    path = tmp_path / "run.mcap"
    with McapRecorder(path, RecorderConfig(chunk_size_bytes=64 * 1024), SENSOR, INFO) as rec:
        for b in make_batches(30, 6000, seed=3):
            rec.write_batch(b)
    data = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) * 2 // 3])
    return cut, len(data) * 2 // 3


def test_recover_reports_kept_counts_and_the_damage(tmp_path: Path,
                                                    capsys: pytest.CaptureFixture[str]) -> None:
    cut, size = _cut_log(tmp_path)
    out = tmp_path / "fixed.mcap"
    assert main(["recover", str(cut), str(out)]) == 0
    text = capsys.readouterr().out
    s = LogReader(out).summary()
    assert s.complete
    assert f"kept        {sum(s.messages.values()):,} messages ({s.events:,} events)" in text
    assert f"of {size:,}" in text and "truncated record" in text

    assert recover_main([str(cut), str(out), "--json"]) == 2  # out exists: kept
    assert "already exists" in capsys.readouterr().err and LogReader(out).summary().complete
    assert recover_main([str(cut), str(out), "--json", "--force"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["damaged"] and rep["events"] == s.events and rep["topics"] == s.messages
    assert 0 < rep["damage_offset"] < size and rep["t_last_us"] <= s.t_last_us


def test_recover_of_an_intact_log_says_so(tmp_path: Path,
                                          capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "ok.mcap"
    with McapRecorder(path, RecorderConfig(), SENSOR, INFO) as rec:
        rec.write_batch(make_batches(1, 10)[0])
    assert recover_main([str(path), str(tmp_path / "copy.mcap")]) == 0
    assert "damage      none" in capsys.readouterr().out


def test_recover_errors_are_one_line_with_exit_2(tmp_path: Path,
                                                 capsys: pytest.CaptureFixture[str]) -> None:
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not an mcap file at all")
    assert recover_main([str(junk), str(tmp_path / "o.mcap")]) == 2
    assert "bad magic" in capsys.readouterr().err
    cut, _ = _cut_log(tmp_path)
    assert main(["recover", str(cut), str(cut)]) == 2
    assert "must not overwrite" in capsys.readouterr().err
    assert cut.stat().st_size > 0
    # a recovery that fails leaves neither OUT nor its temporary file
    assert recover_main([str(junk), str(tmp_path / "never.mcap")]) == 2
    assert not [p for p in tmp_path.iterdir() if "never" in p.name]


def _topics_and_schemas(path: Path) -> tuple[list[str], list[str]]:
    with open(path, "rb") as fh:
        summary = make_reader(fh).get_summary()
    assert summary is not None
    return (sorted(c.topic for c in summary.channels.values()),
            sorted(s.name for s in summary.schemas.values()))


def test_recover_copies_each_schema_and_channel_once(tmp_path: Path) -> None:
    # GIVEN an intact log: its summary section repeats every schema and channel
    path = tmp_path / "ok.mcap"
    with McapRecorder(path, RecorderConfig(), SENSOR, INFO, block_when_full=True) as rec:
        for b in make_batches(5, 100):
            rec.write_batch(b)
        rec.write_json("/alerts", "uas_payload.Alert", 0, {"i": 1})
    # WHEN it is recovered, and the result recovered again
    once, twice = recover(path, tmp_path / "once.mcap"), recover(tmp_path / "once.mcap",
                                                                   tmp_path / "twice.mcap")
    # THEN each keeps one channel per topic (before: every topic twice, then four times)
    want = _topics_and_schemas(path)
    assert len(set(want[0])) == len(want[0]) == 5
    assert _topics_and_schemas(tmp_path / "once.mcap") == want
    assert _topics_and_schemas(tmp_path / "twice.mcap") == want
    assert once.topics == twice.topics == LogReader(path).summary().messages


def test_recover_called_onto_its_input_refuses_and_keeps_it(tmp_path: Path) -> None:
    # GIVEN a damaged log, given to the library function as its own output (or a link to it)
    cut, size = _cut_log(tmp_path)
    link = tmp_path / "link.mcap"
    link.hardlink_to(cut)
    for dst in (cut, link):
        # THEN it refuses before opening the output (before: truncated the input, 80 bytes)
        with pytest.raises(PayloadError, match="must not overwrite"):
            recover(cut, dst)
        assert cut.stat().st_size == size
    assert recover(cut, tmp_path / "fixed.mcap").was_damaged


def test_an_input_named_as_the_outputs_temporary_file_is_refused_and_kept(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    # GIVEN a damaged log that happens to carry the hidden name `payload recover` writes
    # X.mcap through (a recovery killed half-way leaves one)
    cut, size = _cut_log(tmp_path)
    hidden = cut.rename(tmp_path / ".fixed.recovering.mcap")
    # THEN recovering it to fixed.mcap refuses and keeps it (before: truncated, then deleted)
    assert main(["recover", str(hidden), str(tmp_path / "fixed.mcap")]) == 2
    assert "temporary file" in capsys.readouterr().err
    assert hidden.stat().st_size == size
    assert not (tmp_path / "fixed.mcap").exists()
