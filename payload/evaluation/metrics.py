"""Per-log evaluation and its pooling by lighting condition / motion level.

For one log (:func:`evaluate_log`):

- detection: ``payload.scoring.score_windows`` (the windowed one-to-one rule of
  ``docs/scoring.md``): TP / FP / FN / TN, precision, recall, F1, accuracy, confusion matrix;
- precision-recall curve: the same scoring with detections of score >= s, s = k / pr_steps;
- tracking: MOTA / IDF1 / id switches (``payload.tracking.metrics.mot_metrics``, py-motmetrics)
  and HOTA / DetA / AssA / LocA (``payload.tracking.hota.hota_metrics``, TrackEval) on the
  same frames; without TrackEval installed HOTA is left out with a warning;
- localisation: pixel error of each TP detection's centroid and of each matched track's
  centre to the truth box centre; metre error of each matched geolocated track to the
  target's true ground position (east, north); the fraction of visible target-samples held
  by a track within ``error_bound_m`` (seed 000's "tracking accuracy under a physical bound");
- time to first detection (first fitting detection after a target first becomes visible)
  and to its first ``intruder_new`` alert;
- alerts: an ``intruder_new`` alert is false when its track's box, at the alert time, fits no
  real (non-distractor) target of the nearest truth sample; false alerts per hour of truth.

Tracks are matched to targets per truth sample (latest reported track list at or before it,
no older than ``track_max_lag_us``) by Hungarian assignment on centre distance among pairs
that fit by the scoring rule (IoU >= ``iou_min`` or centre in the dilated box).
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.optimize import linear_sum_assignment

from payload.alerts import AlertKind
from payload.config.schema import ScoringConfig
from payload.detection import Detection
from payload.evaluation.logdata import LogData
from payload.records import TargetKind, TargetTruth, TruthSample
from payload.scoring import ScoreResult, score_windows
from payload.scoring.matching import dedup, iou
from payload.scoring.metrics import Counts
from payload.track import Track

Box = tuple[float, float, float, float]
_MOT_SUMS = ("num_frames", "num_objects", "num_predictions", "num_matches", "num_misses",
             "num_false_positives", "num_switches", "mostly_tracked", "mostly_lost",
             "num_unique_objects")


def _centre(box: Box) -> tuple[float, float]:
    return (box[0] + box[2]) / 2.0, (box[1] + box[3]) / 2.0


def box_fits(box: Box, centre: tuple[float, float], target: Box, cfg: ScoringConfig) -> bool:
    """The scoring rule's fit (``payload.scoring.matching.fits``) for any box + centre."""
    q = iou(box, target)
    if q >= cfg.iou_min and q > 0.0:
        return True
    m = cfg.centre_margin_px
    return (target[0] - m <= centre[0] <= target[2] + m
            and target[1] - m <= centre[1] <= target[3] + m)


def _is_intruder(tt: TargetTruth) -> bool:
    return tt.kind is not TargetKind.DISTRACTOR


@dataclass
class LogEvaluation:
    """Everything measured on one log (pooled by :func:`pool`)."""

    path: str
    lighting: str
    motion: str
    vibration_hz: float | None
    duration_s: float
    has_truth: bool
    detection: ScoreResult
    pr_thresholds: list[float]
    pr_counts: list[tuple[int, int, int]]  # (tp, fp, fn) per threshold
    mot: dict[str, Any] | None
    det_err_px: list[float] = field(default_factory=list)
    track_err_px: list[float] = field(default_factory=list)
    track_err_m: list[float] = field(default_factory=list)
    target_samples: int = 0  # visible intruder truth samples
    geo_within_bound: int = 0  # of those, held by a geolocated track within the bound
    first_det_s: list[float] = field(default_factory=list)
    first_alert_s: list[float] = field(default_factory=list)
    targets_seen: int = 0
    targets_never_detected: int = 0
    alerts_new: int = 0
    false_alerts: int = 0
    n_tracks: int = 0
    hota: dict[str, Any] | None = None  # payload.tracking.hota.hota_metrics
    damage: str | None = None
    warnings: list[str] = field(default_factory=list)
    software: dict[str, str] = field(default_factory=dict)  # who wrote the log


class _TruthIndex:
    """Nearest-in-time truth sample lookup."""

    def __init__(self, truth: Sequence[TruthSample]) -> None:
        self.truth = truth
        self.times = [s.t_us for s in truth]

    def nearest(self, t_us: int) -> TruthSample | None:
        if not self.times:
            return None
        i = bisect.bisect_left(self.times, t_us)
        cands = [j for j in (i - 1, i) if 0 <= j < len(self.times)]
        j = min(cands, key=lambda k: (abs(self.times[k] - t_us), k))  # earlier on ties
        return self.truth[j]


def _latest_tracks(times: list[int], by_time: dict[int, list[Track]], t_us: int,
                   max_lag_us: int) -> list[Track]:
    i = bisect.bisect_right(times, t_us) - 1
    if i < 0 or t_us - times[i] > max_lag_us:
        return []
    return [tr for tr in by_time[times[i]] if tr.is_reported]


def _pr_counts(dets: Sequence[Detection], truth: Sequence[TruthSample], cfg: ScoringConfig,
               thresholds: Sequence[float]) -> list[tuple[int, int, int]]:
    out = []
    for s in thresholds:
        c = score_windows([d for d in dets if d.score >= s], truth, cfg).counts
        out.append((c.tp, c.fp, c.fn))
    return out


def _det_errors(data: LogData, res: ScoreResult) -> list[float]:
    """Centroid-to-truth-centre distance (px) of every TP, in the rows' own matching: the
    target's box is the one the scoring matched, from the window's truth sample nearest the
    detection among those holding a known box of the target (earlier on ties). The nearest
    sample of the whole log may lie in the next window and miss a target that enters there."""
    cfg = data.scoring
    by_win: dict[int, list[Detection]] = {}
    for d in data.detections:
        by_win.setdefault(d.t_us // cfg.window_us, []).append(d)
    truth_win: dict[int, list[TruthSample]] = {}
    for s in data.truth:
        truth_win.setdefault(s.t_us // cfg.window_us, []).append(s)
    errs = []
    for row in res.rows:
        dl = by_win.get(row.index, [])
        dl = dedup(dl) if cfg.dedup_cluster_id else dl
        for m in row.matches:
            d = dl[m.detection_index]
            # a sample whose box is unknown (NaN) gave the scoring no box: not this one either
            held = [(abs(s.t_us - d.t_us), s.t_us, t) for s in truth_win.get(row.index, [])
                    for t in s.targets if t.target_id == m.target_id and t.box_known]
            if held:
                cx, cy = _centre(min(held, key=lambda h: (h[0], h[1]))[2].box_px)
                errs.append(math.hypot(d.centroid_px[0] - cx, d.centroid_px[1] - cy))
    return errs


def _track_errors(data: LogData, ev: LogEvaluation) -> None:
    cfg, ecfg = data.scoring, data.evaluation
    times = sorted(data.tracks_by_time)
    for s in data.truth:
        gt = [t for t in s.targets if t.visible and _is_intruder(t)]
        if not all(t.box_known for t in gt):
            continue  # an unknown (NaN) box: this sample cannot tell held from missed
        ev.target_samples += len(gt)
        hyp = _latest_tracks(times, data.tracks_by_time, s.t_us, ecfg.track_max_lag_us)
        if not gt or not hyp:
            continue
        cost = np.full((len(gt), len(hyp)), 1e9)
        for i, t in enumerate(gt):
            tc = _centre(t.box_px)
            for j, h in enumerate(hyp):
                if box_fits(h.box_px, h.position_px, t.box_px, cfg):
                    cost[i, j] = math.hypot(h.position_px[0] - tc[0], h.position_px[1] - tc[1])
        rows, cols = linear_sum_assignment(cost)
        for i, j in zip(rows, cols, strict=True):
            if cost[i, j] >= 1e9:
                continue
            ev.track_err_px.append(float(cost[i, j]))
            geo, world = hyp[j].geo, gt[i].world_m
            if geo is not None and math.isfinite(geo.east_m) and math.isfinite(world[0]):
                e = math.hypot(geo.east_m - world[0], geo.north_m - world[1])
                ev.track_err_m.append(e)
                ev.geo_within_bound += int(e <= ecfg.error_bound_m)


def _first_times(data: LogData, ev: LogEvaluation, idx: _TruthIndex) -> None:
    cfg = data.scoring
    appear: dict[int, int] = {}  # first sample with the target visible (scored)
    # first sample with any of its box in view: a detection while it enters (not yet
    # "visible") counts as found at once, as an alert then already does (clamped to 0)
    in_view: dict[int, int] = {}
    for s in data.truth:
        for t in s.targets:
            if not _is_intruder(t):
                continue
            x0, y0, x1, y1 = t.box_px
            if x1 > x0 and y1 > y0 and t.target_id not in in_view:
                in_view[t.target_id] = s.t_us
            if t.visible and t.box_known and t.target_id not in appear:
                appear[t.target_id] = s.t_us
    ev.targets_seen = len(appear)
    dets = sorted(data.detections, key=lambda d: d.t_us)
    d_times = [d.t_us for d in dets]

    def fits_target(box: Box, centre: tuple[float, float], t_us: int, tid: int) -> bool:
        s = idx.nearest(t_us)
        tt = next((t for t in s.targets if t.target_id == tid), None) if s else None
        return tt is not None and box_fits(box, centre, tt.box_px, cfg)

    for tid, t0 in appear.items():
        k = bisect.bisect_left(d_times, min(t0, in_view.get(tid, t0)))
        hit = next((d for d in dets[k:] if fits_target(d.box_px, d.centroid_px, d.t_us, tid)),
                   None)
        if hit is None:
            ev.targets_never_detected += 1
        else:
            ev.first_det_s.append(max(0.0, (hit.t_us - t0) / 1e6))
    times = sorted(data.tracks_by_time)
    first_alert: dict[int, float] = {}
    # the time the truth covers (that of duration_s, the false alerts' hours): an alert
    # outside it, in unannotated time of a recorded flight, has no truth of its own instant
    t_lo = data.truth[0].t_us if data.truth else 0
    t_hi = t_lo + data.duration_s * 1e6
    for a in data.alerts:
        if a.kind is not AlertKind.INTRUDER_NEW:
            continue
        ev.alerts_new += 1
        tr = _track_at(times, data.tracks_by_time, a.t_us, a.track_id)
        near = idx.nearest(a.t_us)
        if tr is None or near is None or not t_lo <= a.t_us < t_hi:
            continue  # cannot judge: counted in alerts_new only
        real = [t for t in near.targets if _is_intruder(t)
                and box_fits(tr.box_px, tr.position_px, t.box_px, cfg)]
        if not real and any(t.visible and not t.box_known for t in near.targets
                            if _is_intruder(t)):
            continue  # it may be on the intruder whose box is unknown: cannot judge
        if not real:
            ev.false_alerts += 1
        for t in real:
            if t.target_id in appear and t.target_id not in first_alert:
                first_alert[t.target_id] = max(0.0, (a.t_us - appear[t.target_id]) / 1e6)
    ev.first_alert_s = list(first_alert.values())


def _track_at(times: list[int], by_time: dict[int, list[Track]], t_us: int, track_id: int
              ) -> Track | None:
    i = bisect.bisect_right(times, t_us) - 1
    while i >= 0 and t_us - times[i] <= 1_000_000:  # the list that announced it, or just before
        for tr in by_time[times[i]]:
            if tr.track_id == track_id:
                return tr
        i -= 1
    return None


def _hota(data: LogData, ev: LogEvaluation) -> None:
    from payload.tracking.hota import HotaUnavailableError, hota_metrics

    try:
        ev.hota = hota_metrics(data.tracks_by_time, data.truth,
                               max_lag_us=data.evaluation.track_max_lag_us,
                               include_coasting=data.evaluation.mot_include_coasting)
    except HotaUnavailableError as exc:  # optional: every other figure is still reported
        ev.warnings.append(f"HOTA not computed: {exc}")


def pr_thresholds(steps: int) -> list[float]:
    return [k / steps for k in range(steps)]


def evaluate_log(data: LogData) -> LogEvaluation:
    """Measure one loaded log (see the module docstring)."""
    vib = data.info.extra.get("vibration_hz")
    label = data.lighting + (" (damaged)" if data.damage else "")
    det = score_windows(data.detections, data.truth, data.scoring, label)
    thr = pr_thresholds(data.evaluation.pr_steps)
    ev = LogEvaluation(
        data.path, data.lighting, data.motion, None if vib is None else float(vib),
        data.duration_s, data.has_truth, det, thr,
        _pr_counts(data.detections, data.truth, data.scoring, thr) if data.has_truth else [],
        None, n_tracks=len({tr.track_id for lst in data.tracks_by_time.values() for tr in lst
                            if tr.is_reported}),
        damage=data.damage, warnings=list(data.warnings), software=dict(data.software))
    ev.alerts_new = sum(a.kind is AlertKind.INTRUDER_NEW for a in data.alerts)
    if not data.has_truth:
        return ev
    from payload.tracking.metrics import mot_metrics

    ev.mot = mot_metrics(data.tracks_by_time, data.truth, min_iou=data.evaluation.mot_min_iou,
                         max_lag_us=data.evaluation.track_max_lag_us,
                         include_coasting=data.evaluation.mot_include_coasting)
    _hota(data, ev)
    idx = _TruthIndex(data.truth)
    ev.det_err_px = _det_errors(data, det)
    _track_errors(data, ev)
    ev.alerts_new = 0  # recounted with the truth judgement
    _first_times(data, ev, idx)
    return ev


# ---- pooling -------------------------------------------------------------------------------

def _stats(values: Sequence[float]) -> dict[str, float | int | None]:
    if not values:
        return {"n": 0, "mean": None, "median": None, "p90": None, "p95": None}
    a = np.asarray(values, dtype=np.float64)
    # p95: issue 5 states the geolocation target as median and 95th percentile
    return {"n": int(a.size), "mean": float(a.mean()), "median": float(np.median(a)),
            "p90": float(np.percentile(a, 90)), "p95": float(np.percentile(a, 95))}


def _ratio(a: float, b: float) -> float | None:
    return a / b if b else None


@dataclass
class GroupSummary:
    """Pooled figures of several logs (one lighting condition, one motion level, or all)."""

    name: str
    evals: list[LogEvaluation]

    @property
    def counts(self) -> Counts:
        total = Counts()
        for e in self.evals:
            total = total + e.detection.counts
        return total

    @property
    def has_truth(self) -> bool:
        return any(e.has_truth for e in self.evals)

    def mot(self) -> dict[str, float | int | None] | None:
        mots = [e.mot for e in self.evals if e.mot is not None]
        if not mots:
            return None
        s = {k: sum(int(m[k]) for m in mots) for k in _MOT_SUMS}
        # IDTP = idr * objects (idr = IDTP / (IDTP + IDFN), IDTP + IDFN = ground-truth boxes)
        idtp = sum(float(m["idr"]) * int(m["num_objects"]) for m in mots
                   if m["idr"] is not None and not math.isnan(float(m["idr"])))
        mota = (1.0 - (s["num_misses"] + s["num_false_positives"] + s["num_switches"])
                / s["num_objects"]) if s["num_objects"] else None
        tmin = sum(float(m["target_minutes"]) for m in mots)
        return {**s, "mota": mota,
                "idf1": _ratio(2 * idtp, s["num_objects"] + s["num_predictions"]),
                "id_switches_per_target_minute": _ratio(s["num_switches"], tmin),
                "target_minutes": tmin, **self.hota()}

    def hota(self) -> dict[str, float | None]:
        """HOTA / DetA / AssA / LocA pooled as TrackEval pools sequences (None without
        TrackEval, or when no log has a HOTA result)."""
        res = [e.hota for e in self.evals if e.hota is not None]
        keys = ("hota", "deta", "assa", "loca")
        if not res:
            return dict.fromkeys(keys)
        from payload.tracking.hota import combine_hota

        c = combine_hota(res)
        return {k: None if c is None else float(c[k]) for k in keys}

    def pr_curve(self) -> list[dict[str, float | None]]:
        evs = [e for e in self.evals if e.pr_counts]
        if not evs:
            return []
        out = []
        for k, thr in enumerate(evs[0].pr_thresholds):
            tp = sum(e.pr_counts[k][0] for e in evs if k < len(e.pr_counts))
            fp = sum(e.pr_counts[k][1] for e in evs if k < len(e.pr_counts))
            fn = sum(e.pr_counts[k][2] for e in evs if k < len(e.pr_counts))
            out.append({"score_min": thr, "precision": _ratio(tp, tp + fp),
                        "recall": _ratio(tp, tp + fn), "tp": tp, "fp": fp, "fn": fn})
        return out

    def _cat(self, name: str) -> list[float]:
        return [v for e in self.evals for v in getattr(e, name)]

    def to_json(self) -> dict[str, Any]:
        c = self.counts
        hours = sum(e.duration_s for e in self.evals if e.has_truth) / 3600.0
        samples = sum(e.target_samples for e in self.evals)
        false_alerts = sum(e.false_alerts for e in self.evals)
        return {
            "name": self.name, "logs": len(self.evals), "has_truth": self.has_truth,
            "duration_s": sum(e.duration_s for e in self.evals),
            "detection": {"counts": {k: getattr(c, k) for k in
                                     ("tp", "fp", "fn", "tn", "ignored", "fp_distractor",
                                      "fp_duplicate", "windows", "detections",
                                      "unscored_detections")},
                          "metrics": c.metrics(),
                          "confusion_matrix": {"rows": ["actual intruder", "actual none"],
                                               "cols": ["detected", "not detected"],
                                               "values": [[c.tp, c.fn], [c.fp, c.tn]]}},
            "pr_curve": self.pr_curve(),
            "tracking": self.mot(),
            "tracks_reported": sum(e.n_tracks for e in self.evals),
            "localisation": {
                "detection_px": _stats(self._cat("det_err_px")),
                "track_px": _stats(self._cat("track_err_px")),
                "track_m": _stats(self._cat("track_err_m")),
                "tracking_accuracy_within_bound": _ratio(
                    sum(e.geo_within_bound for e in self.evals), samples),
            },
            "time_to_first_detection_s": {
                **_stats(self._cat("first_det_s")),
                "targets": sum(e.targets_seen for e in self.evals),
                "never_detected": sum(e.targets_never_detected for e in self.evals)},
            "time_to_first_alert_s": _stats(self._cat("first_alert_s")),
            "alerts": {"intruder_new": sum(e.alerts_new for e in self.evals),
                       "false": false_alerts if self.has_truth else None,
                       "false_per_hour": _ratio(false_alerts, hours) if self.has_truth else None},
            "damaged_logs": [e.path for e in self.evals if e.damage],
        }


def pool(evals: Iterable[LogEvaluation]) -> dict[str, GroupSummary]:
    """Groups ``lighting=<x>``, ``motion=<y>`` (in first-seen order) and ``all``."""
    evs = list(evals)
    groups: dict[str, GroupSummary] = {}
    for key in ("lighting", "motion"):
        for e in evs:
            name = f"{key}={getattr(e, key)}"
            groups.setdefault(name, GroupSummary(name, [])).evals.append(e)
    groups["all"] = GroupSummary("all", evs)
    return groups
