"""Sinks used directly, without ``start()``: the event frames are rendered on the calling
thread; the last, partial frame at close as with the frame worker, and a renderer that
raises is a failed sink, not a failed loop."""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from payload.config import PayloadConfig
from payload.events import EVENT_DTYPE, EventBatch, Sensor
from payload.records import RecordingInfo
from payload.sinks import Sinks

SENSOR = Sensor(64, 48, "test")


class _Recorder:
    """What the sinks hand the log, kept."""

    def __init__(self) -> None:
        self.frames: list[int] = []
        self.annotations: list[int] = []
        self.json: list[str] = []

    def write_frame(self, t_us: int, image: Any) -> None:
        self.frames.append(t_us)

    def write_annotations(self, t_us: int, *a: Any, **k: Any) -> None:
        self.annotations.append(t_us)

    def write_json(self, topic: str, schema: str, t_us: int, obj: Any) -> None:
        self.json.append(topic)

    def write_json_deferred(self, topic: str, schema: str, t_us: int, obj: Any) -> None:
        self.json.append(topic)

    def write_location(self, *a: Any, **k: Any) -> None:
        pass


def _sinks(rec: _Recorder) -> Sinks:
    cfg = PayloadConfig()
    cfg = dataclasses.replace(cfg, zenoh=dataclasses.replace(cfg.zenoh, enabled=False),
                              mavlink=dataclasses.replace(cfg.mavlink, enabled=False))
    assert cfg.frames.enabled and cfg.frames.period_us == 33_333
    info = RecordingInfo("sim", SENSOR.name, SENSOR.width_px, SENSOR.height_px)
    return Sinks(cfg, SENSOR, info, rec, "{}")  # type: ignore[arg-type]


def _package(t0: int, t1: int) -> EventBatch:
    ev = np.zeros(200, EVENT_DTYPE)
    ev["t"] = np.linspace(t0, t1 - 1, len(ev)).astype(np.int64)
    ev["x"], ev["y"], ev["p"] = np.arange(len(ev)) % 64, np.arange(len(ev)) % 48, 1
    return EventBatch(ev, SENSOR, t0, t1)


def test_close_renders_the_last_partial_frame() -> None:
    # GIVEN 50 ms of events through unstarted sinks: one whole 33.3 ms frame, 16.7 ms left
    rec = _Recorder()
    sinks = _sinks(rec)
    sinks.on_package(_package(0, 50_000), [], [], [])
    assert rec.frames == [33_333]
    sinks.close()
    # THEN closing logs the partial frame [33_333, 50_000) (before: its events were lost)
    assert rec.frames == [33_333, 50_000] and rec.annotations == rec.frames
    assert sinks.snapshots()[2]["gauges"]["frames"] == 2
    sinks.close()  # idempotent: no second partial frame
    assert rec.frames == [33_333, 50_000]


def test_a_renderer_that_raises_disables_the_frames_only() -> None:
    rec = _Recorder()
    sinks = _sinks(rec)
    assert sinks.frames is not None

    def broken(*a: Any, **k: Any) -> list[Any]:
        raise RuntimeError("drawing bug")

    sinks.frames.process = broken  # type: ignore[method-assign]
    # WHEN two packages go through (before: the RuntimeError went out of on_package)
    sinks.on_package(_package(0, 10_000), [], [], [])
    sinks.on_package(_package(10_000, 20_000), [], [], [])
    sinks.close()
    # THEN the frames sink is counted as failed once, the rest goes on
    assert sinks.summary()["failed"] == "{'frames': 'RuntimeError: drawing bug'}"
    assert sinks.stats.dropped == {"sink_failed_frames": 1}
    assert sinks.stats.batches == 2 and rec.frames == []


def test_a_long_flight_keeps_a_bounded_alert_list_and_counts_every_alert() -> None:
    # GIVEN sinks (no frames, no links) fed 10,000 intruders, each confirmed for 0.5 s and
    # then deleted, one a second (the alert rate limit): 20,000 alerts over ~2.8 h
    from payload.sinks import ALERTS_KEPT
    from payload.track import Track, TrackStatus

    cfg = PayloadConfig()
    cfg = dataclasses.replace(cfg, zenoh=dataclasses.replace(cfg.zenoh, enabled=False),
                              mavlink=dataclasses.replace(cfg.mavlink, enabled=False),
                              frames=dataclasses.replace(cfg.frames, enabled=False))
    info = RecordingInfo("sim", SENSOR.name, SENSOR.width_px, SENSOR.height_px)
    sinks = Sinks(cfg, SENSOR, info, None, "{}")
    empty = np.zeros(0, EVENT_DTYPE)
    eye = tuple(tuple(float(i == j) for j in range(4)) for i in range(4))
    for tid in range(1, 10_001):
        t = tid * 1_000_000
        for dt, status in ((0, TrackStatus.CONFIRMED), (500_000, TrackStatus.DELETED)):
            tr = Track(tid, t + dt, (10.0, 10.0, 0.0, 0.0), eye,  # type: ignore[arg-type]
                       (5.0, 5.0, 15.0, 15.0), status, 5, 0, 0, 0.9)
            sinks.on_package(EventBatch(empty, SENSOR, t + dt - 1000, t + dt), [], [tr], [])
    # THEN every alert is counted, and the summary's list holds the first ALERTS_KEPT only
    assert len(sinks.alerts_sent) == ALERTS_KEPT
    assert sinks.alerts_total == 20_000
    assert sinks.alerts_sent[0].text.startswith("Intruder #1 confirmed")
    # and the run summary says how many there were, not how many it kept
    from payload.runner import RunSummary

    text = RunSummary(None, info, alerts=[a.text for a in sinks.alerts_sent],
                      alerts_total=sinks.alerts_total).to_text()
    assert "alerts      20000\n" in text and "19990 more" in text
