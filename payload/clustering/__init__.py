"""Clustering stage: events + corner tracks -> detections (seed 002 section IV-C).

``EventClusterer(cfg.clustering, sensor).process(batch, corner_tracks) -> list[Detection]``;
corner tracks are anything with ``x_px``, ``y_px``, ``t_last_us`` arrays (:class:`CornerTracks`).
"""

from payload.clustering.clusterer import CornerTracks, CornerTrackSet, EventClusterer

__all__ = ["CornerTrackSet", "CornerTracks", "EventClusterer"]
