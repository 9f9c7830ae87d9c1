"""score_log / score_logs / the CLI on real MCAP logs written by the project's recorder."""

from __future__ import annotations

import json

import pytest

from payload.config.schema import RecorderConfig
from payload.detection import DETECTION_SCHEMA
from payload.events import EventBatch, Sensor, empty_events
from payload.records import Lighting, RecordingInfo
from payload.scoring import score_log, score_logs
from payload.scoring.cli import main
from tests.scoring.test_scoring import det, hand_case

recorder = pytest.importorskip("payload.recording.writer")

SENSOR = Sensor(346, 260, "sim")


def write_log(path, lighting: Lighting, dets, truth) -> None:
    info = RecordingInfo("sim", "sim", 346, 260, lighting=lighting, has_truth=True)
    cfg = RecorderConfig(record_events=False)
    with recorder.McapRecorder(path, cfg, SENSOR, info, block_when_full=True) as rec:
        for s in truth:  # one package per truth sample, as a run would log them
            rec.write_batch(EventBatch(empty_events(), SENSOR, s.t_us, s.t_us + 1, (s,)))
        # one /detections record per package: a list of Detection.to_json()
        by_t: dict[int, list] = {}
        for d in dets:
            by_t.setdefault(d.t_us, []).append(d.to_json())
        for t, items in sorted(by_t.items()):
            rec.write_json("/detections", DETECTION_SCHEMA, t, items)


def test_score_log_equals_score_windows(tmp_path):
    dets, truth = hand_case()
    write_log(tmp_path / "day.mcap", Lighting.DAY, dets, truth)
    res = score_log(tmp_path / "day.mcap")
    assert list(res) == ["day"]
    c = res["day"].counts
    assert (c.tp, c.fp, c.fn, c.tn, c.detections) == (2, 2, 1, 3, 7)


def test_score_logs_per_lighting_and_cli(tmp_path, capsys):
    dets, truth = hand_case()
    write_log(tmp_path / "day.mcap", Lighting.DAY, dets, truth)
    write_log(tmp_path / "night.mcap", Lighting.NIGHT, [det(15_000, (10, 10, 20, 20))], truth)
    res = score_logs([tmp_path / "day.mcap", tmp_path / "night.mcap"])
    assert set(res) == {"day", "night", "all"}
    assert res["night"].counts.tp == 1 and res["night"].counts.fn == 2  # persons 2 and 4
    assert res["all"].counts.tp == res["day"].counts.tp + res["night"].counts.tp
    assert main([str(tmp_path / "day.mcap"), str(tmp_path / "night.mcap"), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["day"]["metrics"]["precision"] == 0.5
    assert main([str(tmp_path / "day.mcap")]) == 0
    assert "precision" in capsys.readouterr().out


def test_cli_reports_unreadable_log(tmp_path, capsys):
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"not an mcap file at all")
    assert main([str(bad)]) == 2
    assert "bad.mcap" in capsys.readouterr().err
