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
