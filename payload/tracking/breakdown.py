"""Where MOTA goes: every visible intruder sample and every unmatched confirmed track, by cause.

The frames and the matching are those of :func:`payload.tracking.metrics.mot_metrics`
(py-motmetrics' own events, IoU >= ``min_iou``), so the counts add up to its misses and false
positives. A miss is put in the first category that applies:

- ``miss_confirmed_low_iou``: an unmatched confirmed track overlaps the target (IoU > 0):
  a localisation failure, which costs a false positive as well;
- ``miss_tentative``: only a tentative (not yet confirmed, so not reported) track overlaps;
- ``miss_coasting``: only a coasting track overlaps;
- ``miss_no_track``: no track overlaps the target at all.

A false positive (unmatched confirmed track) is put where its centre lies: in a visible
intruder's box (``fp_on_target``), else in a distractor's (``fp_distractor``), else
``fp_background``.
"""

from __future__ import annotations

import bisect
from collections.abc import Iterable, Mapping, Sequence

import motmetrics as mm

from payload.records import TargetKind, TruthSample
from payload.track import Track, TrackStatus
from payload.tracking.metrics import gives_frame, iou_distance, iou_matrix, mot_frames

Box = tuple[float, float, float, float]
CATEGORIES = ("matched", "miss_no_track", "miss_confirmed_low_iou", "miss_tentative",
              "miss_coasting", "fp_on_target", "fp_background", "fp_distractor")


def _centre_in(box: Box, target: Box) -> bool:
    cx, cy = (box[0] + box[2]) / 2, (box[1] + box[3]) / 2
    return target[0] <= cx <= target[2] and target[1] <= cy <= target[3]


def _overlaps(box: Box, targets: Sequence[Box]) -> bool:
    if not targets:
        return False
    q = iou_matrix([box], list(targets))[0]
    return bool((q > 0).any()) or any(_centre_in(box, t) for t in targets)


def mot_breakdown(tracks_by_time: Mapping[int, Iterable[Track]],
                  truth_samples: Sequence[TruthSample], *, min_iou: float = 0.3,
                  max_lag_us: int = 50_000) -> dict[str, int]:
    """Counts per category of the module docstring (confirmed tracks are the hypotheses)."""
    by_time = {t: list(v) for t, v in tracks_by_time.items()}
    times = sorted(by_time)
    out = dict.fromkeys(CATEGORIES, 0)
    acc = mm.MOTAccumulator(auto_id=True)
    frames = list(mot_frames(by_time, truth_samples, max_lag_us))
    for gt, hyp in frames:
        acc.update([t.target_id for t in gt], [h.track_id for h in hyp],
                   iou_distance([t.box_px for t in gt], [h.box_px for h in hyp], min_iou))
    ev = acc.mot_events
    ev = ev[ev["Type"].isin(["MATCH", "SWITCH", "MISS", "FP"])]
    per_frame: dict[int, list[tuple[str, object, object]]] = {}
    # the columns zipped, not iterrows: a Series per row costs ~50 µs, and a 6 s flight
    # has thousands of events
    for fid, kind, oid, hid in zip(ev.index.get_level_values(0).tolist(), ev["Type"].tolist(),
                                   ev["OId"].tolist(), ev["HId"].tolist(), strict=True):
        per_frame.setdefault(int(fid), []).append((str(kind), oid, hid))
    # a sample without a frame (a visible intruder's box unknown) has no frame id either
    framed = [ts for ts in truth_samples if gives_frame(ts)]
    for fid, (ts, (gt, hyp)) in enumerate(zip(framed, frames, strict=True)):
        i = bisect.bisect_right(times, ts.t_us) - 1
        alive = by_time[times[i]] if i >= 0 and ts.t_us - times[i] <= max_lag_us else []
        gt_by_id = {t.target_id: t for t in gt}
        hyp_by_id = {h.track_id: h for h in hyp}
        rows = per_frame.get(fid, [])
        unmatched_h = [hyp_by_id[h] for k, _, h in rows if k == "FP" and h in hyp_by_id]
        for kind, oid, _ in rows:
            if kind in ("MATCH", "SWITCH"):
                out["matched"] += 1
            elif kind == "MISS" and oid in gt_by_id:
                out[_miss_cause(gt_by_id[oid].box_px, unmatched_h, alive)] += 1
        distractors = [t.box_px for t in ts.targets if t.kind is TargetKind.DISTRACTOR]
        seen = [t.box_px for t in gt]
        for h in unmatched_h:
            cat = ("fp_on_target" if any(_centre_in(h.box_px, b) for b in seen)
                   else "fp_distractor" if any(_centre_in(h.box_px, b) for b in distractors)
                   else "fp_background")
            out[cat] += 1
    return out


def _miss_cause(target: Box, unmatched_confirmed: Sequence[Track], alive: Sequence[Track]) -> str:
    if any(_overlaps(h.box_px, [target]) for h in unmatched_confirmed):
        return "miss_confirmed_low_iou"
    for status, cat in ((TrackStatus.TENTATIVE, "miss_tentative"),
                        (TrackStatus.COASTING, "miss_coasting")):
        if any(tr.status is status and _overlaps(tr.box_px, [target]) for tr in alive):
            return cat
    return "miss_no_track"


def pooled(counts: Iterable[Mapping[str, int]]) -> dict[str, int]:
    """Sum of several :func:`mot_breakdown` results."""
    total = dict.fromkeys(CATEGORIES, 0)
    for c in counts:
        for k in CATEGORIES:
            total[k] += int(c.get(k, 0))
    return total
