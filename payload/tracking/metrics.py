"""Multi-object tracking metrics (MOTA, IDF1, id switches) through py-motmetrics.

HOTA / DetA / AssA / LocA (TrackEval) are in the sibling ``payload.tracking.hota``.

One MOT frame per ground-truth sample: the truth's visible intruders against the hypotheses
of the latest tracker output at or before the truth time and no older than ``max_lag_us``.
The hypotheses are the *confirmed* tracks: a coasting track is the tracker's prediction with
no measurement behind it, kept so that the id survives a short gap, not a claim that a target
is there (SORT and DeepSORT report the same way; ``include_coasting=True`` scores coasting
tracks too, the operator's view). Distractors are not intruders (a track on one is a false
positive). An intruder in the image but not visible (under a tree crown, mostly outside the
frame) is *don't-care*, as MOT benchmarks treat ignore regions: it is not a miss, and a track
whose centre is in its box (and in no visible intruder's box) is removed from the frame
instead of counting as a false positive; the detection scoring's ``ignored`` rule. Pairs match when their box IoU is at least ``min_iou`` (or, with
``match="centre"``, when the centres are at most ``max_centre_px`` apart).

``id_switches_per_target_minute`` divides the id switches by the time the truth targets were
visible: visible target-samples times the median truth period; ``None`` when that time is 0
(no visible intruder, or a single truth sample).
"""

from __future__ import annotations

import bisect
from collections.abc import Iterable, Iterator, Mapping, Sequence
from typing import Any

import motmetrics as mm
import numpy as np

from payload.records import TargetKind, TargetTruth, TruthSample
from payload.track import Track, TrackStatus

_METRICS = ["num_frames", "num_objects", "num_predictions", "num_matches", "num_misses",
            "num_false_positives", "num_switches", "mota", "motp", "idf1", "idp", "idr",
            "mostly_tracked", "mostly_lost", "num_unique_objects"]


Box = tuple[float, float, float, float]


def iou_matrix(gt: Sequence[Box], hyp: Sequence[Box]) -> np.ndarray:
    """Box IoU per (truth, track) pair, shape ``(len(gt), len(hyp))``; 0 for empty boxes."""
    a = np.array(gt, dtype=np.float64).reshape(-1, 1, 4)
    b = np.array(hyp, dtype=np.float64).reshape(1, -1, 4)
    iw = np.clip(np.minimum(a[..., 2], b[..., 2]) - np.maximum(a[..., 0], b[..., 0]), 0, None)
    ih = np.clip(np.minimum(a[..., 3], b[..., 3]) - np.maximum(a[..., 1], b[..., 1]), 0, None)
    inter = iw * ih
    area_a = (a[..., 2] - a[..., 0]) * (a[..., 3] - a[..., 1])
    area_b = (b[..., 2] - b[..., 0]) * (b[..., 3] - b[..., 1])
    union = area_a + area_b - inter
    return np.where(union > 0, inter / np.where(union > 0, union, 1.0), 0.0)


def iou_distance(gt: Sequence[Box], hyp: Sequence[Box], min_iou: float) -> np.ndarray:
    """``1 - IoU`` per pair, nan (no match) below ``min_iou``. motmetrics 1.4's own
    ``iou_matrix`` calls ``np.asfarray``, which numpy 2 removed."""
    iou = iou_matrix(gt, hyp)
    return np.where(iou >= min_iou, 1.0 - iou, np.nan)


def centre_distance(gt: Sequence[Box], hyp: Sequence[Box], max_px: float) -> np.ndarray:
    """Euclidean centre distance (px) per pair, nan beyond ``max_px``."""
    a = np.array(gt, dtype=np.float64).reshape(-1, 1, 4)
    b = np.array(hyp, dtype=np.float64).reshape(1, -1, 4)
    d = np.hypot((a[..., 0] + a[..., 2] - b[..., 0] - b[..., 2]) / 2,
                 (a[..., 1] + a[..., 3] - b[..., 1] - b[..., 3]) / 2)
    return np.where(d <= max_px, d, np.nan)


def mot_metrics(tracks_by_time: Mapping[int, Iterable[Track]], truth_samples: Sequence[TruthSample],
                *, min_iou: float = 0.3, match: str = "iou", max_centre_px: float = 10.0,
                max_lag_us: int = 50_000, include_coasting: bool = False) -> dict[str, Any]:
    """MOT metrics of a run.

    :param tracks_by_time: tracker output by stream time (µs), e.g. ``{t_us: tracker.process(...)}``.
    :param truth_samples: ground truth of the run, in time order.
    :param min_iou: IoU needed for a match (``match="iou"``).
    :param match: ``"iou"`` or ``"centre"`` (Euclidean centre distance in px).
    :param max_centre_px: centre distance limit for ``match="centre"`` (px).
    :param max_lag_us: a tracker output older than this at a truth time counts as no output.
    :param include_coasting: score coasting tracks as hypotheses too (default: confirmed only).
    :return: ``mota``, ``motp``, ``idf1``, ``idp``, ``idr``, ``num_switches``,
        ``num_misses``, ``num_false_positives``, ``num_objects``, ... and
        ``id_switches_per_target_minute``, ``target_minutes``.
    """
    if match not in ("iou", "centre"):
        raise ValueError(f"match must be 'iou' or 'centre', got {match!r}")
    if not 0.0 < min_iou <= 1.0:
        raise ValueError(f"min_iou must be in (0, 1], got {min_iou}")
    acc = mm.MOTAccumulator(auto_id=True)
    visible_samples = 0
    for gt, hyp in mot_frames(tracks_by_time, truth_samples, max_lag_us,
                               include_coasting):
        visible_samples += len(gt)
        gb = [t.box_px for t in gt]
        hb = [h.box_px for h in hyp]
        if match == "iou":
            dist = iou_distance(gb, hb, min_iou)
        else:
            dist = centre_distance(gb, hb, max_centre_px)
        acc.update([t.target_id for t in gt], [h.track_id for h in hyp], dist)
    summary = mm.metrics.create().compute(acc, metrics=_METRICS, name="run")
    out: dict[str, Any] = {k: _plain(summary[k].iloc[0]) for k in _METRICS}
    out["target_minutes"] = target_minutes(truth_samples, visible_samples)
    # no target time (no visible intruder): undefined, as in the pooled figure
    # (GroupSummary.mot); 0.0 read as a flight that kept every id
    out["id_switches_per_target_minute"] = (out["num_switches"] / out["target_minutes"]
                                            if out["target_minutes"] > 0 else None)
    return out


def mot_frames(tracks_by_time: Mapping[int, Iterable[Track]], truth_samples: Sequence[TruthSample],
               max_lag_us: int, include_coasting: bool = False
               ) -> Iterator[tuple[list[TargetTruth], list[Track]]]:
    """One MOT frame per truth sample: (visible intruders, confirmed tracks -- and coasting
    ones with ``include_coasting`` -- of the latest tracker output at or before it and no
    older than ``max_lag_us``). Shared by
    :func:`mot_metrics` and ``payload.tracking.hota.hota_metrics`` so both score the same
    frames. A sample with a visible intruder whose box is unknown (NaN) gives no frame: its
    misses and false positives cannot be told."""
    statuses = ((TrackStatus.CONFIRMED, TrackStatus.COASTING) if include_coasting
                else (TrackStatus.CONFIRMED,))
    times = sorted(tracks_by_time)
    for ts in truth_samples:
        if not gives_frame(ts):
            continue
        intruders = [t for t in ts.targets if t.kind is not TargetKind.DISTRACTOR]
        gt = [t for t in intruders if t.visible]
        dont_care = [t.box_px for t in intruders if not t.visible
                     and t.box_px[2] > t.box_px[0] and t.box_px[3] > t.box_px[1]]
        i = bisect.bisect_right(times, ts.t_us) - 1
        hyp: list[Track] = []
        if i >= 0 and ts.t_us - times[i] <= max_lag_us:
            hyp = [tr for tr in tracks_by_time[times[i]] if tr.status in statuses]
        if dont_care and hyp:
            seen = [t.box_px for t in gt]
            hyp = [h for h in hyp if not (_centre_in_any(h.box_px, dont_care)
                                          and not _centre_in_any(h.box_px, seen))]
        yield gt, hyp


def gives_frame(ts: TruthSample) -> bool:
    """Does :func:`mot_frames` make a frame of ``ts``? Not when a visible intruder's box is
    unknown (NaN)."""
    return all(t.box_known for t in ts.targets if t.kind is not TargetKind.DISTRACTOR
               and t.visible)


def _centre_in_any(box: Box, boxes: Sequence[Box]) -> bool:
    cx, cy = (box[0] + box[2]) / 2, (box[1] + box[3]) / 2
    return any(b[0] <= cx <= b[2] and b[1] <= cy <= b[3] for b in boxes)


def target_minutes(truth_samples: Sequence[TruthSample], visible_samples: int) -> float:
    """Visible target-samples times the median truth period, in minutes."""
    periods = np.diff([ts.t_us for ts in truth_samples])
    period_s = float(np.median(periods)) * 1e-6 if len(periods) else 0.0
    return visible_samples * period_s / 60.0


def _plain(v: Any) -> Any:
    """numpy scalars -> Python numbers (JSON-able reports)."""
    if isinstance(v, np.integer):
        return int(v)
    if isinstance(v, np.floating):
        return float(v)
    return v
