"""Annotation files for recorded flights: CSV / JSON / Prophesee npy -> truth -> same scores."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from payload.errors import CorruptFileError, SourceError
from payload.evaluation import evaluate_log, load_log
from payload.evaluation.groundtruth import read_annotations, write_truth_sidecar
from payload.records import Lighting, MotionLevel, RecordingInfo, TargetKind
from payload.sources.sidecar import read_sidecar
from tests.evaluation._logs import hand_flight, write_log


def hand_csv(truth) -> str:
    lines = ["# lighting=night", "# motion=patrol", "t_us,target_id,x0,y0,x1,y1,kind,visible,"
             "east_m,north_m"]
    for s in truth:
        if not s.targets:
            lines.append(f"{s.t_us},-1,,,,,,,,")
        for t in s.targets:
            b = t.box_px
            lines.append(f"{s.t_us},{t.target_id},{b[0]},{b[1]},{b[2]},{b[3]},{t.kind.value},"
                         f"{int(t.visible)},{t.world_m[0]},{t.world_m[1]}")
    return "\n".join(lines) + "\n"


def test_csv_round_trip_and_scores_like_the_log_truth(tmp_path):
    truth, dets, tracks, alerts = hand_flight()
    with_truth, without = tmp_path / "sim.mcap", tmp_path / "recorded.mcap"
    write_log(with_truth, truth, dets, tracks, alerts)
    write_log(without, [], dets, tracks, alerts)
    gt = tmp_path / "recorded.csv"
    gt.write_text(hand_csv(truth))
    ann = read_annotations(gt)
    assert (ann.lighting, ann.motion) == (Lighting.NIGHT, MotionLevel.PATROL)
    assert [s.t_us for s in ann.samples] == [s.t_us for s in truth]
    assert ann.samples[12].targets[1].kind is TargetKind.VEHICLE
    a = evaluate_log(load_log(with_truth))
    b = evaluate_log(load_log(without, truth=gt))
    assert b.lighting == "night" and b.motion == "patrol"
    assert b.detection.counts == a.detection.counts
    assert b.mot == a.mot
    assert b.track_err_m == pytest.approx(a.track_err_m)


def test_json_annotations_and_empty_instants(tmp_path):
    doc = {"schema": "uas_payload.annotations", "version": 1, "lighting": "day",
           "samples": [{"t_us": 0, "targets": [{"target_id": 4, "box_px": [1, 2, 11, 12]}]},
                       {"t_us": 40_000, "targets": []}]}
    p = tmp_path / "a.json"
    p.write_text(json.dumps(doc))
    ann = read_annotations(p)
    assert len(ann.samples) == 2 and ann.samples[1].targets == ()
    t = ann.samples[0].targets[0]
    assert (t.kind, t.visible, t.box_px) == (TargetKind.PERSON, True, (1.0, 2.0, 11.0, 12.0))
    assert math.isnan(t.world_m[0])
    doc["samples"][0]["targets"][0]["box_px"] = [1, 2, 3]
    p.write_text(json.dumps(doc))
    with pytest.raises(CorruptFileError, match="sample 0"):
        read_annotations(p)
    p.write_text(json.dumps({"schema": "other"}))
    with pytest.raises(SourceError, match="not a uas_payload.annotations v1"):
        read_annotations(p)


def test_prophesee_npy_boxes(tmp_path):
    # the 1 Mpx dataset's layout (t, class_confidence): 0 pedestrian, 1 two-wheeler, 2 car,
    # ..., 5 traffic sign, 6 traffic light
    dt = np.dtype([("t", "<u8"), ("x", "<f4"), ("y", "<f4"), ("w", "<f4"), ("h", "<f4"),
                   ("class_id", "u1"), ("track_id", "<u4"), ("class_confidence", "<f4")])
    arr = np.array([(50_000, 10, 20, 30, 40, 0, 7, 1.0), (50_000, 100, 20, 50, 30, 2, 8, 1.0),
                    (50_000, 200, 20, 10, 30, 5, 9, 1.0),
                    (100_000, 12, 20, 30, 40, 0, 7, 1.0), (150_000, 300, 20, 10, 30, 6, 9, 1.0)],
                   dtype=dt)
    p = tmp_path / "rec_bbox.npy"
    np.save(p, arr)
    ann = read_annotations(p)
    assert [s.t_us for s in ann.samples] == [50_000, 100_000, 150_000]
    a, b = ann.samples[0].targets  # the traffic sign is no intruder
    assert (a.target_id, a.kind, a.box_px) == (8, TargetKind.PERSON, (10.0, 20.0, 40.0, 60.0))
    assert b.kind is TargetKind.VEHICLE
    assert ann.samples[2].targets == ()  # an instant with a traffic light only
    # Gen1's layout (ts, confidence): 0 car, 1 pedestrian (before: read as 1 Mpx, swapped)
    dt1 = np.dtype([("ts", "<u8"), ("x", "<f4"), ("y", "<f4"), ("w", "<f4"), ("h", "<f4"),
                    ("class_id", "u1"), ("confidence", "<f4"), ("track_id", "<u4")])
    g1 = np.array([(50_000, 10, 20, 30, 40, 0, 1.0, 7), (50_000, 100, 20, 50, 30, 1, 1.0, 8)],
                  dtype=dt1)
    p1 = tmp_path / "gen1_bbox.npy"
    np.save(p1, g1)
    car, walker = read_annotations(p1).samples[0].targets
    assert (car.kind, walker.kind) == (TargetKind.VEHICLE, TargetKind.PERSON)
    np.save(p1, np.array([(0, 1, 1, 2, 2, 4, 1.0, 0)], dtype=dt1))  # no class 4 in Gen1
    with pytest.raises(CorruptFileError, match="class_id 4"):
        read_annotations(p1)


def test_sidecar_written_for_file_sources(tmp_path):
    truth, *_ = hand_flight()
    gt = tmp_path / "f.csv"
    gt.write_text(hand_csv(truth))
    events = tmp_path / "flight.aedat4"
    info = RecordingInfo("file", "davis346", 346, 260)
    out = write_truth_sidecar(read_annotations(gt), events, info)
    assert out.name == "flight.aedat4.truth.json"
    info2, truth2, tel = read_sidecar(out)
    assert info2.lighting is Lighting.NIGHT and info2.has_truth and tel == []
    assert [s.t_us for s in truth2] == [s.t_us for s in truth]


def test_unknown_extension_and_missing_file(tmp_path):
    with pytest.raises(SourceError, match="no such ground-truth file"):
        read_annotations(tmp_path / "none.csv")
    p = tmp_path / "x.txt"
    p.write_text("x")
    with pytest.raises(SourceError, match="unknown ground-truth format"):
        read_annotations(p)


def test_a_sidecar_of_annotations_without_ground_positions_is_strict_json(tmp_path):
    # GIVEN annotations with boxes only (their world_m is NaN: unknown)
    doc = {"schema": "uas_payload.annotations", "version": 1,
           "samples": [{"t_us": 0, "targets": [{"target_id": 4, "box_px": [1, 2, 11, 12]}]}]}
    p = tmp_path / "a.json"
    p.write_text(json.dumps(doc))
    out = write_truth_sidecar(read_annotations(p), tmp_path / "f.aedat4",
                              RecordingInfo("file", "davis346", 346, 260))
    # WHEN the sidecar is read by a strict JSON reader (before: a bare NaN token, refused)
    def refuse(tok: str) -> None:
        raise ValueError(f"{tok} is not JSON")
    json.loads(out.read_text(), parse_constant=refuse)
    # THEN it parses, and the payload's reader gives the unknown position back as NaN
    _, truth, _ = read_sidecar(out)
    assert math.isnan(truth[0].targets[0].world_m[0])
