"""`payload score` on a tiny constructed log equals the figures worked out by hand
(docs/evaluation/README.md, "Worked example")."""

from __future__ import annotations

import json
import math

import pytest

from payload import __version__
from payload.evaluation import evaluate_log, load_log, pool
from payload.evaluation.cli import main
from payload.records import TruthSample
from tests.evaluation._logs import det, hand_flight, tgt, write_log


@pytest.fixture()
def hand_log(tmp_path):
    path = tmp_path / "hand.mcap"
    write_log(path, *hand_flight())
    return path


def test_detection_counts_and_metrics_by_hand(hand_log):
    g = pool([evaluate_log(load_log(hand_log))])["all"].to_json()
    c, m = g["detection"]["counts"], g["detection"]["metrics"]
    # W0 TP, W1 FN, W2 FP(bush)+FN, W3 TP(car)+FN(person), W4 TP+FP+FN(car), W5 TN
    assert (c["tp"], c["fp"], c["fn"], c["tn"]) == (3, 2, 4, 1)
    assert (c["fp_distractor"], c["windows"], c["detections"]) == (1, 6, 5)
    assert m["precision"] == pytest.approx(3 / 5)
    assert m["recall"] == pytest.approx(3 / 7)
    assert m["f1"] == pytest.approx(2 * 0.6 * (3 / 7) / (0.6 + 3 / 7))
    assert m["accuracy"] == pytest.approx(4 / 10)
    assert g["detection"]["confusion_matrix"]["values"] == [[3, 4], [2, 1]]


def test_pr_curve_by_hand(hand_log):
    curve = pool([evaluate_log(load_log(hand_log))])["all"].pr_curve()
    by_thr = {round(p["score_min"], 2): (p["tp"], p["fp"], p["fn"]) for p in curve}
    assert len(curve) == 20  # evaluation.pr_steps
    assert by_thr[0.0] == (3, 2, 4)
    assert by_thr[0.25] == (3, 1, 4)  # the 0.2 FP on empty ground is gone
    assert by_thr[0.5] == (3, 0, 4)
    assert by_thr[0.85] == (0, 0, 7)  # every 0.8 detection is gone: all targets missed


def test_tracking_localisation_latency_alerts_by_hand(hand_log):
    g = pool([evaluate_log(load_log(hand_log))])["all"].to_json()
    t = g["tracking"]
    # 24 visible intruder samples (person 17, car 7); track 1 matches the person at
    # 20..160 ms (15); misses: person at 0, 10 ms + car 7 times = 9; false positives: track 7
    # at 100..130 ms (4) + the stale list at 160 ms reused at 170, 180, 190 ms (3) = 7
    assert (t["num_objects"], t["num_matches"], t["num_misses"], t["num_false_positives"],
            t["num_switches"]) == (24, 15, 9, 7, 0)
    assert t["mota"] == pytest.approx(1 - 16 / 24)
    assert t["idf1"] == pytest.approx(2 * 15 / (24 + 22))  # 22 predictions
    loc = g["localisation"]
    assert loc["detection_px"]["n"] == 3
    assert loc["detection_px"]["mean"] == pytest.approx((math.sqrt(2) + 2.0 + 0.0) / 3)
    assert loc["detection_px"]["median"] == pytest.approx(math.sqrt(2))
    # p95 (issue 5's geolocation measure), linear between ranks: 1.9 of 0..2 on (0, 1.41, 2)
    assert loc["detection_px"]["p95"] == pytest.approx(math.sqrt(2) + 0.9 * (2 - math.sqrt(2)))
    assert (loc["track_px"]["n"], loc["track_px"]["median"]) == (15, pytest.approx(1.0))
    assert (loc["track_m"]["n"], loc["track_m"]["median"]) == (15, pytest.approx(0.5))
    assert loc["tracking_accuracy_within_bound"] == pytest.approx(15 / 24)  # 1 m bound
    ttfd = g["time_to_first_detection_s"]
    assert (ttfd["targets"], ttfd["never_detected"], ttfd["n"]) == (2, 0, 2)
    assert ttfd["mean"] == pytest.approx((0.005 + 0.020) / 2)  # person 5 ms, car 20 ms
    assert g["time_to_first_alert_s"]["n"] == 1
    assert g["time_to_first_alert_s"]["mean"] == pytest.approx(0.040)
    a = g["alerts"]
    assert (a["intruder_new"], a["false"]) == (2, 1)  # track 7's alert fits no target
    assert a["false_per_hour"] == pytest.approx(1 / (0.2 / 3600))  # 0.2 s of truth


def test_cli_table_and_json_match(hand_log, capsys):
    assert main([str(hand_log), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["schema"] == "uas_payload.evaluation"
    assert set(doc["groups"]) == {"lighting=day", "motion=hover", "all"}
    assert doc["groups"]["lighting=day"]["detection"]["counts"]["tp"] == 3
    (log,) = doc["logs"]  # each log says which software wrote it, to compare across updates
    assert log["software"]["version"] == __version__
    assert main([str(hand_log)]) == 0
    out = capsys.readouterr().out
    line = next(ln for ln in out.splitlines() if ln.startswith("lighting=day"))
    assert line.split()[2:6] == ["3", "2", "4", "1"]
    assert "0.600" in line and "0.429" in line


def test_hota_by_hand(hand_log, capsys):
    # The frames of the MOTA test: 24 truth boxes, 22 track boxes. Track 1 sits 1 px right
    # of the person: IoU 90/110 = 9/11, so it is a TP (15 of them) for the 16 alphas
    # 0.05..0.80 and no match above. There DetA = 15 / (24 + 22 - 15); the one pair
    # (person, track 1) has TPA 15, the person 17 boxes, track 1 18 (its list at 160 ms is
    # reused at 170..190 ms): A = 15 / (17 + 18 - 15) = 0.75 = AssA. Alphas 0.85..0.95: 0.
    # LocA: 9/11 where there are TPs, 1 (TrackEval's value without TPs) elsewhere.
    t = pool([evaluate_log(load_log(hand_log))])["all"].to_json()["tracking"]
    deta, assa = 15 / 31, 0.75
    assert t["deta"] == pytest.approx(16 / 19 * deta)
    assert t["assa"] == pytest.approx(16 / 19 * assa)
    assert t["hota"] == pytest.approx(16 / 19 * math.sqrt(deta * assa))
    assert t["loca"] == pytest.approx((16 * 9 / 11 + 3) / 19)
    assert main([str(hand_log), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["logs"][0]["hota"]["hota"] == pytest.approx(t["hota"])
    assert "per_alpha" not in doc["logs"][0]["hota"]
    assert main([str(hand_log)]) == 0
    head, _, line = capsys.readouterr().out.splitlines()[:3]
    cols = head.split()
    assert cols[12:15] == ["HOTA", "DetA", "AssA"]
    assert float(line.split()[cols.index("HOTA")]) == pytest.approx(t["hota"], abs=5e-4)


def test_a_target_found_while_it_enters_is_found_at_once(tmp_path):
    # GIVEN a person in view from 0 ms but "visible" (scored) only from 30 ms, as a target
    # entering the image, and a detection on it at 10 ms, the next one at 60 ms
    truth = [TruthSample(t, (tgt(1, (0, 10, 6, 20), visible=t >= 30_000),))
             for t in range(0, 100_000, 10_000)]
    path = tmp_path / "enter.mcap"
    write_log(path, truth, [det(10_000, (0, 10, 6, 20)), det(60_000, (0, 10, 6, 20))], {}, [])
    ttfd = pool([evaluate_log(load_log(path))])["all"].to_json()["time_to_first_detection_s"]
    # THEN its time to first detection is 0 (found before it counted), not 30 ms
    assert (ttfd["n"], ttfd["never_detected"], ttfd["mean"]) == (1, 0, 0.0)
