"""Plain-numpy twin of ``payload.cornertracks._kernels.expire_and_snapshot`` (the code the
corner-track stage ran per package before the kernel)."""

from __future__ import annotations

import numpy as np

from payload.cornertracks.tracker import TRACK_DTYPE


def expire_and_snapshot(tid, tx, ty, tt, tn, alive, split_polarity, min_t_us):
    """Returns ``(snapshot, n_expired)``; ``alive`` is updated in place."""
    stale = alive & (tt < min_t_us)
    alive &= ~stale
    s_idx, k_idx = np.nonzero(alive)
    out = np.empty(s_idx.size, TRACK_DTYPE)
    out["id"] = tid[s_idx, k_idx]
    out["x"] = tx[s_idx, k_idx]
    out["y"] = ty[s_idx, k_idx]
    out["t_last_us"] = tt[s_idx, k_idx]
    out["n_updates"] = tn[s_idx, k_idx]
    out["polarity"] = s_idx if split_polarity else 0
    return out[np.argsort(out["id"], kind="stable")], int(stale.sum())
