"""The clustering stage: events + corner tracks -> :class:`~payload.detection.Detection` list.

Algorithm (seed 002 section IV-C, parameters of grvc_e_clustering, DESIGN.md section 5), run
per event in ``_kernels.cluster_events``:

1. The window holds the last ``window_events`` events, none older than ``window_span_us``;
   a cluster's members are its events still in the window.
2. A new event joins a cluster when its Manhattan distance to the cluster centre is at most
   ``radius_px``, or else to one of ``kappa`` members drawn at random from the cluster's last
   ``sample_size`` members. Every cluster is tested.
3. No cluster: a new one starts at the event. One: the event joins it. Several: they merge
   into the one with most members (count-weighted centre) and the event joins it.
4. The centre follows its events: ``mu <- alpha * mu + (1 - alpha) * x``.
5. A cluster expires when it receives no event for ``cluster_timeout_us`` (by time: a
   hovering drone at night sees few events) or when its last member leaves the window.

After each batch, every cluster that received events in the batch is published as a
detection if it has at least ``min_events`` members and at least ``min_corner_tracks`` live
corner tracks inside its box dilated by ``corner_margin_px``; otherwise it is counted in
``stats.dropped`` as ``cluster_too_small`` or ``cluster_few_corner_tracks`` (units: one
cluster in one batch). ``cluster_expired`` counts expired clusters, ``cluster_merged``
absorbed ones, ``cluster_capacity`` events left unclustered because all ``max_clusters``
slots were in use. ``events_out`` counts the member events of the published detections
(members stay in the window over several batches, so it can exceed ``events_in``); the
gauge ``detections`` counts the detections published since the stage was built (the
gate's ``events_in``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np
import numpy.typing as npt

from payload.clustering import _kernels as K
from payload.config.schema import ClusterConfig
from payload.detection import Detection
from payload.events import EventBatch, Sensor
from payload.stage import StageStats


class CornerTrackSet(Protocol):
    """What the clusterer reads from the corner-track stage: one entry per live track."""

    @property
    def x_px(self) -> npt.NDArray[np.floating] | npt.NDArray[np.integer]: ...
    @property
    def y_px(self) -> npt.NDArray[np.floating] | npt.NDArray[np.integer]: ...
    @property
    def t_last_us(self) -> npt.NDArray[np.int64]: ...


@dataclass(frozen=True)
class CornerTracks:
    """Plain arrays of corner-track positions (px) and last-update times (µs)."""

    x_px: npt.NDArray[np.float64]
    y_px: npt.NDArray[np.float64]
    t_last_us: npt.NDArray[np.int64]

    @staticmethod
    def empty() -> CornerTracks:
        return CornerTracks(np.empty(0), np.empty(0), np.empty(0, dtype=np.int64))

    @staticmethod
    def of(x_px: npt.ArrayLike, y_px: npt.ArrayLike, t_last_us: npt.ArrayLike) -> CornerTracks:
        x = np.asarray(x_px, dtype=np.float64).ravel()
        y = np.asarray(y_px, dtype=np.float64).ravel()
        t = np.asarray(t_last_us, dtype=np.int64).ravel()
        if not x.shape == y.shape == t.shape:
            raise ValueError(f"corner track arrays differ in length: {x.shape} {y.shape} {t.shape}")
        return CornerTracks(x, y, t)


CornerInput = CornerTrackSet | np.ndarray | None
"""Corner tracks as :class:`CornerTracks` (or any ``CornerTrackSet``), as the structured
array of ``payload.cornertracks.CornerTracker.process``/``tracks_snapshot`` (fields ``x``,
``y``, ``t_last_us``), or None (no tracks)."""


def _as_tracks(tracks: CornerInput) -> CornerTracks:
    if tracks is None:
        return CornerTracks.empty()
    if isinstance(tracks, CornerTracks):
        return tracks
    if isinstance(tracks, np.ndarray):
        names = tracks.dtype.names or ()
        if not {"x", "y", "t_last_us"} <= set(names):
            raise ValueError(f"corner track array needs fields x, y, t_last_us; has {names}")
        return CornerTracks.of(tracks["x"], tracks["y"], tracks["t_last_us"])
    return CornerTracks.of(tracks.x_px, tracks.y_px, tracks.t_last_us)


class EventClusterer:
    """Stage ``clustering``: ``process(batch, corner_tracks) -> list[Detection]``.

    :param cfg: the ``clustering`` config section.
    :param sensor: geometry of the stream (kept for box clipping and checks).
    """

    name = "clustering"

    def __init__(self, cfg: ClusterConfig, sensor: Sensor) -> None:
        self.cfg = cfg
        self.sensor = sensor
        self.stats = StageStats(self.name)
        self._n_detections = 0  # published since built (gauge ``detections``)
        w, cap, m = cfg.window_events, cfg.max_clusters, cfg.sample_size
        self._ring_t = np.zeros(w, dtype=np.int64)
        self._ring_x = np.zeros(w, dtype=np.int32)
        self._ring_y = np.zeros(w, dtype=np.int32)
        self._ring_lab = np.full(w, -1, dtype=np.int32)
        self._ring_link = np.full((w, 2), -1, dtype=np.int64)
        self._ring_meta = np.zeros(3, dtype=np.int64)
        self._cl_f = np.zeros((cap, 2), dtype=np.float64)
        self._cl_i = np.zeros((cap, K.N_CL_I), dtype=np.int64)
        self._samp = np.zeros((cap, m, 2), dtype=np.int32)
        self._samp_meta = np.zeros((cap, 2), dtype=np.int64)
        self._act = np.full(cap, -1, dtype=np.int64)
        self._free = np.zeros(cap, dtype=np.int64)
        self._pool_meta = np.zeros(2, dtype=np.int64)
        self._counters = np.zeros(K.N_COUNTERS, dtype=np.int64)
        self._scratch = np.zeros(cap, dtype=np.int64)
        self._box = np.zeros((cap, 4), dtype=np.int64)
        self._sums = np.zeros((cap, 5), dtype=np.float64)
        self._reported = np.zeros(K.N_COUNTERS, dtype=np.int64)
        self.last_labels: npt.NDArray[np.int64] = np.empty(0, dtype=np.int64)
        K.init_state(self._cl_i, self._samp_meta, self._act, self._free, self._pool_meta,
                     self._ring_meta, self._counters)

    # -- inspection -------------------------------------------------------------------
    @property
    def n_active(self) -> int:
        """Clusters alive now."""
        return int(self._pool_meta[0])

    @property
    def counters(self) -> dict[str, int]:
        c = self._counters
        return {
            "created": int(c[K.K_CREATED]), "merged": int(c[K.K_MERGED]),
            "expired_timeout": int(c[K.K_EXPIRED_TIMEOUT]),
            "expired_empty": int(c[K.K_EXPIRED_EMPTY]),
            "capacity": int(c[K.K_CAPACITY]), "assigned": int(c[K.K_ASSIGNED]),
        }

    def clusters(self) -> dict[int, dict[str, float]]:
        """Live clusters by id: centre ``cx``/``cy`` (px), ``n`` members in the window,
        ``total`` events ever, ``t_first_us``/``t_last_us``."""
        out: dict[int, dict[str, float]] = {}
        for c in self._act[: int(self._pool_meta[0])]:
            row = self._cl_i[c]
            out[int(row[K.I_UID])] = {
                "cx": float(self._cl_f[c, 0]), "cy": float(self._cl_f[c, 1]),
                "n": int(row[K.I_N]), "total": int(row[K.I_TOTAL]),
                "t_first_us": int(row[K.I_T_FIRST]), "t_last_us": int(row[K.I_T_LAST]),
            }
        return out

    # -- processing -------------------------------------------------------------------
    def process(self, batch: EventBatch, corner_tracks: CornerInput = None
                ) -> list[Detection]:
        """Cluster the batch's events; return the detections of clusters active in it.

        ``self.last_labels`` holds, per input event, the id of the cluster it joined (-1 =
        capacity drop); ids equal ``Detection.cluster_id``.
        """
        with self.stats.timed() as io:
            ev = batch.events
            n = len(ev)
            t = np.ascontiguousarray(ev["t"], dtype=np.int64)
            x = np.ascontiguousarray(ev["x"], dtype=np.int32)
            y = np.ascontiguousarray(ev["y"], dtype=np.int32)
            labels = np.empty(n, dtype=np.int64)
            cfg = self.cfg
            args = (self._ring_t, self._ring_x, self._ring_y, self._ring_lab, self._ring_link,
                    self._ring_meta,
                    self._cl_f, self._cl_i, self._samp, self._samp_meta, self._act, self._free,
                    self._pool_meta, self._counters)
            if n:
                K.cluster_events(t, x, y, float(cfg.radius_px), int(cfg.kappa),
                                 float(cfg.centre_alpha), int(cfg.window_span_us),
                                 int(cfg.cluster_timeout_us), *args, self._scratch, labels)
            # silence is information: clusters expire at the batch end even with no events
            K.advance_time(int(batch.t_end_us), int(cfg.window_span_us),
                           int(cfg.cluster_timeout_us), self._ring_t, self._ring_lab,
                           self._ring_link, self._ring_meta, self._cl_i, self._act, self._free,
                           self._pool_meta, self._counters)
            self.last_labels = labels
            dets = self._detections(batch, _as_tracks(corner_tracks))
            self._count_drops()
            io[:] = [n, sum(d.n_events for d in dets)]
        # events_out counts the detections' member events (windowed, so it can pass
        # events_in): the detections themselves, which the gate's events_in counts, here
        self._n_detections += len(dets)
        self.stats.gauges["detections"] = float(self._n_detections)
        return dets

    def _detections(self, batch: EventBatch, tracks: CornerTracks) -> list[Detection]:
        cfg = self.cfg
        n_act = int(self._pool_meta[0])
        if n_act == 0:
            return []
        K.cluster_summaries(self._ring_t, self._ring_x, self._ring_y, self._ring_lab,
                            self._ring_meta, self._box, self._sums)
        t_oldest = int(self._ring_t[self._ring_meta[0]]) if self._ring_meta[1] else 0
        slots = self._act[:n_act]
        cl = self._cl_i[slots]
        fresh = cl[:, K.I_T_LAST] >= batch.t_begin_us
        n_mem = cl[:, K.I_N]
        big = n_mem >= cfg.min_events
        self.stats.drop("cluster_too_small", int(np.count_nonzero(fresh & ~big)))
        cand = np.flatnonzero(fresh & big)
        cand = cand[np.argsort(cl[cand, K.I_UID], kind="stable")]
        live = tracks.t_last_us >= batch.t_end_us - cfg.corner_max_age_us
        tx, ty = tracks.x_px[live], tracks.y_px[live]
        need = cfg.min_corner_tracks
        out: list[Detection] = []
        few = 0
        for j in cand:
            c = int(slots[j])
            bx0, by0, bx1, by1 = (int(v) for v in self._box[c])
            # box over pixel cells: x1/y1 exclusive
            x0, y0, x1, y1 = float(bx0), float(by0), float(bx1 + 1), float(by1 + 1)
            mg = cfg.corner_margin_px
            inside = (tx >= x0 - mg) & (tx < x1 + mg) & (ty >= y0 - mg) & (ty < y1 + mg)
            n_ct = int(np.count_nonzero(inside))
            if n_ct < need:
                few += 1
                continue
            n_ev = int(n_mem[j])
            s_ev = min(1.0, n_ev / (4.0 * cfg.min_events))
            s_ct = min(1.0, n_ct / (2.0 * need)) if need > 0 else 1.0
            mx, my = float(self._sums[c, 0] / n_ev), float(self._sums[c, 1] / n_ev)
            out.append(Detection(
                t_us=int(cl[j, K.I_T_LAST]),
                box_px=(x0, y0, x1, y1),
                centroid_px=(mx + 0.5, my + 0.5),
                n_events=n_ev,
                n_corner_tracks=n_ct,
                score=s_ev * s_ct,
                cluster_id=int(cl[j, K.I_UID]),
                centroid_t_us=t_oldest + round(float(self._sums[c, 2]) / n_ev),
                spread_px=(math.sqrt(max(float(self._sums[c, 3]) / n_ev - mx * mx, 0.0)),
                           math.sqrt(max(float(self._sums[c, 4]) / n_ev - my * my, 0.0))),
            ))
        self.stats.drop("cluster_few_corner_tracks", few)
        return out

    def _count_drops(self) -> None:
        c, r = self._counters, self._reported
        self.stats.drop("cluster_expired", int(
            c[K.K_EXPIRED_TIMEOUT] + c[K.K_EXPIRED_EMPTY] - r[K.K_EXPIRED_TIMEOUT]
            - r[K.K_EXPIRED_EMPTY]))
        self.stats.drop("cluster_merged", int(c[K.K_MERGED] - r[K.K_MERGED]))
        self.stats.drop("cluster_capacity", int(c[K.K_CAPACITY] - r[K.K_CAPACITY]))
        r[:] = c
        self.stats.gauges["active_clusters"] = float(self._pool_meta[0])
        self.stats.gauges["window_events"] = float(self._ring_meta[1])
