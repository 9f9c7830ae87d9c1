"""Detection-to-track association: Mahalanobis gating and optimal (Hungarian) assignment.

The cost of pairing track ``i`` with detection ``j`` is the squared Mahalanobis distance
``d2 = y^T S^-1 y`` of the detection centroid from the track's predicted measurement
(``S = H P H^T + R_j``). Under the model ``d2`` is chi-square with 2 degrees of freedom, so a
gate ``d2 <= chi2.ppf(p, 2)`` keeps a true detection with probability ``p``. Gated-out pairs
get a cost no real pair can reach, and assignments landing on them are discarded.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from scipy.optimize import linear_sum_assignment
from scipy.stats import chi2

F64 = npt.NDArray[np.float64]

_GATED_COST = 1e12  # finite, so linear_sum_assignment stays feasible


def gate_threshold(probability: float) -> float:
    """``d2`` gate for a 2D measurement kept with ``probability`` (e.g. 0.999 -> 13.8)."""
    if not 0.0 < probability < 1.0:
        raise ValueError(f"gate probability must be in (0, 1), got {probability}")
    return float(chi2.ppf(probability, df=2))


def mahalanobis_cost(pred_z: F64, pred_S_no_R: F64, det_z: F64, det_R: F64) -> F64:
    """Squared Mahalanobis distances, shape ``(n_tracks, n_dets)``.

    :param pred_z: ``(n_tracks, 2)`` predicted measurements ``H x`` (px).
    :param pred_S_no_R: ``(n_tracks, 2, 2)`` ``H P H^T`` (px^2).
    :param det_z: ``(n_dets, 2)`` detection centroids (px).
    :param det_R: ``(n_dets, 2, 2)`` detection noise (px^2).
    """
    n_t, n_d = pred_z.shape[0], det_z.shape[0]
    if n_t == 0 or n_d == 0:
        return np.zeros((n_t, n_d))
    y = det_z[None, :, :] - pred_z[:, None, :]  # (t, d, 2)
    S = pred_S_no_R[:, None, :, :] + det_R[None, :, :, :]  # (t, d, 2, 2)
    # closed-form 2x2 inverse: vectorised over all pairs
    a, b, c, d = S[..., 0, 0], S[..., 0, 1], S[..., 1, 0], S[..., 1, 1]
    det = a * d - b * c
    y0, y1 = y[..., 0], y[..., 1]
    d2: F64 = (d * y0 * y0 - (b + c) * y0 * y1 + a * y1 * y1) / det
    return d2


@dataclass(frozen=True, slots=True)
class Assignment:
    """Result of one association: index pairs and the leftovers."""

    pairs: tuple[tuple[int, int], ...]  # (track index, detection index)
    unmatched_tracks: tuple[int, ...]
    unmatched_detections: tuple[int, ...]
    in_some_gate: npt.NDArray[np.bool_]  # per detection: inside at least one track's gate


def assign(cost: F64, gate: float) -> Assignment:
    """Minimum-total-cost one-to-one assignment among pairs with ``cost <= gate``."""
    n_t, n_d = cost.shape
    ok = cost <= gate
    pairs: list[tuple[int, int]] = []
    if n_t and n_d and ok.any():
        rows, cols = linear_sum_assignment(np.where(ok, cost, _GATED_COST))
        pairs = [(int(r), int(c)) for r, c in zip(rows, cols, strict=True) if ok[r, c]]
    in_gate = np.asarray(ok.any(axis=0) if n_t else np.zeros(n_d, dtype=np.bool_),
                         dtype=np.bool_)
    used_t = {p[0] for p in pairs}
    used_d = {p[1] for p in pairs}
    return Assignment(
        pairs=tuple(pairs),
        unmatched_tracks=tuple(i for i in range(n_t) if i not in used_t),
        unmatched_detections=tuple(j for j in range(n_d) if j not in used_d),
        in_some_gate=in_gate,
    )
