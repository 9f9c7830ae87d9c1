"""The run's last ``/stats`` record and ``summary.stages``: the final counts of the whole run,
taken after the sinks closed (the frame worker renders the last, partial frame at close)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from payload.config import load_config
from payload.events import EVENT_DTYPE, EventBatch, Sensor
from payload.recording import channels as ch
from payload.recording.reader import LogReader
from payload.records import RecordingInfo
from payload.runner import run
from payload.sources.base import SourceBase


def _stage(stages: list[dict[str, Any]], name: str) -> dict[str, Any]:
    return next(s for s in stages if s["stage"] == name)


def test_the_last_stats_record_counts_the_last_partial_frame(tmp_path: Path) -> None:
    # GIVEN a 0.25 s simulated flight with event frames (33.3 ms): 7 whole frames and the
    # last 17 ms in a partial one, which the frame worker renders when the sinks close
    out = tmp_path / "f.mcap"
    cfg = load_config(None, ["sim.duration_s=0.25", "sim.seed=3", "zenoh.enabled=false",
                             "mavlink.enabled=false", "recorder.record_events=false"])
    summary = run(cfg, out)
    reader = LogReader(out)
    n_frames = sum(1 for _ in reader.iter_messages({ch.FRAME_TOPIC}))
    assert n_frames == 8
    last = list(reader.iter_stats())[-1]
    # THEN the run's last counts hold every frame logged (before: taken before the sinks
    # closed, they missed the last frame: 7 of 8) ...
    for stages in (last["stages"], summary.stages):
        assert _stage(stages, "frames")["gauges"]["frames"] == n_frames
        worker = _stage(stages, "frame_worker")  # every package queued was rendered
        assert worker["events_out"] == worker["events_in"] > 0
    # ... and, like every periodic record, the recorder's counters (before: left out)
    assert _stage(last["stages"], "recorder")["events_in"] == summary.events_processed


class _Source(SourceBase):
    """Events over [1 ms, 32.254 ms): one slice."""

    def __init__(self) -> None:
        self._sensor = Sensor(346, 260, "fake")
        self._info = RecordingInfo("file", "fake", 346, 260)

    def __iter__(self):  # type: ignore[no-untyped-def]
        rng = np.random.default_rng(1)
        ev = np.zeros(500, EVENT_DTYPE)
        ev["t"] = np.sort(rng.integers(1_000, 32_254, len(ev)))
        ev["x"], ev["y"] = rng.integers(0, 346, len(ev)), rng.integers(0, 260, len(ev))
        yield EventBatch(ev, self._sensor, 1_000, 32_254)


def test_the_last_stats_record_is_at_the_end_of_the_stream(tmp_path: Path) -> None:
    out = tmp_path / "s.mcap"
    cfg = load_config(None, ["zenoh.enabled=false", "mavlink.enabled=false",
                             "frames.enabled=false"])
    run(cfg, out, source=_Source())
    # THEN at the stream's end (before: t_first + stream_s * 1e6 through a float,
    # truncated: 32_253, a microsecond before the last package)
    assert list(LogReader(out).iter_stats())[-1]["t_us"] == 32_254


def test_the_last_counts_hold_what_the_links_count_as_they_close(tmp_path: Path) -> None:
    import socket

    # GIVEN a MAVLink link where no autopilot ever answers (system id to be learnt from its
    # heartbeat): every alert waits for it and is counted as unsent when the link closes
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1", 0))  # a port nobody else sends to; this test never answers
        port = sock.getsockname()[1]
        out = tmp_path / "m.mcap"
        cfg = load_config(None, ["sim.duration_s=0.8", "sim.seed=1", "zenoh.enabled=false",
                                 "mavlink.enabled=true", "mavlink.system_id=0",
                                 f"mavlink.connection=udpout:127.0.0.1:{port}",
                                 "packaging.mode=fixed", "recorder.record_events=false"])
        summary = run(cfg, out)
    assert summary.alerts  # the intruder (fixed packages: the same on any machine)
    last = list(LogReader(out).iter_stats())[-1]
    # THEN the summary's stages and the last /stats record count them (before: taken before
    # the link closed, neither did, while the summary's MAVLink line did)
    want = {"statustext_unsent": len(summary.alerts)}
    assert f"dropped {want}" in summary.publish["mavlink"]
    for stages in (last["stages"], summary.stages):
        assert _stage(stages, "mavlink")["dropped"] == want
