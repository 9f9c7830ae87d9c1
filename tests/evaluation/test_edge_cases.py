"""Edges found in an audit of the evaluation path, each with an input whose answer is known:
annotation files that are not what they claim, a TP without its error, alerts outside the
annotated time, one annotation given to several flights, a campaign flight that was cut."""

from __future__ import annotations

import importlib.util
import json
import math
from pathlib import Path

import numpy as np
import pytest

from payload.alerts import AlertKind
from payload.errors import CorruptFileError, SourceError
from payload.evaluation import evaluate_log, load_log, pool
from payload.evaluation.cli import main
from payload.evaluation.groundtruth import read_annotations
from payload.records import RecordingInfo, TruthSample
from tests.evaluation._logs import alert, det, hand_flight, tgt, track, write_log


def _no_nan(token: str) -> None:
    raise AssertionError(f"{token} is not JSON")


# ---- annotation files --------------------------------------------------------------------

def test_a_non_utf8_annotation_is_named_not_a_traceback(tmp_path, capsys):
    # a CSV saved as Latin-1 (an accent in a comment) raised a bare UnicodeDecodeError, which
    # names no file, and `payload score` died with a traceback instead of exit 2
    gt = tmp_path / "latin.csv"
    gt.write_bytes("# annotated by Jos\xe9\nt_us,target_id,x0,y0,x1,y1\n0,1,2,3,4,9\n"
                   .encode("latin-1"))
    with pytest.raises(CorruptFileError, match="latin.csv.*not UTF-8"):
        read_annotations(gt)
    js = tmp_path / "latin.json"
    js.write_bytes('{"schema": "uas_payload.annotations", "note": "Jos\xe9"}'.encode("latin-1"))
    with pytest.raises(CorruptFileError, match="latin.json"):
        read_annotations(js)
    _, dets, tracks, alerts = hand_flight()
    log = tmp_path / "rec.mcap"
    write_log(log, [], dets, tracks, alerts)
    assert main([str(log), "--truth", str(gt)]) == 2
    assert "latin.csv" in capsys.readouterr().err


def test_a_csv_with_a_byte_order_mark_reads(tmp_path):
    # spreadsheets' "CSV UTF-8" starts with a BOM: the header's first column was
    # '\ufefft_us' and the file was refused as lacking t_us
    gt = tmp_path / "excel.csv"
    gt.write_bytes(b"\xef\xbb\xbft_us,target_id,x0,y0,x1,y1\n0,1,2,3,4,9\n")
    (s,) = read_annotations(gt).samples
    assert s.t_us == 0 and s.targets[0].box_px == (2.0, 3.0, 4.0, 9.0)


def test_an_unreadable_npy_is_named(tmp_path):
    dt = np.dtype([("ts", "<u8"), ("x", "<f4"), ("y", "<f4"), ("w", "<f4"), ("h", "<f4"),
                   ("class_id", "u1")])
    good = tmp_path / "good_bbox.npy"
    np.save(good, np.zeros(3, dtype=dt))
    cut = tmp_path / "cut_bbox.npy"
    cut.write_bytes(good.read_bytes()[:-10])  # copied while being written
    junk = tmp_path / "junk_bbox.npy"
    junk.write_bytes(b"not numpy at all")
    np.savez(tmp_path / "z.npz", a=np.zeros(3, dtype=dt))
    zipped = tmp_path / "zip_bbox.npy"
    zipped.write_bytes((tmp_path / "z.npz").read_bytes())
    for p in (cut, junk, zipped):  # were ValueError / AttributeError naming no file
        with pytest.raises(CorruptFileError, match=p.name):
            read_annotations(p)


def _ann_json(path: Path, targets: list[dict], version: object = 1) -> Path:
    path.write_text(json.dumps({"schema": "uas_payload.annotations", "version": version,
                                "samples": [{"t_us": 0, "targets": targets}]}))
    return path


def test_json_visible_must_be_a_boolean(tmp_path):
    box = [1, 2, 11, 12]
    p = tmp_path / "a.json"
    for flag, want in ((False, False), (True, True), (0, False), (1, True)):
        _ann_json(p, [{"target_id": 1, "box_px": box, "visible": flag}])
        assert read_annotations(p).samples[0].targets[0].visible is want
    # the string "false" was bool("false") = True: an occluded target scored as visible
    _ann_json(p, [{"target_id": 1, "box_px": box, "visible": "false"}])
    with pytest.raises(CorruptFileError, match="sample 0.*not a boolean"):
        read_annotations(p)


def test_json_without_a_usable_version_is_named(tmp_path):
    p = _ann_json(tmp_path / "v.json", [], version=None)  # was int(None): a TypeError
    with pytest.raises(SourceError, match="v.json: not a uas_payload.annotations v1"):
        read_annotations(p)


def test_a_target_annotated_twice_at_one_instant_is_refused(tmp_path):
    # a repeated row made two truth boxes of one id: py-motmetrics counted 40 objects for 20
    # boxes, MOTA halved and IDF1 = 1.81 (above 1)
    gt = tmp_path / "dup.csv"
    gt.write_text("t_us,target_id,x0,y0,x1,y1\n0,1,10,10,20,20\n0,2,30,30,40,40\n"
                  "10000,1,10,10,20,20\n0,1,10,10,20,20\n")
    with pytest.raises(CorruptFileError, match=r"dup.csv.*line 5: target 1 annotated twice "
                                               r"at t_us 0 \(also at line 2\)"):
        read_annotations(gt)
    box = [10, 10, 20, 20]
    p = _ann_json(tmp_path / "dup.json", [{"target_id": 3, "box_px": box},
                                          {"target_id": 3, "box_px": box}])
    with pytest.raises(CorruptFileError, match="sample 0: target 3 annotated twice"):
        read_annotations(p)


# ---- figures -----------------------------------------------------------------------------

def test_every_tp_has_its_centroid_error(tmp_path):
    # GIVEN a person that enters at 170 ms (truth every 10 ms from 100 ms) and a detection
    # on it at 165 ms, the start of window 5 (165..198 ms), matched there with the 170 ms box
    truth = [TruthSample(t, (tgt(1, (10, 10, 20, 20)),) if t >= 170_000 else ())
             for t in range(100_000, 200_000, 10_000)]
    path = tmp_path / "enter.mcap"
    write_log(path, truth, [det(165_000, (11, 10, 21, 20))], {}, [])
    ev = evaluate_log(load_log(path))
    # THEN the TP has its error (1 px); before, the log's nearest sample (160 ms, a tie,
    # the earlier one, in window 4) lacked the person and the TP had no error at all
    assert ev.detection.counts.tp == 1
    assert ev.det_err_px == [pytest.approx(1.0)]


def test_a_tp_error_is_taken_from_the_box_the_scoring_matched_not_an_unknown_one(tmp_path):
    # GIVEN a person annotated every 10 ms in window 0, its box unknown (NaN) at 30 ms, and a
    # detection at 31 ms 1 px off its box: the scoring matches it with the 20 ms box (a
    # sample without a box gives none)
    nan = math.nan
    truth = [TruthSample(t, (tgt(1, (nan, nan, nan, nan) if t == 30_000 else (10, 10, 20, 20)),))
             for t in range(0, 40_000, 10_000)]
    path = tmp_path / "unknown_last.mcap"
    write_log(path, truth, [det(31_000, (11, 10, 21, 20))], {}, [])
    ev = evaluate_log(load_log(path))
    # THEN its error is 1 px from that box; before, the 30 ms sample's NaN box made it NaN,
    # and the mean and median of every pooled detection error NaN with it
    assert ev.detection.counts.tp == 1
    assert ev.det_err_px == [pytest.approx(1.0)]


def test_an_alert_outside_the_annotated_time_is_not_judged(tmp_path):
    # GIVEN the hand flight's truth (0..190 ms, 0.2 s), a true alert at 40 ms on track 1 and
    # an alert at 5 s, long after the annotated time, on a track where nothing was at 190 ms
    truth, dets, tracks, _ = hand_flight()
    tracks = {**tracks, 5_000_000: [track(7, 5_000_000, (300, 200, 310, 210))]}
    alerts = [alert(1, 40_000, AlertKind.INTRUDER_NEW, 1),
              alert(2, 5_000_000, AlertKind.INTRUDER_NEW, 7)]
    path = tmp_path / "alerts.mcap"
    write_log(path, truth, dets, tracks, alerts)
    a = pool([evaluate_log(load_log(path))])["all"].to_json()["alerts"]
    # THEN it is counted but not judged against the 190 ms truth, and the 0.2 s of truth
    # hold no false alert (before: 1 false alert, 18 000 per hour)
    assert (a["intruder_new"], a["false"], a["false_per_hour"]) == (2, 0, 0.0)


# ---- payload score: which flights ---------------------------------------------------------

def test_truth_is_refused_for_a_folder_of_several_flights(tmp_path, capsys):
    _, dets, tracks, alerts = hand_flight()
    folder = tmp_path / "flights"
    folder.mkdir()
    for name in ("a.mcap", "b.mcap"):
        write_log(folder / name, [], dets, tracks, alerts)
    gt = tmp_path / "gt.csv"
    gt.write_text("t_us,target_id,x0,y0,x1,y1\n0,1,10,10,20,20\n")
    # one recording's annotation scored two flights, exit 0, when given as their folder
    assert main([str(folder), "--truth", str(gt)]) == 2
    err = capsys.readouterr().err
    assert "--truth annotates one recording" in err and "2 flights" in err
    only = tmp_path / "one"
    only.mkdir()
    write_log(only / "a.mcap", [], dets, tracks, alerts)
    assert main([str(only), "--truth", str(gt)]) == 0  # a folder of one flight is fine


def test_a_log_given_twice_is_scored_once(tmp_path, capsys):
    path = tmp_path / "hand.mcap"
    write_log(path, *hand_flight())
    assert main(["--json", str(path)]) == 0
    once = json.loads(capsys.readouterr().out)["groups"]["all"]
    # the file and its folder (or the file twice): was 2 logs, TP 6, 0.4 s
    assert main(["--json", str(path), str(tmp_path)]) == 0
    twice = json.loads(capsys.readouterr().out)["groups"]["all"]
    assert twice["logs"] == once["logs"] == 1
    assert twice["detection"] == once["detection"] and twice["duration_s"] == once["duration_s"]


# ---- campaign -------------------------------------------------------------------------------

def _fake_run(monkeypatch, **summary_fields):
    """payload.runner.run replaced: writes the hand log, returns a summary with the fields."""
    import payload.runner as runner

    def fake(cfg, out, *a, **k):
        write_log(Path(out), *hand_flight())
        s = runner.RunSummary(Path(out), RecordingInfo("sim", "sim", 346, 260))
        for key, v in summary_fields.items():
            setattr(s, key, v)
        return s

    monkeypatch.setattr(runner, "run", fake)


def test_ctrl_c_in_a_one_process_campaign_stops_it(tmp_path, monkeypatch):
    from payload.evaluation.campaign import Case, run_cases

    # with --jobs 1 the flight runs in the campaign's own process: the runner catches the
    # Ctrl-C and returns an interrupted summary. That cut flight was scored as a whole one
    # and the next case flown: Ctrl-C never stopped the campaign
    _fake_run(monkeypatch, interrupted=True)
    cases = [Case("full", "day", "hover", s, 1.0) for s in (1, 2)]
    with pytest.raises(KeyboardInterrupt):
        run_cases(cases, tmp_path, jobs=1)
    assert [p.name for p in tmp_path.glob("*.mcap")] == [f"{cases[0].name}.mcap"]


def test_a_flight_that_lost_its_log_or_source_is_a_failed_case(tmp_path, monkeypatch):
    from payload.evaluation.campaign import Case, run_one

    case = Case("full", "day", "hover", 1, 1.0)
    _fake_run(monkeypatch, recorder={"error": "OSError: [Errno 28] No space left on device"})
    o = run_one((case, str(tmp_path)))  # was a success: the cut flight scored as a short one
    assert o.evaluation is None and o.error is not None and "No space left" in o.error
    _fake_run(monkeypatch, source_error=CorruptFileError("sim", 5, "stream broke"))
    o = run_one((case, str(tmp_path)))
    assert o.evaluation is None and o.error is not None and "stream broke" in o.error
    _fake_run(monkeypatch)
    o = run_one((case, str(tmp_path)))
    assert o.error is None and o.evaluation is not None and o.evaluation.detection.counts.tp == 3


# ---- scripts/eval_detection.py ---------------------------------------------------------

def test_eval_detection_json_has_no_nan(monkeypatch, capsys):
    spec = importlib.util.spec_from_file_location(
        "eval_detection", Path(__file__).resolve().parents[2] / "scripts" / "eval_detection.py")
    assert spec is not None and spec.loader is not None
    ed = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(ed)
    from payload.campaign import CaseResult
    from payload.scoring import score_windows

    # --labels on a scene without distractors (sim.n_distractors=0): that class's keep rate
    # is 0/0 = NaN, which json.dumps printed as NaN, not JSON
    def fake(lighting, seed, duration, motion, overrides, labels):
        return CaseResult(lighting, seed, motion, score_windows([], []), 10, 0, 0.1,
                          {"target": 0.9, "distractor": math.nan})

    monkeypatch.setattr(ed, "run_case", fake)
    assert ed.main(["--json", "--jobs", "1", "--lighting", "day", "--seeds", "1",
                    "--labels"]) == 0
    (row,) = json.loads(capsys.readouterr().out, parse_constant=_no_nan)
    assert row["apm_keep"] == {"target": 0.9, "distractor": None}


def test_campaign_busy_time_is_the_pipelines_not_the_sink_threads():
    from payload.evaluation.campaign import pipeline_busy_s

    stages = [{"stage": "apm", "busy_ns": 2_000_000_000}, {"stage": "tracking", "busy_ns": 10**9},
              {"stage": "tracker", "busy_ns": 9 * 10**8},  # inside "tracking"
              {"stage": "frame_worker", "busy_ns": 5 * 10**9},  # another thread (before: counted)
              {"stage": "zenoh", "busy_ns": 10**9}, {"stage": "mavlink", "busy_ns": 10**9},
              {"stage": "recorder", "busy_ns": 10**9}]
    assert pipeline_busy_s(stages) == 3.0


def test_samples_with_an_unknown_box_are_not_scored_as_misses_or_false_alerts(tmp_path):
    # GIVEN a walker whose box is known for 10 samples, then unknown (NaN: an annotation
    # without a box) for 10 more, a track on it throughout and an alert during the unknown
    # part
    nan = math.nan
    box = (100, 100, 110, 120)
    truth = [TruthSample(t, (tgt(1, box if t < 100_000 else (nan, nan, nan, nan)),))
             for t in range(0, 200_000, 10_000)]
    tracks = {t: [track(7, t, box, geo_en=(0.0, 0.0))] for t in range(0, 200_000, 10_000)}
    alerts = [alert(1, 150_000, AlertKind.INTRUDER_NEW, 7)]
    path = tmp_path / "unknown_box.mcap"
    write_log(path, truth, [det(t, box) for t in range(0, 200_000, 10_000)], tracks, alerts)
    ev = evaluate_log(load_log(path))
    # THEN only the 10 samples with a box are judged: all held, none missed, and the alert
    # (on the walker whose box is unknown then) is not a false one
    assert ev.target_samples == 10 and len(ev.track_err_px) == 10
    assert ev.mot is not None and ev.mot["num_objects"] == 10
    assert ev.mot["num_misses"] == 0 and ev.mot["num_false_positives"] == 0
    assert ev.false_alerts == 0
