"""hota_metrics (TrackEval) against answers worked out from the HOTA paper's definitions.

Luiten et al. 2021: at a threshold alpha, DetA = |TP| / (|TP| + |FN| + |FP|) and
AssA = (1/|TP|) sum over TPs c of A(c), A(c) = |TPA(c)| / (|TPA(c)| + |FNA(c)| + |FPA(c)|);
HOTA_alpha = sqrt(DetA * AssA); the reported figure is the mean over alpha = 0.05..0.95.
"""

from __future__ import annotations

import sys

import numpy as np
import pytest

from payload.records import TargetKind, TargetTruth, TruthSample
from payload.track import Track, TrackStatus
from payload.tracking import hota as hota_mod
from payload.tracking.hota import HotaUnavailableError, combine_hota, hota_metrics, trackeval_data
from payload.tracking.metrics import iou_matrix

I4 = tuple(tuple(float(i == j) for j in range(4)) for i in range(4))
BOX = (10.0, 10.0, 20.0, 20.0)
ALPHAS = np.arange(1, 20) * 0.05
S = 100_000  # truth period (µs)


def _gt(tid: int, box, visible: bool = True, kind: TargetKind = TargetKind.PERSON):
    return TargetTruth(tid, kind, box, (0.0, 0.0, 0.0), (0.0, 0.0), visible)


def _tr(tid: int, t_us: int, box, status: TrackStatus = TrackStatus.CONFIRMED) -> Track:
    cx, cy = (box[0] + box[2]) / 2, (box[1] + box[3]) / 2
    return Track(tid, t_us, (cx, cy, 0.0, 0.0), I4, box, status, 5, 0)  # type: ignore[arg-type]


def _one_target(n: int, box=BOX) -> list[TruthSample]:
    return [TruthSample(k * S, (_gt(1, box),)) for k in range(n)]


def test_perfect_tracking_is_one() -> None:
    truth = [TruthSample(k * S, (_gt(1, BOX), _gt(2, (50.0, 50.0, 60.0, 70.0)),
                                 _gt(9, (90.0, 0.0, 99.0, 9.0), kind=TargetKind.DISTRACTOR)))
             for k in range(6)]
    tracks = {k * S: [_tr(4, k * S, BOX), _tr(7, k * S, (50.0, 50.0, 60.0, 70.0))]
              for k in range(6)}
    m = hota_metrics(tracks, truth, max_lag_us=0)
    assert (m["hota"], m["deta"], m["assa"], m["loca"]) == pytest.approx((1.0, 1.0, 1.0, 1.0))
    assert (m["num_gt_dets"], m["num_tracker_dets"]) == (12, 12)  # the distractor is left out


def test_one_id_switch_halfway_gives_sqrt_half() -> None:
    # GIVEN one target over 10 samples, IoU 1, track id 1 for the first 5 and id 2 after.
    # THEN every sample is a TP at every alpha (DetA = 1); each TP's pair (target, 1) or
    # (target, 2) has TPA = 5, FNA = 10 - 5 (the target's other samples), FPA = 0:
    # A = 5/10, AssA = 0.5, HOTA = sqrt(0.5).
    truth = _one_target(10)
    tracks = {k * S: [_tr(1 if k < 5 else 2, k * S, BOX)] for k in range(10)}
    m = hota_metrics(tracks, truth, max_lag_us=0)
    assert m["deta"] == pytest.approx(1.0)
    assert m["assa"] == pytest.approx(0.5)
    assert m["hota"] == pytest.approx(np.sqrt(0.5))
    assert m["per_alpha"]["HOTA_TP"] == [10.0] * 19


def test_partial_overlap_is_swept_over_alpha() -> None:
    # GIVEN a track of IoU 0.52 with its target in all 4 samples (no switch).
    # THEN alphas 0.05..0.50 (10 of 19) see 4 TPs (DetA = AssA = HOTA = 1) and alphas
    # 0.55..0.95 see 4 FN + 4 FP (DetA = 0, AssA = 0): means 10/19. LocA is 0.52 where
    # there are TPs; TrackEval reports 1 at alphas without any (its max(1e-10, .) ratio).
    truth = _one_target(4, (0.0, 0.0, 10.0, 10.0))
    tracks = {k * S: [_tr(3, k * S, (0.0, 0.0, 10.0, 5.2))] for k in range(4)}
    m = hota_metrics(tracks, truth, max_lag_us=0)
    assert m["deta"] == pytest.approx(10 / 19)
    assert m["assa"] == pytest.approx(10 / 19)
    assert m["hota"] == pytest.approx(10 / 19)
    assert m["loca"] == pytest.approx((10 * 0.52 + 9 * 1.0) / 19)
    assert m["hota_alpha0"] == pytest.approx(1.0)


def test_empty_tracker_output_is_zero() -> None:
    m = hota_metrics({}, _one_target(5), max_lag_us=0)
    assert (m["hota"], m["deta"], m["assa"]) == (0.0, 0.0, 0.0)
    assert m["num_gt_dets"] == 5
    assert m["target_minutes"] == pytest.approx(5 * 0.1 / 60)
    # tentative tracks are not reported: still nothing to score
    tent = {k * S: [_tr(1, k * S, BOX, TrackStatus.TENTATIVE)] for k in range(5)}
    assert hota_metrics(tent, _one_target(5), max_lag_us=0)["hota"] == 0.0


def test_stale_output_counts_as_missing() -> None:
    # output only at t=0: with max_lag 50 ms the truth samples at 100..400 ms see nothing
    m = hota_metrics({0: [_tr(1, 0, BOX)]}, _one_target(5), max_lag_us=50_000)
    assert m["per_alpha"]["HOTA_TP"][0] == 1.0
    assert m["deta"] == pytest.approx(1 / 5)


def test_data_dict_renumbers_ids_per_sequence() -> None:
    d = trackeval_data([([17, 42], [BOX, (30.0, 30.0, 40.0, 40.0)], [9], [BOX]),
                        ([42], [(30.0, 30.0, 40.0, 40.0)], [], [])])
    assert [a.tolist() for a in d["gt_ids"]] == [[0, 1], [1]]
    assert [a.tolist() for a in d["tracker_ids"]] == [[0], []]
    assert d["similarity_scores"][0].tolist() == [[1.0], [0.0]]
    assert d["similarity_scores"][1].shape == (1, 0)
    assert (d["num_gt_dets"], d["num_tracker_dets"], d["num_gt_ids"],
            d["num_tracker_ids"], d["num_timesteps"]) == (3, 1, 2, 1, 2)


def _random_run(seed: int, n_frames: int = 40, n_targets: int = 3, id_offset: int = 0,
                t0_us: int = 0) -> tuple[dict[int, list[Track]], list[TruthSample]]:
    """Targets 100 px apart (a track can overlap only its own target); each sample: the target
    is missed with p 0.15, else tracked by a jittered box under one of two ids; false positives
    far from every target with p 0.2."""
    rng = np.random.default_rng(seed)
    truth, tracks = [], {}
    for k in range(n_frames):
        t = t0_us + k * S
        gts, hyps = [], []
        for j in range(n_targets):
            box = (100.0 * j, 0.0, 100.0 * j + 20.0, 20.0)
            gts.append(_gt(id_offset + j + 1, box))
            if rng.random() < 0.15:
                continue
            dx, dy = rng.uniform(-9, 9, 2)
            tid = id_offset + 10 * (j + 1) + int(rng.random() < 0.3)
            hyps.append(_tr(tid, t, (box[0] + dx, dy, box[2] + dx, 20.0 + dy)))
        if rng.random() < 0.2:
            hyps.append(_tr(id_offset + 99, t, (50.0, 500.0, 60.0, 510.0)))
        truth.append(TruthSample(t, tuple(gts)))
        tracks[t] = hyps
    return tracks, truth


def _paper_hota(tracks: dict[int, list[Track]], truth: list[TruthSample]
                ) -> tuple[float, float, float]:
    """DetA / AssA / HOTA from the paper's definitions, for runs where each track box can
    overlap one target only (so the TPs at alpha are exactly the pairs with IoU >= alpha)."""
    pairs, n_gt, n_tr = [], 0, 0
    gt_count: dict[int, int] = {}
    tr_count: dict[int, int] = {}
    for s in truth:
        hyp = tracks[s.t_us]
        n_gt, n_tr = n_gt + len(s.targets), n_tr + len(hyp)
        for g in s.targets:
            gt_count[g.target_id] = gt_count.get(g.target_id, 0) + 1
        for h in hyp:
            tr_count[h.track_id] = tr_count.get(h.track_id, 0) + 1
        sim = iou_matrix([g.box_px for g in s.targets], [h.box_px for h in hyp])
        for i, j in zip(*np.nonzero(sim > 0), strict=True):
            pairs.append((s.targets[i].target_id, hyp[j].track_id, sim[i, j]))
    det, ass, hot = [], [], []
    for a in ALPHAS:
        tp = [(g, t) for g, t, q in pairs if q >= a]
        deta = len(tp) / (n_gt + n_tr - len(tp))
        tpa: dict[tuple[int, int], int] = {}
        for c in tp:
            tpa[c] = tpa.get(c, 0) + 1
        assa = (sum(tpa[c] / (gt_count[c[0]] + tr_count[c[1]] - tpa[c]) for c in tp) / len(tp)
                if tp else 0.0)
        det.append(deta)
        ass.append(assa)
        hot.append(np.sqrt(deta * assa))
    return float(np.mean(det)), float(np.mean(ass)), float(np.mean(hot))


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_random_case_agrees_with_the_paper_definitions(seed: int) -> None:
    tracks, truth = _random_run(seed)
    m = hota_metrics(tracks, truth, max_lag_us=0)
    deta, assa, hota = _paper_hota(tracks, truth)
    assert 0.2 < m["hota"] < 0.95  # a case with misses, FPs and switches, not a trivial one
    assert m["deta"] == pytest.approx(deta, abs=1e-9)
    assert m["assa"] == pytest.approx(assa, abs=1e-9)
    assert m["hota"] == pytest.approx(hota, abs=1e-9)


def test_combine_equals_one_sequence_of_both_runs() -> None:
    # two runs with disjoint ids and times pooled by TrackEval's combine_sequences = the
    # two runs scored as one sequence (TP/FN/FP sum; AssA and LocA are TP-weighted means)
    a_tr, a_gt = _random_run(4)
    b_tr, b_gt = _random_run(5, id_offset=1000, t0_us=10_000_000)
    pooled = combine_hota([hota_metrics(a_tr, a_gt, max_lag_us=0),
                           hota_metrics(b_tr, b_gt, max_lag_us=0)])
    joint = hota_metrics({**a_tr, **b_tr}, a_gt + b_gt, max_lag_us=0)
    assert pooled is not None
    for k in ("hota", "deta", "assa", "loca", "num_gt_dets", "num_tracker_dets"):
        assert pooled[k] == pytest.approx(joint[k], abs=1e-9), k
    assert combine_hota([]) is None


def test_missing_trackeval_is_a_clear_error(monkeypatch: pytest.MonkeyPatch) -> None:
    hota_mod._hota_class.cache_clear()
    monkeypatch.setitem(sys.modules, "trackeval", None)  # import trackeval -> ImportError
    monkeypatch.setitem(sys.modules, "trackeval.metrics", None)
    try:
        assert not hota_mod.hota_available()
        with pytest.raises(HotaUnavailableError, match=r"trackeval.*pip install --no-deps"):
            hota_metrics({}, _one_target(2))
    finally:
        hota_mod._hota_class.cache_clear()


def test_import_prints_nothing(capsys: pytest.CaptureFixture[str],
                               monkeypatch: pytest.MonkeyPatch) -> None:
    # a fresh import of the package (it prints "Error importing BURST ..." without pycocotools)
    hota_mod._hota_class.cache_clear()
    for name in [m for m in sys.modules if m == "trackeval" or m.startswith("trackeval.")]:
        monkeypatch.delitem(sys.modules, name)
    try:
        assert hota_mod.hota_available()
        assert capsys.readouterr().out == ""
    finally:
        hota_mod._hota_class.cache_clear()
