"""A payload log behind the Source protocol: ``open_file`` replays it, ``write_file`` converts."""

from __future__ import annotations

from pathlib import Path

import pytest

from payload.config.schema import RecorderConfig
from payload.errors import CorruptFileError
from payload.recording import McapRecorder
from payload.sources.registry import detect_format, open_file, write_file
from tests.recording._helpers import INFO, SENSOR, make_batches, same_batch


def test_open_file_replays_a_log_with_truth(tmp_path: Path) -> None:
    batches = make_batches(12, 3000, seed=8)
    path = tmp_path / "flight.mcap"
    with McapRecorder(path, RecorderConfig(), SENSOR, INFO) as rec:
        for b in batches:
            rec.write_batch(b)
    assert detect_format(path).name == "mcap"
    with open_file(path) as src:  # type: ignore[attr-defined]
        assert src.sensor == SENSOR
        assert src.info.has_truth and src.info.extra["recorded_source_kind"] == "test"
        out = list(src)
    assert len(out) == 12 and all(same_batch(a, b) for a, b in zip(batches, out, strict=True))


def test_convert_to_mcap_never_drops_and_reads_back(tmp_path: Path) -> None:
    batches = make_batches(300, 2000, seed=1)  # far more items than the default queue holds
    path = tmp_path / "conv.mcap"
    assert write_file(path, batches, SENSOR, INFO) == sum(len(b) for b in batches)
    out = list(open_file(path))
    assert len(out) == 300 and all(same_batch(a, b) for a, b in zip(batches, out, strict=True))


def test_cut_log_through_open_file(tmp_path: Path) -> None:
    batches = make_batches(40, 6000, seed=2)
    path = tmp_path / "a.mcap"
    with McapRecorder(path, RecorderConfig(chunk_size_bytes=64 * 1024), SENSOR, INFO) as rec:
        for b in batches:
            rec.write_batch(b)
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    got = []
    with pytest.raises(CorruptFileError, match="truncated record"):
        for b in open_file(path):
            got.append(b)
    assert 0 < len(got) < 40 and all(same_batch(a, b) for a, b in zip(batches, got, strict=False))


def test_a_log_joined_from_two_flights_is_refused_at_the_step_back(tmp_path: Path) -> None:
    # GIVEN a log whose second half restarts stream time (two flights written as one)
    first = make_batches(10, 2000, seed=3)
    second = make_batches(5, 2000, seed=4)  # 0 .. 50 ms again
    path = tmp_path / "joined.mcap"
    with McapRecorder(path, RecorderConfig(), SENSOR, INFO) as rec:
        for b in [*first, *second]:
            rec.write_batch(b)
    # THEN the replay yields the first flight whole, then names the step back
    got = []
    with pytest.raises(CorruptFileError, match="timestamp reset or two recordings joined"):
        for b in open_file(path):
            got.append(b)
    assert len(got) == 10 and all(same_batch(a, b) for a, b in zip(first, got, strict=True))


def test_a_log_with_a_long_pause_replays_across_it(tmp_path: Path) -> None:
    # a live camera's log may pause for minutes (unplugged, re-opened): no gap limit here
    batches = make_batches(4, 1000, seed=5)
    late = [b.__class__(b.events.copy(), b.sensor, b.t_begin_us + 600_000_000,
                        b.t_end_us + 600_000_000) for b in make_batches(2, 1000, seed=6)]
    for b in late:
        b.events["t"] += 600_000_000
    path = tmp_path / "pause.mcap"
    with McapRecorder(path, RecorderConfig(), SENSOR, INFO) as rec:
        for b in [*batches, *late]:
            rec.write_batch(b)
    assert sum(len(b) for b in open_file(path)) == sum(len(b) for b in [*batches, *late])
