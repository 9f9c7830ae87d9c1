"""Which track is the primary one that CAMERA_TRACKING_*_STATUS reports.

Automatic: the oldest confirmed (or coasting) track, so the report does not jump between
intruders. The operator overrides it with MAV_CMD_CAMERA_TRACK_POINT / _RECTANGLE (normalised
image coordinates, 0..1, origin top left) and releases the override with
MAV_CMD_CAMERA_STOP_TRACKING, which returns to automatic selection. A picked track that is
deleted or disappears also returns to automatic selection.
"""

from __future__ import annotations

import math
from enum import Enum

from payload.track import Track, TrackStatus


class PickMode(str, Enum):
    AUTO = "auto"
    POINT = "point"
    RECTANGLE = "rectangle"


def _reported(tracks: list[Track]) -> list[Track]:
    return [t for t in tracks if t.status in (TrackStatus.CONFIRMED, TrackStatus.COASTING)]


class PrimarySelector:
    """Holds the operator's pick and resolves the primary track of each track list.

    :param width_px: sensor width, to normalise pixel coordinates.
    :param height_px: sensor height.
    :param pick_radius: normalised distance within which a track centre matches a point.
    """

    def __init__(self, width_px: int, height_px: int, pick_radius: float) -> None:
        self.width_px = width_px
        self.height_px = height_px
        self.pick_radius = pick_radius
        self.mode = PickMode.AUTO
        self.picked_id: int | None = None

    def primary(self, tracks: list[Track]) -> Track | None:
        """The primary track of ``tracks`` (None when no confirmed/coasting track)."""
        live = _reported(tracks)
        if self.picked_id is not None:
            for t in live:
                if t.track_id == self.picked_id:
                    return t
            self.release()  # the picked intruder is gone
        if not live:
            return None
        return max(live, key=lambda t: (t.age_us, -t.track_id))

    def normalised_centre(self, t: Track) -> tuple[float, float]:
        return t.state[0] / self.width_px, t.state[1] / self.height_px

    def normalised_box(self, t: Track) -> tuple[float, float, float, float]:
        x0, y0, x1, y1 = t.box_px
        w, h = self.width_px, self.height_px
        return (min(max(x0 / w, 0.0), 1.0), min(max(y0 / h, 0.0), 1.0),
                min(max(x1 / w, 0.0), 1.0), min(max(y1 / h, 0.0), 1.0))

    def pick_point(self, tracks: list[Track], x: float, y: float, radius: float) -> Track | None:
        """Pick the track nearest the normalised point ``(x, y)``.

        Eligible: the point is inside the track's box, or its centre is within
        ``max(radius, pick_radius)`` (normalised, aspect-correct by the image width).
        Returns the picked track, or None (the pick is unchanged).
        """
        reach = max(radius if math.isfinite(radius) else 0.0, self.pick_radius)
        best: tuple[float, Track] | None = None
        for t in _reported(tracks):
            cx, cy = self.normalised_centre(t)
            # distance in units of the image width, so a radius means the same both ways
            d = math.hypot(cx - x, (cy - y) * self.height_px / self.width_px)
            bx0, by0, bx1, by1 = self.normalised_box(t)
            inside = bx0 <= x <= bx1 and by0 <= y <= by1
            if (inside or d <= reach) and (best is None or d < best[0]):
                best = (d, t)
        if best is None:
            return None
        self.mode, self.picked_id = PickMode.POINT, best[1].track_id
        return best[1]

    def pick_rectangle(self, tracks: list[Track], x0: float, y0: float, x1: float,
                       y1: float) -> Track | None:
        """Pick the track whose box best overlaps the normalised rectangle (highest IoU > 0)."""
        ax0, ax1 = sorted((x0, x1))
        ay0, ay1 = sorted((y0, y1))
        area_a = (ax1 - ax0) * (ay1 - ay0)
        best: tuple[float, Track] | None = None
        for t in _reported(tracks):
            bx0, by0, bx1, by1 = self.normalised_box(t)
            iw = min(ax1, bx1) - max(ax0, bx0)
            ih = min(ay1, by1) - max(ay0, by0)
            if iw <= 0 or ih <= 0:
                continue
            inter = iw * ih
            iou = inter / (area_a + (bx1 - bx0) * (by1 - by0) - inter)
            if best is None or iou > best[0]:
                best = (iou, t)
        if best is None:
            return None
        self.mode, self.picked_id = PickMode.RECTANGLE, best[1].track_id
        return best[1]

    def release(self) -> None:
        self.mode, self.picked_id = PickMode.AUTO, None
