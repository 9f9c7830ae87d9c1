"""HOTA / DetA / AssA / LocA through TrackEval (Luiten et al., IJCV 2021, the authors' code).

The frames are those of :func:`payload.tracking.metrics.mot_frames` (one per truth sample:
visible intruders against the reported tracks of the latest tracker output no older than
``max_lag_us``), so HOTA and MOTA judge the same data. The similarity of a pair is its box
IoU, unthresholded: TrackEval sweeps the match threshold alpha = 0.05, 0.10, ..., 0.95 itself,
and the headline ``hota``, ``deta``, ``assa``, ``loca`` are means over those 19 alphas, as
TrackEval reports them.

TrackEval (PyPI ``trackeval``) is an optional dependency installed with ``--no-deps`` by
``scripts/setup_env.sh``: its declared dependencies pull the non-headless opencv, which would
clash with ours; HOTA itself needs only numpy and scipy. Without it :func:`hota_metrics`
raises :class:`HotaUnavailableError`, which names the install command.
"""

from __future__ import annotations

import contextlib
import functools
import io
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np

from payload.errors import PayloadError
from payload.records import TruthSample
from payload.track import Track
from payload.tracking.metrics import iou_matrix, mot_frames, target_minutes

Box = tuple[float, float, float, float]
INSTALL_HINT = '.venv/bin/python -m pip install --no-deps "trackeval==1.3.0"'
# TrackEval's per-sequence arrays (one value per alpha) that combine_sequences needs to pool
_POOL_FIELDS = ("HOTA_TP", "HOTA_FN", "HOTA_FP", "AssA", "AssRe", "AssPr", "LocA")
_HEADLINE = {"hota": "HOTA", "deta": "DetA", "assa": "AssA", "loca": "LocA", "detre": "DetRe",
             "detpr": "DetPr", "assre": "AssRe", "asspr": "AssPr"}


class HotaUnavailableError(PayloadError, ImportError):
    """TrackEval is not installed (HOTA is optional; every other metric still works)."""


@functools.cache
def _hota_class() -> Any:
    """TrackEval's ``HOTA`` metric class, imported once. The package prints "Error importing
    BURST ..." on stdout when pycocotools is missing (BURST is a dataset reader we never use):
    swallowed, so that ``payload score`` output stays clean."""
    try:
        with contextlib.redirect_stdout(io.StringIO()):
            from trackeval.metrics import HOTA
    except ImportError as exc:
        raise HotaUnavailableError(
            f"HOTA needs the optional package 'trackeval' ({exc}); install it with: "
            f"{INSTALL_HINT} (scripts/setup_env.sh does)") from exc
    return HOTA


def hota_available() -> bool:
    """True when TrackEval imports (check before a long run rather than fail after it)."""
    try:
        _hota_class()
    except HotaUnavailableError:
        return False
    return True


def trackeval_data(frames: Iterable[tuple[Sequence[int], Sequence[Box], Sequence[int],
                                          Sequence[Box]]]) -> dict[str, Any]:
    """TrackEval's per-sequence ``data`` dict from (gt ids, gt boxes, track ids, track boxes)
    per frame: ids renumbered 0..n-1 in order of first appearance, IoU similarity matrices."""
    gt_map: dict[int, int] = {}
    tr_map: dict[int, int] = {}
    gt_ids, tr_ids, sims = [], [], []
    n_gt = n_tr = 0
    for gid, gbox, tid, tbox in frames:
        gt_ids.append(np.array([gt_map.setdefault(i, len(gt_map)) for i in gid], dtype=int))
        tr_ids.append(np.array([tr_map.setdefault(i, len(tr_map)) for i in tid], dtype=int))
        sims.append(iou_matrix(gbox, tbox).reshape(len(gid), len(tid)))
        n_gt += len(gid)
        n_tr += len(tid)
    return {"num_timesteps": len(gt_ids), "gt_ids": gt_ids, "tracker_ids": tr_ids,
            "similarity_scores": sims, "num_gt_dets": n_gt, "num_tracker_dets": n_tr,
            "num_gt_ids": len(gt_map), "num_tracker_ids": len(tr_map)}


def _summary(res: Mapping[str, Any]) -> dict[str, Any]:
    out: dict[str, Any] = {k: float(np.mean(res[v])) for k, v in _HEADLINE.items()}
    out["hota_alpha0"] = float(res["HOTA"][0])  # alpha = 0.05: nearly detection-free
    out["per_alpha"] = {f: [float(x) for x in res[f]] for f in _POOL_FIELDS}
    return out


def hota_metrics(tracks_by_time: Mapping[int, Iterable[Track]],
                 truth_samples: Sequence[TruthSample], *, max_lag_us: int = 50_000,
                 include_coasting: bool = False) -> dict[str, Any]:
    """HOTA of a run (inputs as :func:`payload.tracking.metrics.mot_metrics`).

    :param tracks_by_time: tracker output by stream time (µs).
    :param truth_samples: ground truth of the run, in time order.
    :param max_lag_us: a tracker output older than this at a truth time counts as no output.
    :param include_coasting: score coasting tracks as hypotheses too (default: confirmed only,
        the frames MOTA uses).
    :return: ``hota``, ``deta``, ``assa``, ``loca`` (and ``detre``, ``detpr``, ``assre``,
        ``asspr``): means over TrackEval's 19 alpha thresholds, in [0, 1];
        ``hota_alpha0`` (alpha = 0.05); ``num_gt_dets``, ``num_tracker_dets``,
        ``target_minutes``; ``per_alpha`` (the arrays :func:`combine_hota` pools).
    :raises HotaUnavailableError: TrackEval is not installed.
    """
    hota_cls = _hota_class()
    frames = [([t.target_id for t in gt], [t.box_px for t in gt],
               [h.track_id for h in hyp], [h.box_px for h in hyp])
              for gt, hyp in mot_frames(tracks_by_time, truth_samples, max_lag_us,
                                        include_coasting)]
    data = trackeval_data(frames)
    res = hota_cls().eval_sequence(data)
    out = _summary(res)
    out["num_gt_dets"] = data["num_gt_dets"]
    out["num_tracker_dets"] = data["num_tracker_dets"]
    out["target_minutes"] = target_minutes(truth_samples, data["num_gt_dets"])
    return out


def combine_hota(results: Sequence[Mapping[str, Any]]) -> dict[str, Any] | None:
    """Pool :func:`hota_metrics` results of several runs as TrackEval pools sequences
    (``HOTA.combine_sequences``: TP/FN/FP summed, AssA and LocA weighted by TP); None for
    no results."""
    if not results:
        return None
    all_res = {str(k): {f: np.asarray(r["per_alpha"][f], dtype=np.float64)
                        for f in _POOL_FIELDS} for k, r in enumerate(results)}
    res = _hota_class()().combine_sequences(all_res)
    out = _summary(res)
    out["num_gt_dets"] = sum(int(r["num_gt_dets"]) for r in results)
    out["num_tracker_dets"] = sum(int(r["num_tracker_dets"]) for r in results)
    out["target_minutes"] = sum(float(r["target_minutes"]) for r in results)
    return out
