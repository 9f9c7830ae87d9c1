"""Steps 1-2 of the detection gate (``payload.clustering.gate``): one package's clusterer
detections -> merged groups.

Boxes that overlap once dilated by ``merge_gap_px`` are one group (connected components:
the clusterer splits a car along its contour); a group larger than ``max_size_m`` on the
ground is dropped (``gate_too_large``, one per group; the other members of a group are
``gate_merged``); each group notes the live corner tracks in its box
(their ids, and their median speed for the texture rule), and, for groups larger than a
person, the package's ON / OFF events inside it (the polarity rule).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from payload.clustering._gate_kernels import box_components, box_polarity_counts
from payload.clustering._gate_texture import TrackOrigins
from payload.clustering.clusterer import CornerInput, _as_tracks
from payload.config.schema import DetectionGateConfig
from payload.detection import Detection, pooled_spread
from payload.events import EventArray
from payload.stage import StageStats


@dataclass
class Group:
    """One merged group of one package: a detection plus the corner-track ids in its box."""

    det: Detection
    track_ids: np.ndarray
    on: int = 0
    off: int = 0
    """ON / OFF events of the package inside the group's box (0 / 0 without events)."""
    edge: int = 0
    cell_events: int = 0
    """events of the package in the box's light-edge cells / in all its cells."""
    track_speed_px_s: float = math.nan
    """median speed of the live corner tracks in the box old enough to have one."""



def rows16(ev: EventArray) -> np.ndarray:
    """The events as contiguous ``(n, 8)`` int16 rows (a view when contiguous)."""
    if ev.flags.c_contiguous:
        return np.ndarray((ev.shape[0], 8), np.int16, ev.data if ev.shape[0] else None)
    return np.ascontiguousarray(ev).view(np.int16).reshape(-1, 8)


def _has_ids(tracks: CornerInput) -> bool:
    return isinstance(tracks, np.ndarray) and "id" in (tracks.dtype.names or ())


def _median(speed: np.ndarray | None, inside: np.ndarray) -> float:
    """Median of the speeds selected by ``inside`` that are known (NaN without any). A
    sorted list: a box holds a few tracks, where ``np.median`` costs ~80 µs a call."""
    if speed is None:
        return math.nan
    v = sorted(x for x in speed[inside].tolist() if x == x)  # NaN != NaN
    n = len(v)
    if not n:
        return math.nan
    return v[n // 2] if n % 2 else 0.5 * (v[n // 2 - 1] + v[n // 2])


def _track_ids(tracks: CornerInput, n: int) -> np.ndarray:
    """Stable id per corner track; without an ``id`` field, the track's pixel stands in."""
    if _has_ids(tracks):
        assert isinstance(tracks, np.ndarray)
        return np.asarray(tracks["id"], dtype=np.int64)
    tr = _as_tracks(tracks)
    if n == 0:
        return np.empty(0, np.int64)
    return (np.floor(tr.x_px).astype(np.int64) << 20) | np.floor(tr.y_px).astype(np.int64)


class GroupMerger:
    """Merges one package's detections into groups (``merge``) and counts their events'
    polarities (``count_polarity``); drops go to the gate's ``stats``.

    :param max_size_px: larger box side above which a group is dropped (0 = off).
    :param polarity_min_px: geometric-mean box side from which polarities are counted.
    :param origins: the texture rule's track table, or None (rule off).
    """

    def __init__(self, cfg: DetectionGateConfig, max_size_px: float, polarity_min_px: float,
                 origins: TrackOrigins | None, stats: StageStats) -> None:
        self.cfg = cfg
        self._max_size_px = max_size_px
        self._polarity_min_px = polarity_min_px
        self._origins = origins
        self.stats = stats

    def merge(self, dets: list[Detection], corner_tracks: CornerInput, t_end_us: int
               ) -> list[Group]:
        cfg = self.cfg
        if not dets:
            return []
        boxes = np.array([d.box_px for d in dets], dtype=np.float64)
        n_ev = np.array([d.n_events for d in dets], dtype=np.float64)
        cen = np.array([d.centroid_px for d in dets], dtype=np.float64)
        lab = box_components(boxes, float(cfg.merge_gap_px))
        tr = _as_tracks(corner_tracks)
        ids = _track_ids(corner_tracks, len(tr.x_px))
        live = tr.t_last_us >= t_end_us - cfg.corner_max_age_us
        tx, ty, tid = tr.x_px[live], tr.y_px[live], ids[live]
        # speeds need real track ids (without them the pixel stands in: no track moves)
        speed = (self._origins.speeds_px_s(ids, tr.x_px, tr.y_px, tr.t_last_us,
                                           cfg.texture_min_track_age_us)[live]
                 if self._origins is not None and _has_ids(corner_tracks) else None)
        out: list[Group] = []
        large = 0
        merged = 0
        mg = cfg.corner_margin_px
        for g in np.unique(lab).tolist():
            sel = np.flatnonzero(lab == g)
            if len(sel) == 1:
                # a lone detection (most groups): Python floats, the same IEEE operations
                # as the numpy path below on one element (a one-element sum is the element)
                d = dets[int(sel[0])]
                bx0, by0, bx1, by1 = d.box_px
                if self._max_size_px > 0 and max(bx1 - bx0, by1 - by0) > self._max_size_px:
                    large += 1
                    continue
                inside = (tx >= bx0 - mg) & (tx < bx1 + mg) & (ty >= by0 - mg) & (ty < by1 + mg)
                tot1 = float(d.n_events)
                cx, cy = d.centroid_px
                out.append(Group(Detection(
                    t_us=d.t_us, box_px=(float(bx0), float(by0), float(bx1), float(by1)),
                    centroid_px=((float(cx) * tot1 / tot1, float(cy) * tot1 / tot1) if tot1
                                 else (float(cx), float(cy))),
                    n_events=int(tot1), n_corner_tracks=int(np.count_nonzero(inside)),
                    score=d.score, cluster_id=d.cluster_id, centroid_t_us=d.centroid_t_us,
                    spread_px=d.spread_px),
                    tid[inside], track_speed_px_s=_median(speed, inside)))
                continue
            # the gate counts detections in and groups out: the members a group absorbs
            # are counted, or a car split along its contour went missing from the counters
            merged += len(sel) - 1
            x0, y0 = boxes[sel, 0].min(), boxes[sel, 1].min()
            x1, y1 = boxes[sel, 2].max(), boxes[sel, 3].max()
            if self._max_size_px > 0 and max(x1 - x0, y1 - y0) > self._max_size_px:
                large += 1
                continue
            inside = (tx >= x0 - mg) & (tx < x1 + mg) & (ty >= y0 - mg) & (ty < y1 + mg)
            w = n_ev[sel]
            tot = float(w.sum())
            members = [dets[i] for i in sel]
            # the merged centroid's instant: the event-weighted mean of the members' instants
            ct = np.array([d.centroid_time_us for d in members], dtype=np.float64)
            out.append(Group(Detection(
                t_us=max(d.t_us for d in members),
                box_px=(float(x0), float(y0), float(x1), float(y1)),
                centroid_px=(float((cen[sel, 0] * w).sum() / tot) if tot else float(cen[sel, 0].mean()),
                             float((cen[sel, 1] * w).sum() / tot) if tot else float(cen[sel, 1].mean())),
                n_events=int(tot), n_corner_tracks=int(np.count_nonzero(inside)),
                score=max(d.score for d in members),
                cluster_id=min(d.cluster_id for d in members),
                centroid_t_us=round(float((ct * w).sum() / tot)) if tot else int(ct.max()),
                spread_px=pooled_spread(members)),
                tid[inside], track_speed_px_s=_median(speed, inside)))
        self.stats.drop("gate_too_large", large)
        self.stats.drop("gate_merged", merged)
        return out

    def count_polarity(self, groups: list[Group], events: EventArray) -> None:
        # only groups large enough for the rule (most are person-sized): the kernel's pass
        # over the package's events is then skipped in most packages
        a_min = self._polarity_min_px ** 2
        big = [g for g in groups
               if (g.det.box_px[2] - g.det.box_px[0]) * (g.det.box_px[3] - g.det.box_px[1])
               >= a_min]
        if not big:
            return
        boxes = np.array([g.det.box_px for g in big], dtype=np.float64)
        counts = np.empty((len(big), 2), dtype=np.int64)
        box_polarity_counts(rows16(events), boxes, counts)
        for g, (on, off) in zip(big, counts.tolist(), strict=True):
            g.on, g.off = on, off
