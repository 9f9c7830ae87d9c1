"""The ground texture's window under the camera, for cache-friendly ground renders.

The camera footprint (~21 x 16 m at 20 m, ~525 x 400 texels) is a small part of the 82 m tile
(2048^2 float32 texels, 17 MB): sampling it straight from the tile touches a new page every
texel row and the DVS state competes for the same cache. A contiguous copy of the
footprint's texels (plus a margin, so it is re-copied only every few hundred renders while
the camera drifts) halves the memory the gathers touch. Same texel values, so the render is
bit for bit the same as from the tile.
"""

from __future__ import annotations

import math

import numpy as np

from payload.sources.sim import _kernels as K

_MARGIN_TX = 48  # texels each side beyond the footprint: re-copy only after ~1 m of motion
_FULL_FRACTION = 0.9  # a footprint wider than this share of the tile samples the whole tile


class GroundWindow:
    """Chooses and caches the window for each render; ``windows`` counts the copies made."""

    def __init__(self, width_px: int, height_px: int) -> None:
        self._corners = np.array([[0.0, 0.0, 1.0], [width_px, 0.0, 1.0],
                                  [0.0, height_px, 1.0], [width_px, height_px, 1.0]])
        self._key: tuple[int, int, int, int, int] | None = None  # (tex id, v0, u0, h, w)
        self._win = np.zeros((2, 2), np.float32)
        self._full: dict[int, np.ndarray] = {}
        self.windows = 0

    def get(self, M: np.ndarray, C: np.ndarray, tex: np.ndarray,
            texel_m: float) -> tuple[np.ndarray, int, int]:
        """``(win, u0, v0)`` for :func:`K.render_albedo_spans` at camera ``(M, C)``."""
        n = tex.shape[0]
        d = self._corners @ M.T  # rays through the image corners
        if np.any(d[:, 2] >= -1e-9):
            return self._whole(tex), 0, 0  # a corner sees the sky: no bounded footprint
        s = -C[2] / d[:, 2]
        off = 0.5 * n - 0.5
        gu = (C[0] + s * d[:, 0]) / texel_m + off
        gv = (C[1] + s * d[:, 1]) / texel_m + off
        # The image rectangle maps onto the convex hull of its corners' ground points.
        lo_u, hi_u = math.floor(gu.min()) - 2, math.floor(gu.max()) + 3
        lo_v, hi_v = math.floor(gv.min()) - 2, math.floor(gv.max()) + 3
        if max(hi_u - lo_u, hi_v - lo_v) > _FULL_FRACTION * n:
            return self._whole(tex), 0, 0
        key = self._key
        if (key is not None and key[0] == id(tex) and key[1] <= lo_v and key[2] <= lo_u
                and hi_v <= key[1] + key[3] and hi_u <= key[2] + key[4]):
            return self._win, key[2] & (n - 1), key[1] & (n - 1)
        v0, u0 = lo_v - _MARGIN_TX, lo_u - _MARGIN_TX
        h, w = hi_v - lo_v + 2 * _MARGIN_TX, hi_u - lo_u + 2 * _MARGIN_TX
        # A new array, never refilled in place: frames planned earlier keep their window.
        self._win = np.empty((h, w), tex.dtype)
        K.ground_window(tex, v0 & (n - 1), u0 & (n - 1), self._win)
        self._key = (id(tex), v0, u0, h, w)
        self.windows += 1
        return self._win, u0 & (n - 1), v0 & (n - 1)

    def _whole(self, tex: np.ndarray) -> np.ndarray:
        """The tile with its first row and column repeated at the end (the wrap)."""
        full = self._full.get(id(tex))
        if full is None:
            n = tex.shape[0]
            full = self._full[id(tex)] = np.empty((n + 1, n + 1), tex.dtype)
            K.ground_window(tex, 0, 0, full)
        return full
