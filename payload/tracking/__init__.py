"""Tracking stage: Kalman multi-target tracker, association, tracking checker, MOT metrics.

>>> from payload.config.schema import TrackingConfig
>>> from payload.tracking import MultiTargetTracker
>>> tracker = MultiTargetTracker(TrackingConfig(), sensor)      # doctest: +SKIP
>>> tracks = tracker.process(detections, t_us=batch.t_end_us)   # doctest: +SKIP
"""

from payload.tracking.tracker import MultiTargetTracker

__all__ = ["MultiTargetTracker"]
