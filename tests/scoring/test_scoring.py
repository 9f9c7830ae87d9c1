"""score_windows on tiny constructed cases whose counts are worked out by hand."""

from __future__ import annotations

import dataclasses

import pytest

from payload.config.schema import ScoringConfig
from payload.detection import Detection
from payload.records import TargetKind, TargetTruth, TruthSample
from payload.scoring import format_table, iou, score_windows

CFG = ScoringConfig()  # 33 ms windows, IoU 0.3, margin 5 px, visible 0.5, dedup on


def tgt(tid: int, box, visible: bool = True, kind: TargetKind = TargetKind.PERSON) -> TargetTruth:
    return TargetTruth(tid, kind, tuple(float(v) for v in box), (0.0, 0.0, 0.0), (0.0, 0.0),
                       visible)


def det(t_us: int, box, cluster_id: int = -1) -> Detection:
    x0, y0, x1, y1 = (float(v) for v in box)
    return Detection(t_us, (x0, y0, x1, y1), ((x0 + x1) / 2, (y0 + y1) / 2), 20, 1, 0.5,
                     cluster_id)


def hand_case() -> tuple[list[Detection], list[TruthSample]]:
    truth, dets = [], []
    # W0 [0, 33 ms): persons 1 and 2; one good detection of 1, one of nothing -> TP1 FP1 FN1
    for t in (0, 10_000, 20_000, 30_000):
        truth.append(TruthSample(t, (tgt(1, (10, 10, 20, 20)), tgt(2, (100, 100, 110, 110)))))
    dets += [det(15_000, (11, 11, 21, 21)), det(16_000, (200, 200, 210, 210))]
    # W1: truth says nobody, no detection -> TN
    truth += [TruthSample(t, ()) for t in (40_000, 50_000, 60_000)]
    # W2: a swaying bush (distractor) detected -> FP (on a distractor)
    for t in (70_000, 80_000, 90_000):
        truth.append(TruthSample(t, (tgt(9, (50, 50, 60, 60), kind=TargetKind.DISTRACTOR),)))
    dets.append(det(75_000, (51, 51, 59, 59)))
    # W3: person 3 visible in 1 of 4 samples (entering): don't-care; its detection is ignored
    for t in (100_000, 110_000, 120_000, 130_000):
        truth.append(TruthSample(t, (tgt(3, (5, 5, 15, 15), visible=t == 130_000),)))
    dets.append(det(131_000, (5, 5, 15, 15)))
    # W4: person 4 detected twice by the same cluster: one claim (dedup) -> TP1
    for t in (140_000, 150_000, 160_000):
        truth.append(TruthSample(t, (tgt(4, (30, 30, 40, 40)),)))
    dets += [det(141_000, (31, 31, 41, 41), cluster_id=5), det(155_000, (30, 30, 40, 40), 5)]
    # W5: nobody, nothing -> TN
    truth += [TruthSample(t, ()) for t in (170_000, 180_000)]
    # a detection long after the last truth sample: not scored
    dets.append(det(500_000, (0, 0, 5, 5)))
    return dets, truth


def test_hand_computed_counts_and_metrics():
    dets, truth = hand_case()
    r = score_windows(dets, truth, CFG)
    c = r.counts
    assert (c.tp, c.fp, c.fn, c.tn) == (2, 2, 1, 3)
    assert (c.ignored, c.fp_distractor, c.fp_duplicate) == (1, 1, 0)
    assert (c.windows, c.detections, c.unscored_detections) == (6, 7, 1)
    assert r.precision == pytest.approx(2 / 4)
    assert r.recall == pytest.approx(2 / 3)
    assert r.f1 == pytest.approx(2 * 0.5 * (2 / 3) / (0.5 + 2 / 3))
    assert r.accuracy == pytest.approx((2 + 3) / (2 + 3 + 2 + 1))
    # the paper's formula (1) literally: (TP + FP) / ((TP + TN) + (TN + FN))
    assert c.accuracy_paper == pytest.approx((2 + 2) / ((2 + 3) + (3 + 1)))
    per = [(w.index, w.tp, w.fp, w.fn, w.tn, w.ignored) for w in r.rows]
    assert per == [(0, 1, 1, 1, 0, 0), (1, 0, 0, 0, 1, 0), (2, 0, 1, 0, 0, 0),
                   (3, 0, 0, 0, 1, 1), (4, 1, 0, 0, 0, 0), (5, 0, 0, 0, 1, 0)]
    assert r.rows[0].missed_target_ids == [2]
    assert r.rows[0].matches[0].target_id == 1
    assert r.rows[0].matches[0].iou == pytest.approx(81 / 119)


def test_without_dedup_a_repeated_cluster_is_a_duplicate_fp():
    dets, truth = hand_case()
    r = score_windows(dets, truth, dataclasses.replace(CFG, dedup_cluster_id=False))
    assert (r.counts.tp, r.counts.fp, r.counts.fp_duplicate) == (2, 3, 1)
    assert r.rows[4].fp == 1 and r.rows[4].tn == 0


def test_no_truth_at_all_scores_nothing():
    r = score_windows([det(10, (0, 0, 5, 5))], [], CFG)
    assert not r.has_truth
    assert r.counts.windows == 0 and r.counts.unscored_detections == 1
    assert r.precision is None and r.recall is None and r.accuracy is None
    assert "no ground truth" in format_table(r)


def test_no_detections():
    truth = [TruthSample(t, (tgt(1, (10, 10, 20, 20)),)) for t in range(0, 66_000, 10_000)]
    truth += [TruthSample(t, ()) for t in range(66_000, 99_000, 10_000)]
    r = score_windows([], truth, CFG)
    assert (r.counts.tp, r.counts.fp, r.counts.fn, r.counts.tn) == (0, 0, 2, 1)
    assert r.precision is None and r.recall == 0.0 and r.accuracy == pytest.approx(1 / 3)


def test_empty_scene_without_detections_is_all_true_negatives():
    truth = [TruthSample(t, ()) for t in range(0, 330_000, 10_000)]
    r = score_windows([], truth, CFG)
    assert r.counts.tn == 10 and r.accuracy == 1.0 and r.precision is None


def test_distractor_alone_without_detection_is_tn():
    truth = [TruthSample(0, (tgt(9, (0, 0, 9, 9), kind=TargetKind.DISTRACTOR),))]
    assert score_windows([], truth, CFG).counts.tn == 1


def test_box_of_the_nearest_truth_sample_is_used():
    truth = [TruthSample(0, (tgt(1, (0, 0, 10, 10)),)),
             TruthSample(20_000, (tgt(1, (50, 0, 60, 10)),))]
    late = score_windows([det(19_000, (50, 0, 60, 10))], truth, CFG)
    early = score_windows([det(1_000, (50, 0, 60, 10))], truth, CFG)
    assert (late.counts.tp, late.counts.fp) == (1, 0)
    assert (early.counts.tp, early.counts.fp, early.counts.fn) == (0, 1, 1)


def test_hungarian_beats_greedy_and_is_one_to_one():
    cfg = dataclasses.replace(CFG, centre_margin_px=0.0)
    truth = [TruthSample(0, (tgt(1, (0, 0, 10, 10)), tgt(2, (4, 0, 14, 10))))]
    # d1 fits both (IoU .82 with 1, .54 with 2); d2 fits only 1 (IoU .40): greedy-by-IoU gives
    # 1-d1 and leaves 2 unmatched; the maximum matching is 1-d2, 2-d1
    dets = [det(100, (1, 0, 11, 10)), det(200, (0, 0, 4, 10))]
    r = score_windows(dets, truth, cfg)
    assert (r.counts.tp, r.counts.fp, r.counts.fn) == (2, 0, 0)
    assert {(m.target_id, m.detection_index) for m in r.rows[0].matches} == {(1, 1), (2, 0)}


def test_matching_maximises_the_pairs_before_the_iou():
    # four people in a row, 6 px apart: a neighbour's exact box fits by the centre rule
    # (IoU .25); d fits only person A. The most pairs: D-c, C-b, B-a, A-d (4 TP, total
    # weight 8.89 at 2 + IoU); a fixed 2 + IoU preferred A-a, B-b, C-c (9.0): 3 TP, 1 FN, 1 FP
    xs = (0, 6, 12, 18)
    truth = [TruthSample(0, tuple(tgt(k + 1, (x, 0, x + 10, 10)) for k, x in enumerate(xs)))]
    dets = [det(100, (x, 0, x + 10, 10)) for x in xs[:3]] + [det(100, (-4, 0, 2, 10))]
    r = score_windows(dets, truth, CFG)
    assert (r.counts.tp, r.counts.fp, r.counts.fn) == (4, 0, 0)
    assert {(m.target_id, m.detection_index) for m in r.rows[0].matches} == {
        (1, 3), (2, 0), (3, 1), (4, 2)}


def test_centre_rule_matches_small_detection_inside_big_box():
    truth = [TruthSample(0, (tgt(1, (0, 0, 70, 30), kind=TargetKind.VEHICLE),))]
    small = det(100, (30, 10, 40, 20))  # IoU 100/2100 < 0.3, but the centre is inside
    assert iou(small.box_px, truth[0].targets[0].box_px) < 0.3
    assert score_windows([small], truth, CFG).counts.tp == 1
    beside = det(100, (76, 10, 86, 20))  # centre x = 81 > 70 + 5
    assert score_windows([beside], truth, CFG).counts.fp == 1


def test_counts_add_and_table_lists_every_set():
    dets, truth = hand_case()
    r = score_windows(dets, truth, CFG, label="day")
    both = r.merged(score_windows([], truth, CFG), "all")
    # alone, no detections: W0 FN 2, W4 FN 1; W1, W2 (bush), W3 (don't-care), W5 TN
    assert both.counts.tn == 3 + 4 and both.counts.fn == 1 + 3
    text = format_table({"day": r, "all": both})
    assert "day" in text and "all" in text and "0.500" in text
    assert r.to_json()["metrics"]["precision"] == 0.5
