"""MOT samples by cause (payload.tracking.breakdown) on constructed tracks and truth."""

from __future__ import annotations

import math

from payload.records import TargetKind, TargetTruth, TruthSample
from payload.track import Track, TrackStatus
from payload.tracking.breakdown import CATEGORIES, mot_breakdown, pooled
from payload.tracking.metrics import mot_metrics

_COV = tuple(tuple(float(i == j) for j in range(4)) for i in range(4))


def _trk(tid: int, box: tuple[float, float, float, float], status: TrackStatus) -> Track:
    cx, cy = (box[0] + box[2]) / 2, (box[1] + box[3]) / 2
    return Track(track_id=tid, t_us=0, state=(cx, cy, 0.0, 0.0), covariance=_COV,  # type: ignore[arg-type]
                 box_px=box, status=status, hits=20, age_us=0)


def _tgt(tid: int, box: tuple[float, float, float, float],
         kind: TargetKind = TargetKind.PERSON) -> TargetTruth:
    return TargetTruth(tid, kind, box, (0.0, 0.0, 0.0), (0.0, 0.0), True)


def test_every_sample_lands_in_its_cause() -> None:
    # GIVEN one truth sample: five intruders and a distractor
    truth = [TruthSample(5_000, (
        _tgt(1, (10, 10, 30, 30)),       # matched (same box)
        _tgt(2, (100, 10, 120, 30)),     # a confirmed track on it at IoU 0.1
        _tgt(3, (200, 10, 220, 30)),     # only a tentative track
        _tgt(4, (10, 100, 30, 120)),     # only a coasting track
        _tgt(5, (100, 100, 120, 120)),   # nothing near it
        _tgt(-1, (200, 100, 260, 160), TargetKind.DISTRACTOR),
    ))]
    tracks = {0: [
        _trk(1, (10, 10, 30, 30), TrackStatus.CONFIRMED),
        _trk(2, (104, 14, 134, 44), TrackStatus.CONFIRMED),   # centre (119, 29): in target 2
        _trk(3, (200, 10, 220, 30), TrackStatus.TENTATIVE),
        _trk(4, (12, 100, 32, 120), TrackStatus.COASTING),
        _trk(5, (220, 120, 240, 140), TrackStatus.CONFIRMED),  # on the distractor
        _trk(6, (300, 200, 320, 220), TrackStatus.CONFIRMED),  # background
    ]}
    got = mot_breakdown(tracks, truth)
    # THEN each sample has its cause ...
    assert got == {"matched": 1, "miss_no_track": 1, "miss_confirmed_low_iou": 1,
                   "miss_tentative": 1, "miss_coasting": 1, "fp_on_target": 1,
                   "fp_background": 1, "fp_distractor": 1}
    # ... and the counts add up to py-motmetrics' misses and false positives
    m = mot_metrics(tracks, truth)
    assert sum(v for k, v in got.items() if k.startswith("miss")) == m["num_misses"] == 4
    assert sum(v for k, v in got.items() if k.startswith("fp")) == m["num_false_positives"] == 3


def test_stale_track_lists_are_no_tracks_and_pooling_sums() -> None:
    truth = [TruthSample(200_000, (_tgt(1, (10, 10, 30, 30)),))]
    tracks = {0: [_trk(1, (10, 10, 30, 30), TrackStatus.CONFIRMED)]}  # 200 ms old: no output
    got = mot_breakdown(tracks, truth, max_lag_us=50_000)
    assert got["miss_no_track"] == 1 and got["matched"] == 0
    total = pooled([got, got])
    assert total["miss_no_track"] == 2 and set(total) == set(CATEGORIES)


def test_tracking_table_breakdown_adds_up_to_the_mot_terms(tmp_path) -> None:
    # GIVEN the hand-worked log (docs/evaluation/README.md) as one day flight
    import importlib.util
    from pathlib import Path

    from payload.evaluation import evaluate_log, load_log
    from payload.evaluation.campaign import Case, CaseOutcome
    from payload.records import Lighting
    from tests.evaluation._logs import hand_flight, write_log

    spec = importlib.util.spec_from_file_location(
        "tracking_table", Path(__file__).resolve().parents[2] / "scripts" / "tracking_table.py")
    assert spec is not None and spec.loader is not None
    tt = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(tt)
    path = tmp_path / "day.mcap"
    write_log(path, *hand_flight(), lighting=Lighting.DAY)
    ev = evaluate_log(load_log(path))
    rows = tt.breakdown_rows([CaseOutcome(Case("full", "day", "hover", 1, 0.2), str(path), ev)])
    # THEN one row for day whose misses and false positives are py-motmetrics' own
    assert [r["set"] for r in rows] == ["day"]
    r = rows[0]
    assert ev.mot is not None
    assert sum(v for k, v in r.items() if k.startswith("miss")) == ev.mot["num_misses"]
    assert sum(v for k, v in r.items() if k.startswith("fp")) == ev.mot["num_false_positives"]
    assert r["matched"] == ev.mot["num_matches"] + ev.mot["num_switches"]
    assert "miss_no_track" in tt.format_breakdown(rows).splitlines()[0]


def test_a_sample_whose_visible_box_is_unknown_gives_no_frame_here_either() -> None:
    # GIVEN a walker tracked at 0 and 30 ms, its box unknown (NaN: an annotation without
    # one) at 10 ms, only a tentative track on it at 20 ms, and at 30 ms a track on a bush
    nan = math.nan
    a, bush = (10.0, 10.0, 30.0, 30.0), (200.0, 100.0, 260.0, 160.0)
    truth = [TruthSample(0, (_tgt(1, a),)), TruthSample(10_000, (_tgt(1, (nan, nan, nan, nan)),)),
             TruthSample(20_000, (_tgt(1, a),)),
             TruthSample(30_000, (_tgt(1, a), _tgt(-1, bush, TargetKind.DISTRACTOR)))]
    tracks = {0: [_trk(1, a, TrackStatus.CONFIRMED)], 10_000: [_trk(1, a, TrackStatus.CONFIRMED)],
              20_000: [_trk(2, a, TrackStatus.TENTATIVE)],
              30_000: [_trk(1, a, TrackStatus.CONFIRMED),
                       _trk(3, (210, 110, 230, 130), TrackStatus.CONFIRMED)]}
    got = mot_breakdown(tracks, truth, max_lag_us=5_000)
    # THEN the 10 ms sample is left out, as mot_metrics leaves it out, and every other
    # sample is judged with its own tracks (before: ValueError from a zip of the truth
    # samples with the shorter list of frames)
    m = mot_metrics(tracks, truth, max_lag_us=5_000)
    assert m["num_frames"] == 3
    assert got == {**dict.fromkeys(CATEGORIES, 0), "matched": 2, "miss_tentative": 1,
                   "fp_distractor": 1}
    assert sum(v for k, v in got.items() if k.startswith("miss")) == m["num_misses"] == 1
    assert sum(v for k, v in got.items() if k.startswith("fp")) == m["num_false_positives"] == 1
