"""mot_metrics on a tiny constructed case with hand-computed answers."""

from __future__ import annotations

import pytest

from payload.records import TargetKind, TargetTruth, TruthSample
from payload.track import Track, TrackStatus
from payload.tracking.metrics import mot_metrics

I4 = tuple(tuple(float(i == j) for j in range(4)) for i in range(4))
A_BOX = (10.0, 10.0, 20.0, 20.0)
B_BOX = (100.0, 50.0, 110.0, 60.0)


def _gt(tid: int, box, visible: bool = True, kind: TargetKind = TargetKind.PERSON):
    return TargetTruth(tid, kind, box, (0.0, 0.0, 0.0), (0.0, 0.0), visible)


def _tr(tid: int, t_us: int, box, status: TrackStatus = TrackStatus.CONFIRMED) -> Track:
    cx, cy = (box[0] + box[2]) / 2, (box[1] + box[3]) / 2
    return Track(tid, t_us, (cx, cy, 0.0, 0.0), I4, box, status, 5, 0)  # type: ignore[arg-type]


def test_hand_computed_mota_idf1_and_switches() -> None:
    # GIVEN targets A and B in 4 frames 1 s apart, and a distractor plus an invisible target
    # that must be ignored. Tracks: id 1 follows A throughout; B is id 2 in frames 0-1, id 3
    # in frame 2 (one switch), missed in frame 3; a false positive (id 5) in frame 1; a
    # tentative track sits on B in frame 3 (not reported, so still a miss).
    s = 1_000_000
    truth = [TruthSample(k * s, (_gt(1, A_BOX), _gt(2, B_BOX),
                                 _gt(7, (200.0, 200.0, 210.0, 210.0), kind=TargetKind.DISTRACTOR),
                                 _gt(8, (300.0, 10.0, 310.0, 20.0), visible=False)))
             for k in range(4)]
    far = (250.0, 100.0, 260.0, 110.0)
    tracks = {
        0: [_tr(1, 0, A_BOX), _tr(2, 0, B_BOX)],
        s: [_tr(1, s, A_BOX), _tr(2, s, B_BOX), _tr(5, s, far)],
        2 * s: [_tr(1, 2 * s, A_BOX), _tr(3, 2 * s, B_BOX)],
        3 * s: [_tr(1, 3 * s, A_BOX), _tr(4, 3 * s, B_BOX, TrackStatus.TENTATIVE)],
    }
    m = mot_metrics(tracks, truth, max_lag_us=0)
    # THEN 8 objects, 1 miss, 1 false positive, 1 switch: MOTA = 1 - 3/8
    assert m["num_objects"] == 8
    assert (m["num_misses"], m["num_false_positives"], m["num_switches"]) == (1, 1, 1)
    assert m["mota"] == pytest.approx(0.625)
    # IDF1: A<->1 (4 IDTP) and B<->2 (2 IDTP); 8 truth and 8 track detections: 12/16
    assert m["idf1"] == pytest.approx(0.75)
    # 8 visible target-seconds = 8/60 target-minutes, 1 switch -> 7.5 per target-minute
    assert m["target_minutes"] == pytest.approx(8 / 60)
    assert m["id_switches_per_target_minute"] == pytest.approx(7.5)


def test_stale_output_counts_as_missing_and_centre_matching() -> None:
    truth = [TruthSample(0, (_gt(1, A_BOX),)), TruthSample(100_000, (_gt(1, A_BOX),))]
    shifted = (14.0, 10.0, 24.0, 20.0)  # IoU 6/14 = 0.43; centres 4 px apart
    m = mot_metrics({0: [_tr(1, 0, shifted)]}, truth, max_lag_us=50_000)
    assert (m["num_matches"], m["num_misses"]) == (1, 1)  # second truth: output 100 ms old
    m = mot_metrics({0: [_tr(1, 0, shifted)]}, truth[:1], min_iou=0.5)
    assert m["num_matches"] == 0 and m["num_false_positives"] == 1
    m = mot_metrics({0: [_tr(1, 0, shifted)]}, truth[:1], match="centre", max_centre_px=5.0)
    assert m["num_matches"] == 1
    with pytest.raises(ValueError, match="match"):
        mot_metrics({}, truth, match="giou")


def test_a_track_on_a_hidden_target_is_dont_care_and_one_on_a_distractor_is_not() -> None:
    # GIVEN person 1 hidden under a crown (in the image, not visible), a visible person 2,
    # and a distractor (a crown) 3; a track on each
    hidden, crown = (50.0, 50.0, 66.0, 68.0), (200.0, 100.0, 280.0, 180.0)
    truth = [TruthSample(0, (_gt(1, hidden, visible=False), _gt(2, B_BOX),
                             _gt(3, crown, kind=TargetKind.DISTRACTOR)))]
    tracks = {0: [_tr(1, 0, hidden), _tr(2, 0, B_BOX), _tr(3, 0, crown)]}
    m = mot_metrics(tracks, truth, max_lag_us=0)
    # THEN the hidden one is neither a miss nor a false positive; the crown's track is an FP
    assert (m["num_objects"], m["num_matches"]) == (1, 1)
    assert (m["num_misses"], m["num_false_positives"]) == (0, 1)


def test_coasting_tracks_are_hypotheses_only_when_asked() -> None:
    # GIVEN target A with a confirmed track on it and a coasting track (a prediction with no
    # measurement) drifting 40 px away from it
    truth = [TruthSample(0, (_gt(1, A_BOX),))]
    drift = (50.0, 10.0, 60.0, 20.0)
    tracks = {0: [_tr(1, 0, A_BOX), _tr(2, 0, drift, TrackStatus.COASTING)]}
    # THEN by default only the confirmed track is scored (SORT's convention): a clean match
    m = mot_metrics(tracks, truth, max_lag_us=0)
    assert (m["num_matches"], m["num_false_positives"], m["mota"]) == (1, 0, 1.0)
    # AND with include_coasting (the operator's view) the prediction is a false positive
    m = mot_metrics(tracks, truth, max_lag_us=0, include_coasting=True)
    assert (m["num_matches"], m["num_false_positives"]) == (1, 1)
    assert m["mota"] == pytest.approx(0.0)


def test_switches_per_target_minute_are_undefined_without_target_time() -> None:
    # GIVEN a flight whose truth holds only a distractor (no visible intruder: no target
    # time at all), with a track on it
    crown = (200.0, 100.0, 280.0, 180.0)
    truth = [TruthSample(t, (_gt(3, crown, kind=TargetKind.DISTRACTOR),))
             for t in (0, 100_000)]
    m = mot_metrics({0: [_tr(1, 0, crown)], 100_000: [_tr(1, 100_000, crown)]}, truth)
    # THEN the rate is None, as the pooled figure is (before: 0.0, "no id switch per
    # minute" for a flight without a target to switch on)
    assert m["target_minutes"] == 0.0 and m["num_switches"] == 0
    assert m["id_switches_per_target_minute"] is None
