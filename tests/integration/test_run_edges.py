"""``payload run`` at its edges: a second stop signal landing inside a sink's call, a source
failing with an I/O error mid-stream."""

from __future__ import annotations

import os
import signal
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from payload.config import load_config
from payload.events import EVENT_DTYPE, EventBatch
from payload.recording.reader import LogReader
from payload.recording.writer import McapRecorder
from payload.runner import run
from payload.sinks import HEALTH_TOPIC

LINKS_OFF = ["zenoh.enabled=false", "mavlink.enabled=false"]


def _npz(path: Path, n: int = 20_000, span_us: int = 300_000) -> Path:
    rng = np.random.default_rng(4)
    ev = np.zeros(n, EVENT_DTYPE)
    ev["t"] = np.sort(rng.integers(0, span_us, n))
    ev["x"], ev["y"] = rng.integers(0, 346, n), rng.integers(0, 260, n)
    ev["p"] = rng.integers(0, 2, n)
    np.savez(path, events=ev, width=346, height=260)
    return path


def test_a_second_signal_inside_a_sink_stops_the_run_and_fails_no_sink(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    # GIVEN Ctrl-C twice while the loop hands the log its first health report (inside the
    # sinks' guard, which disables a sink that raises)
    write_json = McapRecorder.write_json

    def impatient(self: McapRecorder, topic: str, *a: Any) -> None:
        if topic == HEALTH_TOPIC:
            os.kill(os.getpid(), signal.SIGINT)
            os.kill(os.getpid(), signal.SIGINT)
        write_json(self, topic, *a)

    monkeypatch.setattr(McapRecorder, "write_json", impatient)
    cfg = load_config(None, ["source.kind=file", f"source.path={_npz(tmp_path / 'f.npz')}",
                             "recorder.stats_period_s=0.1", *LINKS_OFF])
    said: list[str] = []
    out = tmp_path / "o.mcap"
    summary = run(cfg, out, echo=said.append)
    # THEN the run stopped there, its log finalised, and no sink is reported failed
    # (before: the guard took the second signal for the recorder sink's own error, disabled
    # it -- no tracks, alerts or health in the log from there on -- and the run went on)
    assert summary.interrupted
    assert "failed" not in summary.publish, summary.publish
    assert not [s for s in said if "failed and is disabled" in s], said
    sinks = next(s for s in summary.stages if s["stage"] == "sinks")
    assert sinks["dropped"] == {}
    assert LogReader(out).summary().complete


class _FailingRead:
    """A file source whose read fails with an I/O error (a failing SD card: EIO) after
    ``ok`` batches."""

    def __init__(self, path: Path, ok: int) -> None:
        from payload.sources.registry import open_file

        self.path = path
        self._src = open_file(path)
        self._ok = ok
        self.sensor, self.info = self._src.sensor, self._src.info

    def __iter__(self) -> Iterator[EventBatch]:
        for i, b in enumerate(self._src):
            if i == self._ok:
                raise OSError(5, "Input/output error")
            yield b

    def close(self) -> None:
        self._src.close()


def test_an_io_error_mid_stream_ends_the_run_with_everything_before_it_logged(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import payload.sources.formats.npz as npz

    # GIVEN a file read in chunks of 2,000 events whose third read fails (EIO)
    monkeypatch.setattr(npz, "CHUNK_EVENTS", 2_000)
    f = _npz(tmp_path / "f.npz")
    cfg = load_config(None, ["source.kind=file", f"source.path={f}", *LINKS_OFF])
    out = tmp_path / "o.mcap"
    summary = run(cfg, out, source=_FailingRead(f, ok=2))
    # THEN the stream ended there, as at a damaged file: the error names the file, and every
    # event read before it went through the pipeline into the log, with the last counters
    # (before: the OSError unwound the loop, the package being filled and the final /stats
    # record were lost, and the error named no file)
    assert summary.source_error is not None
    assert str(f) in str(summary.source_error)
    assert "Input/output error" in str(summary.source_error)
    reader = LogReader(out)
    assert reader.summary().complete
    logged = sum(len(b.events) for b in reader.iter_batches())
    assert 0 < summary.events == summary.events_processed == logged
    last = list(reader.iter_stats())[-1]
    packaging = next(s for s in last["stages"] if s["stage"] == "packaging")
    assert packaging["events_out"] == logged and packaging["gauges"]["pending_events"] == 0
