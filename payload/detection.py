"""The detection contract shared by clustering, tracking, publishers, the MCAP log and scoring.

A :class:`Detection` is one cluster of events that passed the clustering stage's checks at one
instant of stream time. Boxes follow ``payload.records``: ``(x0, y0, x1, y1)`` in pixels with
``x1``/``y1`` exclusive, so a detection made of the single pixel (5, 7) has box (5, 7, 6, 8).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

DETECTION_SCHEMA = "uas_payload.Detection"
DETECTION_SCHEMA_VERSION = 1


@dataclass(frozen=True, slots=True)
class Detection:
    """One detected moving object.

    :param t_us: stream time (µs) of the newest event of the cluster: the instant the box
        describes.
    :param box_px: ``(x0, y0, x1, y1)`` px, the bounding box of the member events still in
        the clusterer's window (``x1``/``y1`` exclusive; of a merged group's members, out of
        the detection gate).
    :param centroid_px: ``(x, y)`` px, mean position of those member events (pixel centres
        are at integer + 0.5, so a one-pixel cluster at (5, 7) has centroid (5.5, 7.5)).
    :param n_events: member events in the window when the detection was made.
    :param n_corner_tracks: live corner tracks inside the (dilated) box.
    :param score: confidence in [0, 1]. The clusterer sets it to
        ``min(1, n_events / (4 * min_events)) * min(1, n_corner_tracks / (2 * min_corner_tracks))``
        (the second factor is 1 when corner support is not required): a cluster just above
        both thresholds scores 0.125, one with 4x the events and 2x the tracks scores 1.
    :param cluster_id: the clusterer's id of the cluster (stable while the cluster lives,
        never reused within a run); -1 when unknown. Scoring and tracking may use it to
        recognise repeated detections of one cluster.
    :param centroid_t_us: mean stream time (µs) of the member events, i.e. the instant the
        centroid describes (up to half the clusterer's window before ``t_us``); -1 when
        unknown (then ``t_us`` stands in). Putting a centroid on the ground with the pose at
        ``t_us`` instead is off by the vehicle's travel in between: 12 cm at 5 m/s and 25 ms.
    :param spread_px: ``(sx, sy)`` px, standard deviations of the member events' x and y
        about the centroid; None when unknown (a coasted report, an older log). The tracker
        sizes a track's reported box from it (``tracking.box_sigma``, :func:`compact_box`):
        the members' bounds also hold the sparse trail of the clusterer's window and a
        walker's sun shadow.
    """

    t_us: int
    box_px: tuple[float, float, float, float]
    centroid_px: tuple[float, float]
    n_events: int
    n_corner_tracks: int
    score: float
    cluster_id: int = -1
    centroid_t_us: int = -1
    spread_px: tuple[float, float] | None = None

    @property
    def centroid_time_us(self) -> int:
        """``centroid_t_us`` when known, else ``t_us``."""
        return self.centroid_t_us if self.centroid_t_us >= 0 else self.t_us

    def __post_init__(self) -> None:
        x0, y0, x1, y1 = self.box_px
        if not all(math.isfinite(v) for v in (*self.box_px, *self.centroid_px)):
            raise ValueError(f"detection box/centroid not finite: {self.box_px} {self.centroid_px}")
        if x1 < x0 or y1 < y0:
            raise ValueError(f"detection box_px {self.box_px} has x1 < x0 or y1 < y0")
        if self.n_events < 0 or self.n_corner_tracks < 0:
            raise ValueError("detection counts must be >= 0")
        if not 0.0 <= self.score <= 1.0:
            raise ValueError(f"detection score {self.score} outside [0, 1]")
        if self.spread_px is not None and not (
                len(self.spread_px) == 2
                and all(math.isfinite(v) and v >= 0.0 for v in self.spread_px)):
            raise ValueError(f"detection spread_px {self.spread_px} must be two finite "
                             "values >= 0 (or None)")

    @property
    def width_px(self) -> float:
        return self.box_px[2] - self.box_px[0]

    @property
    def height_px(self) -> float:
        return self.box_px[3] - self.box_px[1]

    def to_json(self) -> dict[str, Any]:
        """Plain JSON-able dict (lists for tuples); inverse of :meth:`from_json`."""
        return {
            "t_us": self.t_us,
            "box_px": list(self.box_px),
            "centroid_px": list(self.centroid_px),
            "n_events": self.n_events,
            "n_corner_tracks": self.n_corner_tracks,
            "score": self.score,
            "cluster_id": self.cluster_id,
            "centroid_t_us": self.centroid_t_us,
            "spread_px": None if self.spread_px is None else list(self.spread_px),
        }

    @staticmethod
    def from_json(d: dict[str, Any]) -> Detection:
        """Build from :meth:`to_json` output; ``KeyError`` names a missing field."""
        box = tuple(float(v) for v in d["box_px"])
        cen = tuple(float(v) for v in d["centroid_px"])
        if len(box) != 4 or len(cen) != 2:
            raise ValueError(f"detection box_px needs 4 values and centroid_px 2, got {d}")
        return Detection(
            t_us=int(d["t_us"]),
            box_px=box,  # type: ignore[arg-type]
            centroid_px=cen,  # type: ignore[arg-type]
            n_events=int(d["n_events"]),
            n_corner_tracks=int(d["n_corner_tracks"]),
            score=float(d["score"]),
            cluster_id=int(d.get("cluster_id", -1)),
            centroid_t_us=int(d.get("centroid_t_us", -1)),
            spread_px=_spread(d.get("spread_px")),
        )


def _spread(v: Any) -> tuple[float, float] | None:
    """``spread_px`` of a JSON detection: absent or null (logs before it) -> None."""
    if v is None:
        return None
    sx, sy = (float(u) for u in v)
    return (sx, sy)


def compact_box(d: Detection, sigmas: float) -> tuple[float, float, float, float]:
    """The object's box from the members' spread: ``centroid +- sigmas * spread_px`` per
    axis (plus the half pixel of the members' own extent), within the members' bounds
    ``d.box_px``; ``d.box_px`` itself when the spread is unknown or ``sigmas`` is 0.

    For events spread evenly over a width L, sigma = L / sqrt(12), so ``sigmas = sqrt(3)``
    gives back L; a dense body with a sparse tail (the window's trail, a sun shadow) gets a
    box around the body.
    """
    if d.spread_px is None or sigmas <= 0.0:
        return d.box_px
    x0, y0, x1, y1 = d.box_px
    (cx, cy), (sx, sy) = d.centroid_px, d.spread_px
    ax0, ax1 = _side(x0, x1, cx, sigmas * sx)
    ay0, ay1 = _side(y0, y1, cy, sigmas * sy)
    return (ax0, ay0, ax1, ay1)


def _side(lo: float, hi: float, c: float, half: float) -> tuple[float, float]:
    """``[c - half - 0.5, c + half + 0.5]`` (the spread is of pixel centres; a pixel is 1 px
    wide) cut to ``[lo, hi]``. A centroid lies at least half a pixel inside the members'
    bounds, so the side keeps >= 1 px; one outside them (a hand-made detection) keeps the
    bounds."""
    a, b = max(lo, c - half - 0.5), min(hi, c + half + 0.5)
    return (a, b) if b > a else (lo, hi)


def pooled_spread(ds: Sequence[Detection]) -> tuple[float, float] | None:
    """Spread of the union of ``ds``'s member events (each weighted by ``n_events``), or None
    when one of them has no spread or none has events: the second moments about the pooled
    centroid, ``sum n_i (s_i^2 + (c_i - c)^2) / sum n_i`` per axis."""
    tot = sum(d.n_events for d in ds)
    spreads = [d.spread_px for d in ds]
    if tot <= 0 or any(s is None for s in spreads):
        return None
    cx = sum(d.n_events * d.centroid_px[0] for d in ds) / tot
    cy = sum(d.n_events * d.centroid_px[1] for d in ds) / tot
    vx = vy = 0.0
    for d, s in zip(ds, spreads, strict=True):
        assert s is not None
        vx += d.n_events * (s[0] ** 2 + (d.centroid_px[0] - cx) ** 2)
        vy += d.n_events * (s[1] ** 2 + (d.centroid_px[1] - cy) ** 2)
    return (math.sqrt(vx / tot), math.sqrt(vy / tot))
