"""Corner tracks (seed 002 IV-C, grvc_ef_tracker): noisy corners removed, continuous ones tracked.

``CornerTracker(cfg, sensor).process(corner_batch)`` returns the current track list as a
``TRACK_DTYPE`` array (id, x, y, t_last_us, n_updates, polarity); ``tracks_snapshot()``
returns it again for the clustering stage.
"""

from payload.cornertracks.tracker import TRACK_DTYPE, CornerTracker

__all__ = ["TRACK_DTYPE", "CornerTracker"]
