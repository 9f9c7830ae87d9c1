"""The counters of one read of a file (``sidecar.READ_COUNTERS``: its IMU samples, those past
its last event) describe that read, not the recording: ``payload convert`` does not write
them with the output's recording info, and a reader does not take them from a sidecar. Before,
the converted file's every read reported the conversion's drops as its own, before reading
anything."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from payload.convert import convert
from payload.records import RecordingInfo, TruthSample
from payload.sources.registry import open_file
from payload.sources.sidecar import READ_COUNTERS, sidecar_path, write_sidecar


def _dvs_word(x: int, y: int, p: int) -> int:
    """An AEDAT 2.0 DAVIS240C polarity event (the chip's flipped axes)."""
    return ((179 - y) << 22) | ((239 - x) << 12) | (p << 11)


def _imu_words(t_us: int) -> list[tuple[int, int]]:
    """One DAVIS IMU sample: seven words (ax ay az temp gx gy gz), 1 g on z at 8 g."""
    raw = [0, 0, 4096, 340, 0, 0, 0]
    return [((1 << 31) | (k << 28) | ((v & 0xFFFF) << 12) | 0xC00, t_us)
            for k, v in enumerate(raw)]


def _aedat2_with_imu_past_the_end(path: Path) -> None:
    """Events at 100, 300, 600 µs; IMU samples at 200, then 700 and 800 (past the last
    event: the read drops and counts them); a sidecar with truth, so convert writes one."""
    recs = [(_dvs_word(1, 2, 1), 100), *_imu_words(200), (_dvs_word(3, 4, 0), 300),
            (_dvs_word(5, 6, 1), 600), *_imu_words(700), *_imu_words(800)]
    header = b"#!AER-DAT2.0\r\n# AEChip: eu.seebetter.ini.chips.davis.DAVIS240C\r\n"
    path.write_bytes(header + np.array(recs, dtype=[("a", ">u4"), ("t", ">i4")]).tobytes())
    write_sidecar(sidecar_path(path), RecordingInfo("file", "DAVIS240C", 240, 180),
                  [TruthSample(t, ()) for t in (100, 500)], [])


def test_a_converted_file_reports_only_what_its_own_read_drops(tmp_path: Path) -> None:
    # GIVEN an input whose read drops 2 IMU samples past its last event
    src_path = tmp_path / "in.aedat"
    _aedat2_with_imu_past_the_end(src_path)
    with open_file(src_path) as src:
        list(src)
        assert src.snapshot()["dropped"] == {"imu_after_last_event": 2}
    # WHEN it is converted to a format without IMU (its truth goes to the sidecar)
    out = tmp_path / "out.txt"
    r = convert(str(src_path), out)
    assert r.events == 3 and r.imu_samples == 1
    # THEN the sidecar holds the recording's info without the conversion's read counters
    doc = json.loads(sidecar_path(out).read_text())
    assert not READ_COUNTERS & set(doc["info"]["extra"]), doc["info"]["extra"]
    # and the output, opened, reports no drop before it is read (before: the conversion's
    # imu_after_last_event 2), nor after (it has no IMU; its truth ends before its last event)
    with open_file(out) as conv:
        assert conv.snapshot()["dropped"] == {}
        assert not READ_COUNTERS & set(conv.info.extra)
        batches = list(conv)
        assert [s.t_us for b in batches for s in b.truth] == [100, 500]
        assert conv.snapshot()["dropped"] == {}
        assert "imu_samples" not in conv.snapshot()["gauges"]


def test_a_sidecar_written_with_read_counters_lends_them_to_no_read(tmp_path: Path) -> None:
    # GIVEN a text file whose sidecar (written before the counters were left out) holds
    # an earlier read's imu_after_last_event 7 and truth past the file's last event
    path = tmp_path / "events.txt"
    path.write_text("# width 346 height 260\n" + "".join(f"{t} 1 2 1\n" for t in range(100, 105)))
    write_sidecar(sidecar_path(path), RecordingInfo("file", "test", 346, 260),
                  [TruthSample(t, ()) for t in (100, 110)], [])
    doc = json.loads(sidecar_path(path).read_text())
    doc["info"]["extra"].update(imu_samples=40, imu_after_last_event=7,
                                truth_after_last_event=3, aedat_version="2.0")
    sidecar_path(path).write_text(json.dumps(doc))
    src = open_file(path)
    # THEN a fresh read reports none of them before reading (before: imu_after_last_event 7)
    assert src.snapshot()["dropped"] == {}
    assert not READ_COUNTERS & set(src.info.extra)
    assert src.info.extra["aedat_version"] == "2.0"  # the rest of the info is kept
    # and after reading, only what this read dropped
    list(src)
    assert src.snapshot()["dropped"] == {"truth_after_last_event": 1}


def test_a_second_read_does_not_report_the_first_reads_imu_drops(tmp_path: Path) -> None:
    # GIVEN a source object read once (it dropped 2 IMU samples past its last event)
    path = tmp_path / "in.aedat"
    _aedat2_with_imu_past_the_end(path)
    with open_file(path) as src:
        list(src)
        assert src.snapshot()["dropped"]["imu_after_last_event"] == 2
        # WHEN it is read again THEN, before that read reaches the end, nothing is dropped yet
        it = iter(src)
        next(it)
        assert "imu_after_last_event" not in src.snapshot()["dropped"]
        # AND at the end the new read counts its own drops
        list(it)
        assert src.snapshot()["dropped"]["imu_after_last_event"] == 2
