"""The detection gate: clusters -> merged objects -> persistent detections.

Seed 002 IV-C/D: "intruders create groups of events close to corners with consistent
motion", and "if a cluster is not updated consistently, it is filtered out". The
clusterer's join radius (person-sized, 20 px) splits a 70 px car into several clusters
along its contour, and sensor noise, vibration and flicker make short-lived clusters that
vanish within tens of ms. Per package (never per event) this stage:

1. **merges** the clusterer's detections whose boxes, dilated by ``merge_gap_px``, overlap
   (connected components): one object, one box, an event-weighted centroid;
2. **recounts corner tracks** in each merged box and drops groups with fewer than
   ``min_corner_tracks`` (a real object's contour holds several corners, a noise blob or a
   swaying leaf edge one or two), and groups larger than ``max_size_m`` on the ground
   (``max_size_m * focal_px / altitude_m`` px: sweeping light pools, flicker regions);
3. **associates** groups with the objects of earlier packages (box overlap, dilated by
   ``assoc_margin_px``: image motion in one package), opening new objects for the rest and
   forgetting objects not seen for ``object_timeout_us``;
4. **publishes** a group only once its object has been seen for at least
   ``min_persistence_us`` of stream time in ``min_hits`` packages and its centroid has
   travelled at least ``min_travel_px`` from where it was first seen (vegetation sways in
   place, intruders translate). A confirmed object stays confirmed while it lives.

Published detections carry the object id as ``cluster_id`` (stable across packages, never
reused), which is what scoring's deduplication and the tracker want. Drops are counted in
``stats.dropped``: ``gate_few_corner_tracks``, ``gate_too_large``, ``gate_unconfirmed`` (groups, per package).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from payload.clustering.clusterer import CornerInput, _as_tracks
from payload.config.schema import DetectionGateConfig
from payload.detection import Detection
from payload.events import Sensor
from payload.stage import StageStats


@dataclass
class _Object:
    oid: int
    box: tuple[float, float, float, float]
    t_first_us: int
    t_last_us: int
    c0: tuple[float, float]
    hits: int = 1
    travel_px: float = 0.0
    confirmed: bool = False


def _components(boxes: np.ndarray, gap_px: float) -> np.ndarray:
    """Label of the connected component of each box; boxes touch within ``gap_px``."""
    n = len(boxes)
    lab = np.arange(n)
    if n < 2:
        return lab
    x0, y0, x1, y1 = (boxes[:, k] for k in range(4))
    touch = ((x0[:, None] - gap_px < x1[None, :]) & (x0[None, :] - gap_px < x1[:, None])
             & (y0[:, None] - gap_px < y1[None, :]) & (y0[None, :] - gap_px < y1[:, None]))
    # label propagation: min label over neighbours until stable (<= n rounds, n is small)
    for _ in range(n):
        new = np.where(touch, lab[None, :], n).min(axis=1)
        if np.array_equal(new, lab):
            break
        lab = new
    return lab


class DetectionGate:
    """Stage ``detection_gate``: ``process(detections, corner_tracks, t_end_us) -> list``.

    :param cfg: the ``detection`` config section.
    :param sensor: geometry (kept for the stage contract; all sizes are in px).
    """

    name = "detection_gate"

    def __init__(self, cfg: DetectionGateConfig, sensor: Sensor) -> None:
        self.cfg = cfg
        self.sensor = sensor
        self.stats = StageStats(self.name)
        self._objects: list[_Object] = []
        self._next_id = 0
        # ground size -> px for a nadir camera at the mission altitude
        self._max_size_px = cfg.max_size_m * cfg.focal_px / cfg.altitude_m

    @property
    def n_objects(self) -> int:
        return len(self._objects)

    def process(self, dets: list[Detection], corner_tracks: CornerInput, t_end_us: int
                ) -> list[Detection]:
        with self.stats.timed() as io:
            groups = self._merge(dets, corner_tracks, t_end_us)
            out = self._persist(groups, t_end_us)
            io[:] = [len(dets), len(out)]
        self.stats.gauges["objects"] = float(len(self._objects))
        return out

    # -- 1 + 2: merge and corner support ----------------------------------------------------
    def _merge(self, dets: list[Detection], corner_tracks: CornerInput, t_end_us: int
               ) -> list[Detection]:
        cfg = self.cfg
        if not dets:
            return []
        boxes = np.array([d.box_px for d in dets], dtype=np.float64)
        n_ev = np.array([d.n_events for d in dets], dtype=np.float64)
        cen = np.array([d.centroid_px for d in dets], dtype=np.float64)
        lab = _components(boxes, cfg.merge_gap_px)
        tr = _as_tracks(corner_tracks)
        live = tr.t_last_us >= t_end_us - cfg.corner_max_age_us
        tx, ty = tr.x_px[live], tr.y_px[live]
        out: list[Detection] = []
        few = large = 0
        for g in np.unique(lab):
            sel = np.flatnonzero(lab == g)
            x0, y0 = boxes[sel, 0].min(), boxes[sel, 1].min()
            x1, y1 = boxes[sel, 2].max(), boxes[sel, 3].max()
            mg = cfg.corner_margin_px
            n_ct = int(np.count_nonzero((tx >= x0 - mg) & (tx < x1 + mg)
                                        & (ty >= y0 - mg) & (ty < y1 + mg)))
            if n_ct < cfg.min_corner_tracks:
                few += 1
                continue
            if self._max_size_px > 0 and max(x1 - x0, y1 - y0) > self._max_size_px:
                large += 1
                continue
            w = n_ev[sel]
            tot = float(w.sum())
            members = [dets[i] for i in sel]
            out.append(Detection(
                t_us=max(d.t_us for d in members),
                box_px=(float(x0), float(y0), float(x1), float(y1)),
                centroid_px=(float((cen[sel, 0] * w).sum() / tot),
                             float((cen[sel, 1] * w).sum() / tot)),
                n_events=int(tot), n_corner_tracks=n_ct,
                score=max(d.score for d in members),
                cluster_id=min(d.cluster_id for d in members)))
        self.stats.drop("gate_few_corner_tracks", few)
        self.stats.drop("gate_too_large", large)
        return out

    # -- 3 + 4: persistence and travel ------------------------------------------------------
    def _persist(self, groups: list[Detection], t_end_us: int) -> list[Detection]:
        cfg = self.cfg
        objs = [o for o in self._objects if t_end_us - o.t_last_us <= cfg.object_timeout_us]
        taken: set[int] = set()
        out: list[Detection] = []
        unconfirmed = 0
        m = cfg.assoc_margin_px
        for d in sorted(groups, key=lambda d: -d.n_events):
            bx0, by0, bx1, by1 = d.box_px
            best, best_ov = None, 0.0
            for k, o in enumerate(objs):
                if k in taken:
                    continue
                ox0, oy0, ox1, oy1 = o.box
                ov = (max(0.0, min(bx1, ox1 + m) - max(bx0, ox0 - m))
                      * max(0.0, min(by1, oy1 + m) - max(by0, oy0 - m)))
                if ov > best_ov:
                    best, best_ov = k, ov
            if best is None:
                o = _Object(self._next_id, d.box_px, d.t_us, d.t_us, d.centroid_px)
                self._next_id += 1
                objs.append(o)
                taken.add(len(objs) - 1)
            else:
                o = objs[best]
                taken.add(best)
                o.box, o.t_last_us, o.hits = d.box_px, max(o.t_last_us, d.t_us), o.hits + 1
                o.travel_px = max(o.travel_px, float(np.hypot(d.centroid_px[0] - o.c0[0],
                                                              d.centroid_px[1] - o.c0[1])))
            if not o.confirmed:
                o.confirmed = (o.t_last_us - o.t_first_us >= cfg.min_persistence_us
                               and o.hits >= cfg.min_hits and o.travel_px >= cfg.min_travel_px)
            if not o.confirmed:
                unconfirmed += 1
                continue
            out.append(Detection(d.t_us, d.box_px, d.centroid_px, d.n_events,
                                 d.n_corner_tracks, d.score, o.oid))
        self._objects = objs
        self.stats.drop("gate_unconfirmed", unconfirmed)
        return sorted(out, key=lambda d: d.cluster_id)
