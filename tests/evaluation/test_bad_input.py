"""Bad input: a log without ground truth, a log cut by a crash, a file that is not a log."""

from __future__ import annotations

import json

import pytest

from payload.evaluation import evaluate_log, load_log, pool
from payload.evaluation.cli import main
from payload.records import TargetKind, TruthSample
from tests.evaluation._logs import det, hand_flight, tgt, track, write_log


def test_log_without_truth_says_so_and_reports_counts(tmp_path, capsys):
    _, dets, tracks, alerts = hand_flight()
    path = tmp_path / "recorded.mcap"
    write_log(path, [], dets, tracks, alerts)
    assert main([str(path)]) == 0
    cap = capsys.readouterr()
    assert "no ground truth in the log" in cap.err
    line = next(ln for ln in cap.out.splitlines() if ln.startswith("all"))
    assert "no ground truth: 5 detections, 2 tracks, 2 intruder alerts" in line
    assert main([str(path), "--json"]) == 0
    g = json.loads(capsys.readouterr().out)["groups"]["all"]
    assert g["has_truth"] is False
    assert g["detection"]["metrics"]["precision"] is None
    assert g["detection"]["counts"]["unscored_detections"] == 5
    assert g["alerts"] == {"intruder_new": 2, "false": None, "false_per_hour": None}
    assert g["tracking"] is None


def _no_nan(token: str) -> None:
    raise AssertionError(f"{token} is not JSON")


def test_a_flight_without_a_visible_intruder_gives_valid_json(tmp_path, capsys):
    # truth holds only a bush, with a track on it: py-motmetrics' MOTA is -inf and its MOTP
    # NaN (0 objects), which json.dumps wrote as -Infinity / NaN, not JSON at all
    bush = tgt(9, (200, 200, 210, 210), kind=TargetKind.DISTRACTOR)
    truth = [TruthSample(t, (bush,)) for t in range(0, 100_000, 10_000)]
    tracks = {t: [track(3, t, (200, 200, 210, 210))] for t in range(0, 100_000, 10_000)}
    path = tmp_path / "bush.mcap"
    write_log(path, truth, [det(5_000, (200, 200, 210, 210))], tracks, [])
    assert main([str(path), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out, parse_constant=_no_nan)
    log = doc["logs"][0]["tracking"]
    assert (log["num_objects"], log["num_false_positives"]) == (0, 10)
    assert log["mota"] is None and log["motp"] is None
    assert doc["groups"]["all"]["tracking"]["mota"] is None


def long_flight(n: int) -> tuple[list[TruthSample], list]:
    """A person detected in every 10 ms truth sample: every window is one TP."""
    truth = [TruthSample(k * 10_000, (tgt(1, (10, 10, 20, 20)),)) for k in range(n)]
    dets = [det(k * 10_000 + 1, (10, 10, 20, 20), cluster_id=1) for k in range(n)]
    return truth, dets


def test_truncated_log_is_scored_up_to_the_damage(tmp_path, capsys):
    truth, dets = long_flight(3000)  # 30 s; truth and detections interleave in 64 KiB chunks
    path = tmp_path / "cut.mcap"
    write_log(path, truth, dets, {}, [], chunk_size_bytes=64 * 1024)
    whole = evaluate_log(load_log(path))
    assert whole.detection.counts.tp == whole.detection.counts.windows == 909  # windows 0..908 hold truth
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])  # as kill -9 would leave it
    cut = load_log(path)
    assert cut.damage is not None and "corrupt or truncated at byte" in cut.damage
    assert any("scored up to the damage" in w for w in cut.warnings)
    ev = evaluate_log(cut)
    c = ev.detection.counts
    assert 0 < c.windows < 909
    # what was kept is a clean prefix: still one TP per window, no FN invented by the cut
    # except where a window's detection fell after the damage
    assert c.tp >= c.windows - 2 and c.fp == 0
    assert ev.detection.label == "day (damaged)"
    assert main([str(path)]) == 0
    cap = capsys.readouterr()
    assert "log damaged: scored up to the damage" in cap.err
    assert pool([ev])["all"].to_json()["damaged_logs"] == [str(path)]


def test_not_a_log_exits_2_naming_the_file(tmp_path, capsys):
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"not an mcap file at all")
    assert main([str(bad)]) == 2
    assert "bad.mcap" in capsys.readouterr().err


def test_truth_with_many_logs_is_refused(tmp_path, capsys):
    assert main([str(tmp_path / "a.mcap"), str(tmp_path / "b.mcap"), "--truth", "x.csv"]) == 2
    assert "one log" in capsys.readouterr().err


@pytest.mark.parametrize("content,needle", [
    ("t_us,target_id,x0,y0\n0,1,2,3\n", "header lacks column(s) ['x1', 'y1']"),
    ("t_us,target_id,x0,y0,x1,y1\n0,1,2,3,1,9\n", "line 2: box"),
    ("t_us,target_id,x0,y0,x1,y1\n0,1,a,3,4,9\n", "line 2: bad number"),
    ("t_us,target_id,x0,y0,x1,y1,kind\n0,1,2,3,4,9,dog\n", "kind 'dog'"),
])
def test_bad_annotation_csv_names_line(tmp_path, capsys, content, needle):
    _, dets, tracks, alerts = hand_flight()
    log = tmp_path / "rec.mcap"
    write_log(log, [], dets, tracks, alerts)
    gt = tmp_path / "gt.csv"
    gt.write_text(content)
    assert main([str(log), "--truth", str(gt)]) == 2
    err = capsys.readouterr().err
    assert "gt.csv" in err and needle in err


def test_a_missing_log_is_named_missing_not_corrupt(tmp_path, capsys):
    assert main([str(tmp_path / "nope.mcap")]) == 2
    err = capsys.readouterr().err
    assert "nope.mcap: no such file" in err and "corrupt" not in err


def test_evaluate_refuses_an_unusable_report_folder_before_any_flight(tmp_path, capsys):
    from payload.evaluation.campaign_cli import main as evaluate

    blocker = tmp_path / "afile"
    blocker.write_text("x")  # a file where the report folder should go
    assert evaluate(["--quick", "--quiet", "--report", str(blocker / "rep"),
                     "--logs", str(tmp_path / "logs")]) == 2
    assert "cannot create" in capsys.readouterr().err
    assert not (tmp_path / "logs").exists() or not any((tmp_path / "logs").iterdir())


def test_a_rotated_log_is_scored_once_however_it_is_given(tmp_path, capsys):
    import json

    from payload.cli import main as payload_main

    # GIVEN a 1.5 s simulated flight logged in three parts (rotation every 0.5 s)
    flights = tmp_path / "flights"
    first = flights / "f.mcap"
    assert payload_main(["run", "--duration", "1.5", "--set", "zenoh.enabled=false",
                         "--set", "mavlink.enabled=false", "--set", "recorder.rotate_s=0.5",
                         "--out", str(first)]) == 0
    parts = sorted(flights.glob("*.mcap"))
    assert len(parts) >= 3
    capsys.readouterr()

    def score(*args: str) -> dict[str, object]:
        assert main(["--json", *args]) == 0
        doc = json.loads(capsys.readouterr().out)
        g = doc["groups"]["lighting=day"]
        return {"logs": g["logs"], "s": g["duration_s"], "counts": g["detection"]["counts"]}

    # WHEN it is scored from its first file, from every file (a shell glob), or its folder
    alone = score(str(first))
    # THEN all three give the same figures (before: the glob scored each part once more)
    assert score(*map(str, parts)) == alone == score(str(flights))
    assert alone["logs"] == 1 and 1.4 <= alone["s"] <= 1.6
    # and a part given without its first file is scored, with a warning
    assert main([str(parts[-1])]) == 0
    assert "scored without the start of its flight" in capsys.readouterr().err
