"""Detection scoring in fixed stream-time windows: the matching rule.

The rule (``docs/scoring.md`` says the same with examples):

1. Windows. Window ``k`` covers stream time ``[k * W, (k + 1) * W)`` µs, ``W =
   cfg.window_us`` (33 ms: one 30 fps frame). Only windows holding at least one ground-truth
   sample are scored; detections in other windows are counted as ``unscored_detections``.
2. Targets of a window. Each target seen in the window's truth samples is
   - *scored* if it is not a distractor and is ``visible`` in at least
     ``cfg.visible_fraction_min`` of the window's samples (and in at least one);
   - *don't-care* if it is not a distractor but visible less often (entering, leaving,
     mostly occluded): detecting it is neither rewarded nor punished;
   - a *distractor* otherwise (moving vegetation): detecting it is a false positive,
     since it is not an intruder.
   A target's box for a detection is its box in the truth sample nearest in time to the
   detection (earlier sample on ties). A sample whose box is unknown (NaN) is left out of
   both: it is not a visible sample and gives no box.
3. Detections of a window: those with ``t_us`` in it. With ``cfg.dedup_cluster_id`` only the
   latest detection of each ``cluster_id >= 0`` is kept (a cluster is re-published each
   package; it is one claim per window, not several).
4. A detection *fits* a target when ``IoU(det box, target box) >= cfg.iou_min`` or the
   detection's centroid lies inside the target box dilated by ``cfg.centre_margin_px`` on
   every side (borders included).
5. Matching is one-to-one between scored targets and detections: Hungarian assignment
   (``scipy.optimize.linear_sum_assignment``) over fitting pairs with weight ``B + IoU``,
   ``B = min(targets, detections) + 1``, which gives the largest number of matches and,
   among those, the largest total IoU (a total IoU is below ``B``, so it never outweighs
   one more pair; with a fixed ``2 + IoU`` three pairs of IoU 1 beat four of IoU 0.25).
6. Counts per window: TP = matched pairs; FN = scored targets left unmatched; each unmatched
   detection is *ignored* if it fits a don't-care target, else FP (sub-counted as
   ``fp_distractor`` when it fits a distractor and ``fp_duplicate`` when it fits an
   already-matched scored target). TN = 1 when the window has no scored target and no FP.
   TP/FP/FN count objects, TN counts windows.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import linear_sum_assignment

from payload.config.schema import ScoringConfig
from payload.detection import Detection
from payload.records import TargetKind, TargetTruth, TruthSample

Box = tuple[float, float, float, float]


@dataclass(frozen=True)
class Match:
    target_id: int
    detection_index: int  # index into the window's (deduplicated) detections
    iou: float


@dataclass
class WindowRow:
    """Outcome of one scored window."""

    index: int
    t_begin_us: int
    n_truth_samples: int
    n_scored_targets: int
    n_detections: int
    tp: int = 0
    fp: int = 0
    fn: int = 0
    tn: int = 0
    ignored: int = 0
    fp_distractor: int = 0
    fp_duplicate: int = 0
    matches: list[Match] = field(default_factory=list)
    missed_target_ids: list[int] = field(default_factory=list)


def iou(a: Box, b: Box) -> float:
    """Intersection over union of two ``(x0, y0, x1, y1)`` boxes (0 when both are empty)."""
    iw = min(a[2], b[2]) - max(a[0], b[0])
    ih = min(a[3], b[3]) - max(a[1], b[1])
    if iw <= 0 or ih <= 0:
        return 0.0
    inter = iw * ih
    union = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter
    return inter / union if union > 0 else 0.0


def fits(det: Detection, box: Box, cfg: ScoringConfig) -> tuple[bool, float]:
    """Rule 4: (does ``det`` fit ``box``, their IoU)."""
    q = iou(det.box_px, box)
    if q >= cfg.iou_min and q > 0.0:
        return True, q
    m = cfg.centre_margin_px
    cx, cy = det.centroid_px
    inside = box[0] - m <= cx <= box[2] + m and box[1] - m <= cy <= box[3] + m
    return inside, q


def dedup(dets: Sequence[Detection]) -> list[Detection]:
    """Rule 3: the latest detection of each cluster id (input order kept), plus id -1 ones."""
    latest: dict[int, int] = {}
    for i, d in enumerate(dets):
        if d.cluster_id >= 0:
            j = latest.get(d.cluster_id)
            if j is None or d.t_us >= dets[j].t_us:
                latest[d.cluster_id] = i
    keep = set(latest.values())
    return [d for i, d in enumerate(dets) if d.cluster_id < 0 or i in keep]


class _Target:
    """One target across a window's truth samples."""

    def __init__(self, tid: int, kind: TargetKind) -> None:
        self.tid = tid
        self.kind = kind
        self.t_us: list[int] = []
        self.boxes: list[Box] = []
        self.n_visible = 0

    def add(self, t_us: int, tt: TargetTruth) -> None:
        # A sample whose box is unknown (NaN, null in the log) places the target nowhere:
        # it is not a visible sample, and no detection is judged against it. Kept, such a
        # box made a visible target an FN however well detected, and the detection an FP.
        if not tt.box_known:
            return
        self.t_us.append(t_us)
        self.boxes.append(tt.box_px)
        self.n_visible += int(tt.visible)

    def box_at(self, t_us: int) -> Box:
        if not self.boxes:  # no known box in the window: fits nothing
            return (math.nan, math.nan, math.nan, math.nan)
        k = int(np.argmin(np.abs(np.asarray(self.t_us) - t_us)))  # first minimum = earlier
        return self.boxes[k]


def score_window(index: int, window_us: int, samples: Sequence[TruthSample],
                 dets: Sequence[Detection], cfg: ScoringConfig) -> WindowRow:
    """Apply rules 2-6 to one window (``samples`` non-empty, ``dets`` already in it)."""
    targets: dict[int, _Target] = {}
    for s in samples:
        for tt in s.targets:
            tg = targets.setdefault(tt.target_id, _Target(tt.target_id, tt.kind))
            tg.add(s.t_us, tt)
    n_s = len(samples)
    scored, dont_care, distractors = [], [], []
    for tg in targets.values():
        if tg.kind is TargetKind.DISTRACTOR:
            distractors.append(tg)
        elif tg.n_visible >= 1 and tg.n_visible >= cfg.visible_fraction_min * n_s:
            scored.append(tg)
        else:
            dont_care.append(tg)
    dl = dedup(dets) if cfg.dedup_cluster_id else list(dets)
    row = WindowRow(index, index * window_us, n_s, len(scored), len(dl))
    matched_det: set[int] = set()
    if scored and dl:
        bonus = float(min(len(scored), len(dl)) + 1)
        weight = np.zeros((len(scored), len(dl)))
        ious = np.zeros_like(weight)
        for i, tg in enumerate(scored):
            for j, d in enumerate(dl):
                ok, q = fits(d, tg.box_at(d.t_us), cfg)
                ious[i, j] = q
                weight[i, j] = bonus + q if ok else 0.0
        rows, cols = linear_sum_assignment(weight, maximize=True)
        for i, j in zip(rows, cols, strict=True):
            if weight[i, j] > 0.0:
                row.matches.append(Match(scored[i].tid, int(j), float(ious[i, j])))
                matched_det.add(int(j))
    matched_tid = {m.target_id for m in row.matches}
    row.tp = len(row.matches)
    row.missed_target_ids = [tg.tid for tg in scored if tg.tid not in matched_tid]
    row.fn = len(row.missed_target_ids)
    for j, d in enumerate(dl):
        if j in matched_det:
            continue
        if any(fits(d, tg.box_at(d.t_us), cfg)[0] for tg in dont_care):
            row.ignored += 1
            continue
        row.fp += 1
        if any(fits(d, tg.box_at(d.t_us), cfg)[0] for tg in distractors):
            row.fp_distractor += 1
        elif any(fits(d, tg.box_at(d.t_us), cfg)[0] for tg in scored):
            row.fp_duplicate += 1
    row.tn = int(not scored and row.fp == 0)
    return row
