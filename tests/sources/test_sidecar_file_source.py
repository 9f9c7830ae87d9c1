"""A file source with a ground-truth sidecar counts the samples past its last event."""

from __future__ import annotations

from pathlib import Path

from payload.records import RecordingInfo, TruthSample
from payload.sources.registry import open_file
from payload.sources.sidecar import sidecar_path, write_sidecar


def test_a_file_source_reports_its_sidecar_truth_past_the_last_event(tmp_path: Path) -> None:
    # GIVEN events at 100..104 us and a sidecar whose truth goes on to 110 us
    path = tmp_path / "events.txt"
    path.write_text("# width 346 height 260\n" + "".join(f"{t} 1 2 1\n" for t in range(100, 105)))
    info = RecordingInfo("file", "test", 346, 260)
    write_sidecar(sidecar_path(path), info, [TruthSample(t, ()) for t in (90, 102, 105, 110)], [])
    src = open_file(path)
    # WHEN it is read to its end
    batches = list(src)
    # THEN the samples up to the last event are attached and the two past it are counted
    # where the IMU's are: the source's snapshot (the log's /stats, the run summary)
    assert [s.t_us for b in batches for s in b.truth] == [90, 102]
    assert src.snapshot()["dropped"] == {"truth_after_last_event": 2}
    # AND a second read counts afresh
    list(src)
    assert src.snapshot()["dropped"] == {"truth_after_last_event": 2}
