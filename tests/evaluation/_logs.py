"""Tiny constructed MCAP logs for the evaluation tests (written by the project's recorder)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from payload.alerts import Alert, AlertKind, Severity
from payload.config.schema import RecorderConfig
from payload.detection import DETECTION_SCHEMA, Detection
from payload.events import EventBatch, Sensor, empty_events
from payload.recording.writer import McapRecorder
from payload.records import (
    Lighting,
    MotionLevel,
    RecordingInfo,
    TargetKind,
    TargetTruth,
    TruthSample,
)
from payload.track import GeoFix, Track, TrackStatus

SENSOR = Sensor(346, 260, "sim")
COV = tuple(tuple(1.0 if i == j else 0.0 for j in range(4)) for i in range(4))


def tgt(tid: int, box, world=(0.0, 0.0), kind: TargetKind = TargetKind.PERSON,
        visible: bool = True) -> TargetTruth:
    return TargetTruth(tid, kind, tuple(float(v) for v in box), (world[0], world[1], 0.0),
                       (0.0, 0.0), visible)


def det(t_us: int, box, score: float = 0.8, cluster_id: int = -1) -> Detection:
    x0, y0, x1, y1 = (float(v) for v in box)
    return Detection(t_us, (x0, y0, x1, y1), ((x0 + x1) / 2, (y0 + y1) / 2), 20, 3, score,
                     cluster_id)


def track(tid: int, t_us: int, box, geo_en: tuple[float, float] | None = None,
          status: TrackStatus = TrackStatus.CONFIRMED) -> Track:
    x0, y0, x1, y1 = (float(v) for v in box)
    geo = None if geo_en is None else GeoFix(0.0, 0.0, 0.0, 1.0, east_m=geo_en[0],
                                              north_m=geo_en[1])
    return Track(tid, t_us, ((x0 + x1) / 2, (y0 + y1) / 2, 0.0, 0.0), COV,  # type: ignore[arg-type]
                 (x0, y0, x1, y1), status, 5, 0, geo=geo)


def alert(aid: int, t_us: int, kind: AlertKind, track_id: int) -> Alert:
    return Alert(aid, t_us, kind, Severity.ALERT, f"alert {aid}", track_id)


def write_log(path: Path, truth: Sequence[TruthSample], dets: Sequence[Detection],
              tracks: dict[int, list[Track]], alerts: Sequence[Alert],
              lighting: Lighting = Lighting.DAY, motion: MotionLevel = MotionLevel.HOVER,
              chunk_size_bytes: int = 4 * 1024 * 1024) -> None:
    info = RecordingInfo("sim", "sim", 346, 260, lighting=lighting, motion=motion,
                         has_truth=bool(truth))
    cfg = RecorderConfig(record_events=False, chunk_size_bytes=chunk_size_bytes)
    # every record in stream-time order, as a run writes them (a cut keeps a time prefix)
    recs: list[tuple[int, int, str, Any]] = [(s.t_us, 0, "truth", s) for s in truth]
    by_t: dict[int, list] = {}
    for d in dets:
        by_t.setdefault(d.t_us, []).append(d.to_json())
    recs += [(t, 1, "/detections", {"t_us": t, "detections": v}) for t, v in by_t.items()]
    recs += [(t, 2, "/tracks", {"t_us": t, "tracks": [tr.to_json() for tr in lst]})
             for t, lst in tracks.items()]
    recs += [(a.t_us, 3, "/alerts", a.to_json()) for a in alerts]
    schemas = {"/detections": DETECTION_SCHEMA, "/tracks": "uas_payload.TrackList",
               "/alerts": "uas_payload.Alert"}
    with McapRecorder(path, cfg, SENSOR, info, block_when_full=True) as rec:
        for t, _, topic, obj in sorted(recs, key=lambda r: (r[0], r[1])):
            if topic == "truth":  # one package per truth sample, as a run would log them
                rec.write_batch(EventBatch(empty_events(), SENSOR, t, t + 1, (obj,)))
            else:
                rec.write_json(topic, schemas[topic], t, obj)


def hand_flight() -> tuple[list[TruthSample], list[Detection], dict[int, list[Track]], list[Alert]]:
    """The worked example of docs/evaluation/README.md (counts derived there by hand).

    Truth every 10 ms for 0..190 ms (windows of 33 ms: W0 0-30, W1 40-60, W2 70-90,
    W3 100-130, W4 140-160, W5 170-190): person 1 at (10,10,20,20), ground (1, 2) m, visible
    0..160 ms; vehicle 2 at (100,100,120,110) visible 100..160 ms; a bush (distractor) always.
    """
    bush = tgt(9, (200, 200, 210, 210), kind=TargetKind.DISTRACTOR)
    person = tgt(1, (10, 10, 20, 20), world=(1.0, 2.0))
    car = tgt(2, (100, 100, 120, 110), world=(5.0, 5.0), kind=TargetKind.VEHICLE)
    truth = []
    for t in range(0, 200_000, 10_000):
        targets = [bush]
        if t <= 160_000:
            targets.insert(0, person)
        if 100_000 <= t <= 160_000:
            targets.insert(1, car)
        truth.append(TruthSample(t, tuple(targets)))
    dets = [det(5_000, (11, 11, 21, 21)),            # W0: TP person (error sqrt 2 px)
            det(70_000, (201, 201, 209, 209), 0.3),  # W2: FP on the bush
            det(120_000, (102, 100, 122, 110)),      # W3: TP car (error 2 px)
            det(140_000, (10, 10, 20, 20)),          # W4: TP person (error 0 px)
            det(150_000, (300, 50, 310, 60), 0.2)]   # W4: FP on empty ground
    tracks: dict[int, list[Track]] = {}
    for t in range(20_000, 170_000, 10_000):  # track 1 follows the person, 1 px / 0.5 m off
        tracks[t] = [track(1, t, (11, 10, 21, 20), geo_en=(1.5, 2.0))]
    for t in range(100_000, 140_000, 10_000):  # track 7: nothing there
        tracks[t].append(track(7, t, (300, 200, 310, 210)))
    alerts = [alert(1, 40_000, AlertKind.INTRUDER_NEW, 1),
              alert(2, 110_000, AlertKind.INTRUDER_NEW, 7),
              alert(3, 140_000, AlertKind.INTRUDER_LOST, 7)]
    return truth, dets, tracks, alerts
