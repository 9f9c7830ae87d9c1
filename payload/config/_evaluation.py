"""Config sections of offline scoring and evaluation.

Part of the one config schema: ``payload.config.schema`` re-exports every name.
"""

from __future__ import annotations

from dataclasses import dataclass

from payload.config._loader import param


@dataclass(frozen=True)
class ScoringConfig:
    """Offline detection scoring in fixed windows (docs/scoring.md states the rule)."""

    window_us: int = param(33_000, lo=1_000, hi=10_000_000,
                           doc="one window per 30 fps frame, as in seed 000's evaluation")
    iou_min: float = param(0.3, lo=0.0, hi=1.0,
                           doc="event boxes hug contours, so a loose IoU; centre rule covers the rest")
    centre_margin_px: float = param(5.0, lo=0.0, hi=200.0,
                                    doc="a detection centre inside the truth box dilated by this matches")
    visible_fraction_min: float = param(0.5, lo=0.0, hi=1.0,
                                        doc="a target must be visible in this fraction of a window's "
                                            "truth samples to be scored; otherwise don't-care")
    dedup_cluster_id: bool = param(True,
                                   doc="keep only the latest detection per cluster id in a window")


@dataclass(frozen=True)
class EvaluationConfig:
    """Offline evaluation beyond detection counts (``payload.evaluation``, docs/evaluation/)."""

    track_max_lag_us: int = param(50_000, lo=0, hi=10_000_000,
                                  doc="a track list older than this at a truth time counts as no "
                                      "output: 5 packages of 10 ms, tracks are logged per package")
    mot_min_iou: float = param(0.3, lo=0.01, hi=1.0,
                               doc="MOTA/IDF1 match threshold; same loose IoU as detection scoring "
                                   "since event boxes hug moving contours")
    mot_include_coasting: bool = param(False,
                                       doc="MOTA/IDF1/HOTA hypotheses are the confirmed tracks; a "
                                           "coasting track is a prediction without measurement "
                                           "(SORT/DeepSORT report the same way); true scores "
                                           "the operator's view with coasting tracks")
    error_bound_m: float = param(1.0, lo=0.01, hi=100.0,
                                 doc="seed 000's 'tracking accuracy under a physical bound': a "
                                     "geolocated track within 1 m (a person's stride) is accurate")
    pr_steps: int = param(20, lo=2, hi=200,
                          doc="detection-score thresholds of the precision-recall curve (0..1)")
