"""Other MCAP implementations read the payload's logs and agree with ``LogReader``.

1. The Rust ``mcap`` crate (``tests/mcap_rs_check``, built here with cargo, offline when the
   crates are already fetched): chunk, data-section and summary CRCs, per-channel counts by a
   linear read, by the chunk indexes and in the Statistics record.
2. The mcap Python reader with CRC validation on, both its seeking (index) and its
   non-seeking (linear) reader.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import NonSeekingReader, SeekingReader

from payload.config.schema import RecorderConfig
from payload.recording import LogReader, McapRecorder, recover
from payload.recording import channels as ch
from payload.track import GeoFix, Track, TrackStatus
from tests.recording._helpers import SENSOR, make_batches
from tests.recording.test_foxglove import INFO_GEO

CRATE = Path(__file__).resolve().parents[1] / "mcap_rs_check"
EYE4 = ((1.0, 0.0, 0.0, 0.0), (0.0, 1.0, 0.0, 0.0), (0.0, 0.0, 1.0, 0.0), (0.0, 0.0, 0.0, 1.0))


def _cargo() -> str | None:
    found = shutil.which("cargo")
    home = Path.home() / ".cargo" / "bin" / "cargo"
    return found or (str(home) if home.exists() else None)


@pytest.fixture(scope="module")
def mcap_rs_check() -> Path:
    """The checker binary; the build (about 1.5 min the first time) is cached in target/."""
    cargo = _cargo()
    if cargo is None:
        pytest.skip("cargo is not installed: the Rust reader check cannot run")
    exe = CRATE / "target" / "release" / "mcap_rs_check"
    cmd = [cargo, "build", "--release", "--locked", "--quiet", "--manifest-path",
           str(CRATE / "Cargo.toml")]
    env = dict(os.environ, CARGO_TERM_COLOR="never")
    res = subprocess.run([*cmd, "--offline"], capture_output=True, text=True, env=env,
                         timeout=900)
    if res.returncode != 0:  # crates not fetched yet: fetch them from crates.io
        res = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=900)
    assert res.returncode == 0, f"cargo build failed:\n{res.stderr[-3000:]}"
    return exe


def _rust(exe: Path, *files: Path) -> tuple[int, list[dict]]:
    res = subprocess.run([str(exe), *map(str, files)], capture_output=True, text=True,
                         timeout=120)
    assert res.returncode in (0, 1), res.stderr
    return res.returncode, [json.loads(line) for line in res.stdout.splitlines()]


def _full_log(tmp_path: Path) -> list[Path]:
    """A rotated log with every channel kind the payload writes."""
    cfg = RecorderConfig(chunk_size_bytes=64 * 1024, rotate_bytes=150_000)
    img = np.zeros((260, 346, 3), np.uint8)
    geo = GeoFix(37.41, -6.0, 3.0, 2.5)
    with McapRecorder(tmp_path / "full.mcap", cfg, SENSOR, INFO_GEO,
                      block_when_full=True) as rec:
        for i, b in enumerate(make_batches(30, 6000, seed=11)):
            rec.write_batch(b)
            tr = Track(1, b.t_end_us, (20.0, 30.0, 1.0, 0.0), EYE4, (15.0, 25.0, 25.0, 35.0),
                       TrackStatus.CONFIRMED, 5, 100_000, geo=geo)
            img[:, :] = i
            rec.write_frame(b.t_end_us, img)
            rec.write_annotations(b.t_end_us, [], [tr], b.truth[0] if b.truth else None)
            rec.write_track_locations(b.t_end_us, [tr])
            rec.write_json(ch.MAVLINK_IN_TOPIC, "uas_payload.MavlinkMessage", b.t_end_us,
                           {"name": "GLOBAL_POSITION_INT"})
            rec.write_stats([{"stage": "x", "events_in": i}], 0.0)
    return rec.paths


def _python_counts(path: Path) -> Counter[str]:
    return Counter(m.topic for m in LogReader(path, follow_segments=False).iter_messages())


def test_rust_reader_validates_the_log_and_agrees_on_counts(mcap_rs_check: Path,
                                                            tmp_path: Path) -> None:
    paths = _full_log(tmp_path)
    assert len(paths) >= 2
    rc, reports = _rust(mcap_rs_check, *paths)
    assert rc == 0, [r["errors"] for r in reports]
    for p, rep in zip(paths, reports, strict=True):
        assert rep["ok"] and rep["errors"] == []
        assert Counter(rep["messages"]) == _python_counts(p)
        assert rep["indexed_messages"] == rep["messages"]
        assert rep["chunks"] == LogReader(p, follow_segments=False).summary().chunks
        assert rep["schemas"][ch.FRAME_TOPIC] == "foxglove.CompressedImage (jsonschema)"
        assert rep["schemas"][ch.ANNOTATIONS_TOPIC] == "foxglove.ImageAnnotations (jsonschema)"
        assert rep["message_encodings"][ch.EVENTS_TOPIC] == ch.EVENTS_ENCODING
        assert {ch.META_CONFIG, ch.META_RECORDING, ch.META_SEGMENT} <= set(rep["metadata"])
    total = Counter[str]()
    for rep in reports:
        total.update(rep["messages"])
    assert total[ch.FRAME_TOPIC] == 30 and total[ch.TARGETS_LOCATION_TOPIC] == 30


def test_rust_reader_catches_a_flipped_byte(mcap_rs_check: Path, tmp_path: Path) -> None:
    paths = _full_log(tmp_path)
    data = bytearray(paths[0].read_bytes())
    bad_chunk = tmp_path / "bad_chunk.mcap"
    i = data.index(b"lz4") + 200  # inside the first chunk's compressed records
    data[i] ^= 0xFF
    bad_chunk.write_bytes(bytes(data))
    rc, (rep,) = _rust(mcap_rs_check, bad_chunk)
    assert rc == 1 and not rep["ok"] and rep["errors"]

    data = bytearray(paths[0].read_bytes())
    j = data.index(b"sim")  # the recording metadata, outside any chunk
    data[j] = ord("S")
    bad_meta = tmp_path / "bad_meta.mcap"
    bad_meta.write_bytes(bytes(data))
    rc, (rep,) = _rust(mcap_rs_check, bad_meta)
    assert rc == 1 and any("crc" in e.lower() for e in rep["errors"]), rep["errors"]


def test_rust_reader_accepts_a_recovered_log(mcap_rs_check: Path, tmp_path: Path) -> None:
    paths = _full_log(tmp_path)
    cut = tmp_path / "cut.mcap"
    data = paths[0].read_bytes()
    cut.write_bytes(data[: int(len(data) * 0.7)])
    rep_py = recover(cut, tmp_path / "fixed.mcap")
    rc, (rep,) = _rust(mcap_rs_check, tmp_path / "fixed.mcap")
    assert rc == 0 and rep["errors"] == []
    assert sum(rep["messages"].values()) == rep_py.messages
    assert Counter(rep["messages"]) == Counter(rep_py.topics)


def test_python_mcap_readers_with_crc_validation_agree(tmp_path: Path) -> None:
    paths = _full_log(tmp_path)
    for p in paths:
        expected = _python_counts(p)
        with open(p, "rb") as fh:
            linear = Counter(c.topic for _, c, _ in
                             NonSeekingReader(fh, validate_crcs=True).iter_messages())
        with open(p, "rb") as fh:
            reader = SeekingReader(fh, validate_crcs=True)
            indexed = Counter(c.topic for _, c, _ in reader.iter_messages())
            summary = reader.get_summary()
        assert linear == indexed == expected
        assert summary is not None and summary.statistics is not None
        assert summary.statistics.message_count == sum(expected.values())
        by_topic = {summary.channels[cid].topic: n
                    for cid, n in summary.statistics.channel_message_counts.items() if n}
        assert by_topic == dict(expected)
