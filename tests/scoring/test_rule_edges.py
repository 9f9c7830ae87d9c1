"""The matching rule of docs/scoring.md at its edges, each case worked out by hand: window
boundaries, which truth sample a detection meets, double claims, don't-care and distractor
priority, unknown (NaN) truth boxes, zero denominators, damaged and rotated logs."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import pytest

from payload.config.schema import RecorderConfig
from payload.detection import DETECTION_SCHEMA, Detection
from payload.events import EventBatch, Sensor, empty_events
from payload.records import Lighting, RecordingInfo, TargetKind, TruthSample
from payload.scoring import format_table, score_log, score_logs, score_windows
from payload.scoring.cli import main
from payload.scoring.metrics import Counts, ScoreResult
from tests.scoring.test_scoring import CFG, det, hand_case, tgt

NAN = math.nan
UNKNOWN = (NAN, NAN, NAN, NAN)


def counts(r: ScoreResult) -> tuple[int, int, int, int, int]:
    c = r.counts
    return c.tp, c.fp, c.fn, c.tn, c.ignored


# --- windows ------------------------------------------------------------------------------

def test_a_detection_on_a_window_edge_belongs_to_the_later_window_only() -> None:
    # truth every 10 ms over W0 [0, 33 ms) and W1 [33, 66 ms); a detection at exactly 33 ms
    truth = [TruthSample(t, (tgt(1, (10, 10, 20, 20)),)) for t in range(0, 66_000, 10_000)]
    r = score_windows([det(33_000, (10, 10, 20, 20))], truth, CFG)
    assert [(w.index, w.tp, w.fn) for w in r.rows] == [(0, 0, 1), (1, 1, 0)]
    assert r.counts.detections == 1 and r.counts.unscored_detections == 0


def test_the_last_partial_window_and_detections_before_the_first_truth() -> None:
    # truth at 40 and 70 ms only: W1 [33, 66) and W2 [66, 99) are scored; a detection at 5 ms
    # (W0, before any truth) and one at 100 ms (W3, after the last) are unscored; one at
    # 95 ms, in the last window but after its only sample, is scored against that sample
    truth = [TruthSample(40_000, (tgt(1, (10, 10, 20, 20)),)),
             TruthSample(70_000, (tgt(1, (10, 10, 20, 20)),))]
    dets = [det(5_000, (10, 10, 20, 20)), det(95_000, (10, 10, 20, 20)),
            det(100_000, (10, 10, 20, 20))]
    r = score_windows(dets, truth, CFG)
    assert [(w.index, w.tp, w.fn) for w in r.rows] == [(1, 0, 1), (2, 1, 0)]
    assert (r.counts.detections, r.counts.unscored_detections) == (3, 2)


def test_100_hz_truth_a_detection_meets_the_nearest_sample_of_its_own_window() -> None:
    # W1 holds samples at 40, 50, 60 ms; the target moves 10 px per sample. A detection
    # at 34 ms meets the 40 ms box (6 ms away), not the 30 ms one of W0 (4 ms away)
    truth = [TruthSample(t, (tgt(1, (t // 1000, 0, t // 1000 + 10, 10)),))
             for t in range(0, 70_000, 10_000)]
    r = score_windows([det(34_000, (40, 0, 50, 10))], truth, CFG)
    assert (r.rows[1].tp, r.rows[1].fp) == (1, 0)
    r = score_windows([det(34_000, (30, 0, 40, 10))], truth, dataclasses.replace(
        CFG, centre_margin_px=0.0))
    assert (r.rows[1].tp, r.rows[1].fp, r.rows[1].fn) == (0, 1, 1)


def test_the_earlier_sample_is_used_on_a_tie() -> None:
    # samples at 0 and 20 ms, detection at 10 ms: the box at 0 ms (earlier) is used
    truth = [TruthSample(0, (tgt(1, (0, 0, 10, 10)),)),
             TruthSample(20_000, (tgt(1, (100, 0, 110, 10)),))]
    assert counts(score_windows([det(10_000, (0, 0, 10, 10))], truth, CFG))[:3] == (1, 0, 0)
    assert counts(score_windows([det(10_000, (100, 0, 110, 10))], truth, CFG))[:3] == (0, 1, 1)


# --- targets of a window --------------------------------------------------------------------

def test_visible_in_exactly_the_minimum_fraction_is_scored() -> None:
    # 2 of 4 samples visible = 0.5 >= visible_fraction_min 0.5: scored, so missed -> FN
    truth = [TruthSample(t, (tgt(1, (10, 10, 20, 20), visible=t >= 20_000),))
             for t in (0, 10_000, 20_000, 30_000)]
    assert counts(score_windows([], truth, CFG)) == (0, 0, 1, 0, 0)
    # 1 of 4: don't-care: missed is no FN, the window is a TN
    truth = [TruthSample(t, (tgt(1, (10, 10, 20, 20), visible=t == 30_000),))
             for t in (0, 10_000, 20_000, 30_000)]
    assert counts(score_windows([], truth, CFG)) == (0, 0, 0, 1, 0)


def test_a_target_not_visible_at_all_is_dont_care_and_its_detection_ignored() -> None:
    truth = [TruthSample(t, (tgt(1, (0, 100, 3, 120), visible=False),)) for t in (0, 10_000)]
    assert counts(score_windows([det(5_000, (0, 100, 4, 120))], truth, CFG)) == (0, 0, 0, 1, 1)


def test_a_distractor_is_never_an_fn_and_a_detection_on_it_is_an_fp() -> None:
    bush = tgt(9, (50, 50, 60, 60), kind=TargetKind.DISTRACTOR)
    truth = [TruthSample(t, (bush, tgt(1, (10, 10, 20, 20)))) for t in (0, 10_000)]
    r = score_windows([det(5_000, (10, 10, 20, 20)), det(6_000, (50, 50, 60, 60))], truth, CFG)
    assert counts(r) == (1, 1, 0, 0, 0) and r.counts.fp_distractor == 1


def test_dont_care_wins_over_distractor_for_an_unmatched_detection() -> None:
    # rule 6: a detection fitting both a don't-care target and a distractor is ignored
    truth = [TruthSample(0, (tgt(1, (50, 50, 60, 60), visible=False),
                             tgt(9, (50, 50, 60, 60), kind=TargetKind.DISTRACTOR)))]
    r = score_windows([det(100, (50, 50, 60, 60))], truth, CFG)
    assert counts(r) == (0, 0, 0, 1, 1) and r.counts.fp_distractor == 0


def test_zero_area_boxes_fit_by_the_centre_rule_only() -> None:
    point = [TruthSample(0, (tgt(1, (10, 10, 10, 10)),))]  # a target clipped to nothing
    assert counts(score_windows([det(100, (8, 8, 12, 12))], point, CFG))[:3] == (1, 0, 0)
    assert counts(score_windows([det(100, (30, 30, 34, 34))], point, CFG))[:3] == (0, 1, 1)
    box = [TruthSample(0, (tgt(1, (10, 10, 20, 20)),))]
    assert counts(score_windows([det(100, (15, 15, 15, 15))], box, CFG))[:3] == (1, 0, 0)


# --- unknown (NaN) truth boxes --------------------------------------------------------------

def test_a_sample_with_an_unknown_box_gives_no_box_to_judge_by() -> None:
    # the nearest sample (10 ms) has no box: the detection is judged against the 0 ms box
    # (before: a NaN box fits nothing, so a perfect detection was an FP and the target an FN)
    truth = [TruthSample(0, (tgt(1, (10, 10, 20, 20)),)), TruthSample(10_000, (tgt(1, UNKNOWN),))]
    r = score_windows([det(11_000, (10, 10, 20, 20))], truth, CFG)
    assert counts(r) == (1, 0, 0, 0, 0)


def test_a_target_whose_boxes_are_all_unknown_is_not_an_fn() -> None:
    # visible, but nowhere known in the window: nothing can be judged (before: FN every window)
    truth = [TruthSample(t, (tgt(1, UNKNOWN),)) for t in (0, 10_000, 20_000)]
    assert counts(score_windows([], truth, CFG)) == (0, 0, 0, 1, 0)
    # half its samples known and visible: scored as usual
    truth = [TruthSample(0, (tgt(1, (10, 10, 20, 20)),)), TruthSample(10_000, (tgt(1, UNKNOWN),))]
    assert counts(score_windows([], truth, CFG)) == (0, 0, 1, 0, 0)


# --- double claims --------------------------------------------------------------------------

def test_one_detection_over_two_targets_is_one_tp_and_one_fn() -> None:
    truth = [TruthSample(0, (tgt(1, (10, 10, 20, 20)), tgt(2, (12, 10, 22, 20))))]
    r = score_windows([det(100, (11, 10, 21, 20))], truth, CFG)
    assert counts(r) == (1, 0, 1, 0, 0)


def test_two_detections_of_one_target_are_one_tp_and_one_duplicate_fp() -> None:
    truth = [TruthSample(0, (tgt(1, (10, 10, 20, 20)),))]
    r = score_windows([det(100, (10, 10, 20, 20)), det(200, (11, 11, 21, 21))], truth, CFG)
    assert counts(r) == (1, 1, 0, 0, 0) and r.counts.fp_duplicate == 1
    assert r.rows[0].matches[0].detection_index == 0  # the larger IoU is the match


def test_dedup_keeps_the_latest_detection_of_a_cluster_and_every_unclustered_one() -> None:
    truth = [TruthSample(0, (tgt(1, (10, 10, 20, 20)),))]
    # cluster 3 first on the target, then (latest) far off it: the kept claim is the far one
    r = score_windows([det(100, (10, 10, 20, 20), 3), det(200, (200, 0, 210, 10), 3)], truth, CFG)
    assert counts(r) == (0, 1, 1, 0, 0) and r.rows[0].n_detections == 1
    # cluster id -1 is never merged
    r = score_windows([det(100, (10, 10, 20, 20)), det(200, (10, 10, 20, 20))], truth, CFG)
    assert r.rows[0].n_detections == 2 and counts(r)[:2] == (1, 1)


def test_fit_borders_iou_exactly_at_the_minimum_and_centre_on_the_dilated_edge() -> None:
    cfg = dataclasses.replace(CFG, centre_margin_px=0.0, iou_min=0.25)
    truth = [TruthSample(0, (tgt(1, (0, 0, 10, 10)),))]
    far = det(100, (7.5, 0, 17.5, 10))  # inter 25, union 175: IoU 1/7, centre x 12.5 > 10
    assert counts(score_windows([far], truth, cfg))[:2] == (0, 1)
    exact = det(100, (6, 0, 16, 10))  # inter 40, union 160: IoU 0.25, centre x 11 > 10
    assert counts(score_windows([exact], truth, cfg))[:2] == (1, 0)
    # centre exactly on the box dilated by 5 px (default margin): borders included
    on_edge = det(100, (13, 3, 17, 7))  # centre (15, 5), box edge 10 + 5 = 15
    assert counts(score_windows([on_edge], truth, CFG))[:2] == (1, 0)
    past = det(100, (13.02, 3, 17.02, 7))
    assert counts(score_windows([past], truth, CFG))[:2] == (0, 1)


# --- metrics with zero denominators ---------------------------------------------------------

def test_zero_denominators_are_none_and_f1_is_zero_with_errors_but_no_tp() -> None:
    nothing = Counts()
    assert nothing.metrics() == {"precision": None, "recall": None, "f1": None,
                                 "accuracy": None, "accuracy_paper": None}
    wrong = Counts(fp=3, fn=2)  # P = R = 0: F1 is 0 (before: None, "undefined")
    assert (wrong.precision, wrong.recall, wrong.f1) == (0.0, 0.0, 0.0)
    blind = Counts(fn=2)  # no detection, targets missed: P undefined, R = 0, F1 = 0
    assert (blind.precision, blind.recall, blind.f1) == (None, 0.0, 0.0)
    noisy = Counts(fp=2, tn=1)  # no target, false alarms: R undefined, P = 0, F1 = 0
    assert (noisy.precision, noisy.recall, noisy.f1) == (0.0, None, 0.0)
    c = Counts(tp=2, fp=2, fn=1)
    assert c.f1 == pytest.approx(2 * 0.5 * (2 / 3) / (0.5 + 2 / 3))
    assert "-" in format_table(score_windows([], [], CFG))


# --- logs -----------------------------------------------------------------------------------

SENSOR = Sensor(346, 260, "sim")


def _write_log(path: Path, dets: list[Detection], truth: list[TruthSample],
               rotate_s: float = 0.0) -> None:
    from payload.recording.writer import McapRecorder

    info = RecordingInfo("sim", "sim", 346, 260, lighting=Lighting.DAY, has_truth=True)
    cfg = RecorderConfig(record_events=False, chunk_size_bytes=4096, rotate_s=rotate_s)
    by_t: dict[int, list[dict[str, object]]] = {}
    for d in dets:
        by_t.setdefault(d.t_us, []).append(d.to_json())
    with McapRecorder(path, cfg, SENSOR, info, block_when_full=True) as rec:
        for s in truth:
            rec.write_batch(EventBatch(empty_events(), SENSOR, s.t_us, s.t_us + 1, (s,)))
            for t in [t for t in by_t if t <= s.t_us]:
                rec.write_json("/detections", DETECTION_SCHEMA, t, by_t.pop(t))
        for t, items in sorted(by_t.items()):
            rec.write_json("/detections", DETECTION_SCHEMA, t, items)


def _long_case() -> tuple[list[Detection], list[TruthSample]]:
    """Person 1 visible for 0.63 s at 100 Hz (windows 0-18), detected once per window: 19 TP."""
    truth = [TruthSample(t, (tgt(1, (10, 10, 20, 20)),)) for t in range(0, 627_000, 10_000)]
    dets = [det(k * 33_000 + 1_000, (10, 10, 20, 20)) for k in range(19)]
    return dets, truth


def test_a_rotated_log_given_part_by_part_is_scored_once(tmp_path: Path) -> None:
    dets, truth = _long_case()
    _write_log(tmp_path / "rot.mcap", dets, truth, rotate_s=0.2)
    parts = sorted(tmp_path.glob("rot*.mcap"))
    assert len(parts) >= 3
    whole = score_log(tmp_path / "rot.mcap")["day"].counts
    assert (whole.tp, whole.fn, whole.windows) == (19, 0, 19)
    # before: every part was scored again on its own (part 2 twice, part 3 three times)
    pooled = score_logs([*parts, tmp_path / "rot.mcap"])["day"].counts
    assert (pooled.tp, pooled.fn, pooled.windows) == (19, 0, 19)


def test_a_damaged_log_says_so_in_the_pooled_label_and_the_table(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    dets, truth = _long_case()
    _write_log(tmp_path / "full.mcap", dets, truth)
    data = (tmp_path / "full.mcap").read_bytes()
    (tmp_path / "cut.mcap").write_bytes(data[: len(data) // 3])
    one = score_log(tmp_path / "cut.mcap")
    assert one["day"].label == "day (damaged)"
    assert "day (damaged)" in format_table(one)
    pooled = score_logs([tmp_path / "cut.mcap"])  # before: relabelled "day", cut unsaid
    assert pooled["day"].label == "day (damaged)"
    assert 0 < pooled["day"].counts.tp < 19
    assert main([str(tmp_path / "cut.mcap"), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["day"]["label"] == "day (damaged)"
    assert main([str(tmp_path / "cut.mcap")]) == 0
    assert "day (damaged)" in capsys.readouterr().out


def test_cli_json_is_strict_with_null_metrics(tmp_path: Path,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    # no detections at all: precision null; rows hold only finite numbers
    _, truth = hand_case()
    _write_log(tmp_path / "nodet.mcap", [], truth)
    assert main([str(tmp_path / "nodet.mcap"), "--json", "--rows"]) == 0
    text = capsys.readouterr().out
    out = json.loads(text, parse_constant=lambda c: pytest.fail(f"non-JSON constant {c}"))
    assert out["day"]["metrics"]["precision"] is None
    assert out["day"]["metrics"]["f1"] == 0.0 and out["day"]["metrics"]["recall"] == 0.0
