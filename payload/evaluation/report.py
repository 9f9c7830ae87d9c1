"""Terminal table and JSON document of an evaluation (``payload score``)."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

from payload.evaluation.metrics import GroupSummary, LogEvaluation

JSON_SCHEMA = "uas_payload.evaluation"
JSON_VERSION = 1


def _f(v: float | int | None, width: int = 6, digits: int = 3) -> str:
    if v is None:
        return "-".rjust(width)
    return f"{v:{width}.{digits}f}"


def format_summary(groups: Mapping[str, GroupSummary], evals: Sequence[LogEvaluation]) -> str:
    """One line per group; then the confusion matrix of ``all`` and every warning."""
    head = (f"{'set':<18} {'logs':>4} {'TP':>5} {'FP':>5} {'FN':>5} {'TN':>5} {'prec':>6} "
            f"{'recall':>6} {'F1':>6} {'acc':>6} {'MOTA':>6} {'IDF1':>6} {'HOTA':>6} "
            f"{'DetA':>6} {'AssA':>6} {'trk_px':>6} {'trk_m':>6} {'ttfd_s':>6} {'FA/h':>6}")
    lines = [head, "-" * len(head)]
    for name, g in groups.items():
        j = g.to_json()
        c, m = j["detection"]["counts"], j["detection"]["metrics"]
        trk = j["tracking"] or {}
        loc = j["localisation"]
        lines.append(
            f"{name:<18} {j['logs']:>4} {c['tp']:>5} {c['fp']:>5} {c['fn']:>5} {c['tn']:>5} "
            f"{_f(m['precision'])} {_f(m['recall'])} {_f(m['f1'])} {_f(m['accuracy'])} "
            f"{_f(trk.get('mota'))} {_f(trk.get('idf1'))} {_f(trk.get('hota'))} "
            f"{_f(trk.get('deta'))} {_f(trk.get('assa'))} {_f(loc['track_px']['median'], 6, 1)} "
            f"{_f(loc['track_m']['median'], 6, 2)} "
            f"{_f(j['time_to_first_detection_s']['median'], 6, 2)} "
            f"{_f(j['alerts']['false_per_hour'], 6, 1)}"
            + ("" if j["has_truth"] else f"  no ground truth: {c['detections']} detections, "
               f"{j['tracks_reported']} tracks, {j['alerts']['intruder_new']} intruder alerts"))
    if "all" in groups and groups["all"].has_truth:
        a = groups["all"].to_json()["detection"]["confusion_matrix"]["values"]
        lines += ["", "confusion matrix (all)     detected  not detected",
                  f"  actual intruder (obj)  {a[0][0]:>9} {a[0][1]:>13}",
                  f"  actual none            {a[1][0]:>9} {a[1][1]:>13}   (TN counts windows)"]
    lines += ["", "prec/recall/F1/acc: windowed detection scoring (docs/scoring.md); MOTA/IDF1: "
              "py-motmetrics; HOTA/DetA/AssA: TrackEval, means over IoU thresholds 0.05..0.95; "
              "trk_px / trk_m: median track error to truth (px / m); ttfd_s: "
              "median time to first detection; FA/h: false intruder alerts per hour"]
    for e in evals:
        for w in e.warnings:
            lines.append(f"WARNING {e.path}: {w}")
    return "\n".join(lines)


def finite_json(obj: Any) -> Any:
    """``obj`` with every NaN / infinity replaced by None (``null``).

    py-motmetrics divides by zero without a word (a log whose truth has no visible intruder:
    MOTA -inf, MOTP and IDR NaN), and ``json.dumps`` writes those as ``NaN`` / ``-Infinity``,
    which are not JSON: jq, JavaScript and most readers reject the whole report."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: finite_json(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [finite_json(v) for v in obj]
    return obj


def hota_json(h: dict[str, Any] | None) -> dict[str, Any] | None:
    """A log's HOTA result without the per-alpha arrays (the groups hold the pooled values)."""
    return None if h is None else {k: v for k, v in h.items() if k != "per_alpha"}


def to_json(groups: Mapping[str, GroupSummary], evals: Sequence[LogEvaluation],
            rows: bool = False) -> dict[str, Any]:
    """The machine-readable report: groups, and one entry per log."""
    logs = []
    for e in evals:
        d: dict[str, Any] = {"path": e.path, "lighting": e.lighting, "motion": e.motion,
                             "vibration_hz": e.vibration_hz, "duration_s": e.duration_s,
                             "has_truth": e.has_truth, "damage": e.damage,
                             "warnings": e.warnings, "software": e.software,
                             "detection": e.detection.to_json(rows=rows), "tracking": e.mot,
                             "hota": hota_json(e.hota)}
        logs.append(d)
    return finite_json({"schema": JSON_SCHEMA, "version": JSON_VERSION,
                        "groups": {k: g.to_json() for k, g in groups.items()}, "logs": logs})
