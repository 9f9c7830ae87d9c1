"""The track contract shared by the tracker, geolocation, publishers (zenoh, MAVLink), the MCAP
log and scoring.

A :class:`Track` is the tracker's belief about one intruder at one instant of stream time.
Image coordinates follow ``payload.detection``: pixel centres at integer + 0.5, boxes
``(x0, y0, x1, y1)`` px with ``x1``/``y1`` exclusive. ``state`` is the constant-velocity
Kalman state ``(x, y, vx, vy)`` in px and px/s; ``covariance`` is its 4x4 covariance in the
same units (px^2, px^2/s, px^2/s^2).

JSON form: :meth:`Track.to_json` gives a plain dict with ``"schema": TRACK_SCHEMA`` and
``"version": TRACK_SCHEMA_VERSION``; :meth:`Track.from_json` rejects another schema name or a
newer version, so an old ground station never misreads a newer payload.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum
from typing import Any

TRACK_SCHEMA = "uas_payload.Track"
TRACK_SCHEMA_VERSION = 1

Vec4 = tuple[float, float, float, float]
Mat4 = tuple[Vec4, Vec4, Vec4, Vec4]


class TrackStatus(str, Enum):
    """Lifecycle: tentative -> confirmed (M of N hits) <-> coasting (no support) -> deleted."""

    TENTATIVE = "tentative"  # seen, not yet confirmed: never reported as an intruder
    CONFIRMED = "confirmed"  # supported by recent detections (and the tracking checker)
    COASTING = "coasting"  # confirmed before, now predicted without support
    DELETED = "deleted"  # final report of a track that ended (timeout, left the image)


@dataclass(frozen=True, slots=True)
class GeoFix:
    """Where a track is on the ground.

    :param lat_deg: WGS84 latitude (deg).
    :param lon_deg: WGS84 longitude (deg).
    :param alt_m: altitude (m) of the target's ground point, in the same datum as the
        telemetry's ``alt_m`` (height above the local ground plane for the simulator).
    :param horizontal_accuracy_m: radius (m) of the circle around ``(lat, lon)`` that holds
        the true position with 95 % probability (from the propagated 2D covariance).
    :param velocity_east_mps: ground velocity, east component (m/s); NaN when unknown (no
        pose one velocity baseline earlier, or that earlier ray missed the ground).
    :param velocity_north_mps: ground velocity, north component (m/s); NaN when unknown.
    :param east_m: local ENU east (m) of the fix, relative to the recording origin.
    :param north_m: local ENU north (m) of the fix.
    """

    lat_deg: float
    lon_deg: float
    alt_m: float
    horizontal_accuracy_m: float
    # NaN, not 0: a zero told the operator (ADSB_VEHICLE, CAMERA_TRACKING_GEO_STATUS, the
    # log) that an intruder of unknown speed stood still
    velocity_east_mps: float = math.nan
    velocity_north_mps: float = math.nan
    east_m: float = math.nan
    north_m: float = math.nan

    def to_json(self) -> dict[str, Any]:
        return {
            "lat_deg": self.lat_deg,
            "lon_deg": self.lon_deg,
            "alt_m": self.alt_m,
            "horizontal_accuracy_m": _or_null(self.horizontal_accuracy_m),
            "velocity_east_mps": _or_null(self.velocity_east_mps),
            "velocity_north_mps": _or_null(self.velocity_north_mps),
            "east_m": _or_null(self.east_m),
            "north_m": _or_null(self.north_m),
        }

    @staticmethod
    def from_json(d: dict[str, Any]) -> GeoFix:
        return GeoFix(
            lat_deg=float(d["lat_deg"]),
            lon_deg=float(d["lon_deg"]),
            alt_m=float(d["alt_m"]),
            # null: NaN sent (an accuracy not known; a velocity not known): float(None) made
            # the whole track unreadable to the ground map, the export and the evaluation
            horizontal_accuracy_m=_or_nan(d["horizontal_accuracy_m"]),
            velocity_east_mps=_or_nan(d.get("velocity_east_mps")),
            velocity_north_mps=_or_nan(d.get("velocity_north_mps")),
            east_m=_or_nan(d.get("east_m")),
            north_m=_or_nan(d.get("north_m")),
        )


def _or_null(v: float) -> float | None:
    """None (JSON null: unknown) for NaN or infinity, which JSON cannot hold."""
    return v if math.isfinite(v) else None


def _or_nan(v: Any) -> float:
    """The inverse of :func:`_or_null`; an absent field is unknown too."""
    return math.nan if v is None else float(v)


@dataclass(frozen=True, slots=True)
class Track:
    """One tracked object at one instant.

    :param track_id: stable id, unique within one tracker instance (ids start at 1, never
        reused within a run).
    :param t_us: stream time (µs) the state refers to.
    :param state: ``(x, y, vx, vy)`` in px and px/s (centre of the box).
    :param covariance: 4x4 covariance of ``state`` (row-major tuple of tuples).
    :param box_px: ``(x0, y0, x1, y1)`` px, the box centred on the state with the tracker's
        size estimate (``x1``/``y1`` exclusive); for the parts of one object tracked in
        lockstep (``payload.tracking.lockstep``), the union of the parts' boxes, and the
        state's position is its centre.
    :param status: lifecycle state.
    :param hits: detections associated since the track was born.
    :param age_us: stream time (µs) since the track was born.
    :param misses: consecutive updates without an associated detection.
    :param score: score of the last associated detection, in [0, 1].
    :param geo: ground position and velocity, when geolocation ran.
    :param extent_px: the box with the size of the detections' member bounds (which also
        hold a cluster's trail and a walker's shadow), centred as ``box_px``: the region
        where the track's events fall, for track-mode regions and the tracking checker;
        None when unknown (a track read back from a log): ``region_px`` is then ``box_px``.
        ``box_px`` is the object's compact box (``tracking.box_sigma``).
    """

    track_id: int
    t_us: int
    state: Vec4
    covariance: Mat4
    box_px: Vec4
    status: TrackStatus
    hits: int
    age_us: int
    misses: int = 0
    score: float = 0.0
    geo: GeoFix | None = None
    extent_px: Vec4 | None = None

    @property
    def region_px(self) -> Vec4:
        """``extent_px`` when known, else ``box_px``: where the track's events fall."""
        return self.extent_px if self.extent_px is not None else self.box_px

    def __post_init__(self) -> None:
        if len(self.state) != 4 or len(self.covariance) != 4 or any(
            len(r) != 4 for r in self.covariance
        ):
            raise ValueError("track state needs 4 values and covariance 4x4")
        if not all(math.isfinite(v) for v in (*self.state, *self.box_px)):
            raise ValueError(f"track {self.track_id}: state/box not finite")
        x0, y0, x1, y1 = self.box_px
        if x1 < x0 or y1 < y0:
            raise ValueError(f"track box_px {self.box_px} has x1 < x0 or y1 < y0")
        if self.extent_px is not None:
            e = self.extent_px
            if len(e) != 4 or not all(math.isfinite(v) for v in e) or e[2] < e[0] or e[3] < e[1]:
                raise ValueError(f"track {self.track_id}: extent_px {e} must be four finite "
                                 "values with x1 >= x0 and y1 >= y0 (or None)")
        if self.hits < 0 or self.misses < 0 or self.age_us < 0:
            raise ValueError("track hits, misses and age_us must be >= 0")

    @property
    def position_px(self) -> tuple[float, float]:
        return self.state[0], self.state[1]

    @property
    def velocity_px_s(self) -> tuple[float, float]:
        return self.state[2], self.state[3]

    @property
    def is_reported(self) -> bool:
        """True for tracks an operator should see (confirmed or coasting)."""
        return self.status in (TrackStatus.CONFIRMED, TrackStatus.COASTING)

    def to_json(self) -> dict[str, Any]:
        """Plain JSON-able dict with schema name and version; inverse of :meth:`from_json`."""
        return {
            "schema": TRACK_SCHEMA,
            "version": TRACK_SCHEMA_VERSION,
            "track_id": self.track_id,
            "t_us": self.t_us,
            "state": list(self.state),
            "covariance": [list(r) for r in self.covariance],
            "box_px": list(self.box_px),
            "status": self.status.value,
            "hits": self.hits,
            "age_us": self.age_us,
            "misses": self.misses,
            "score": self.score,
            "geo": None if self.geo is None else self.geo.to_json(),
        }

    @staticmethod
    def from_json(d: dict[str, Any]) -> Track:
        """Build from :meth:`to_json` output; ``ValueError`` on a foreign schema or newer version."""
        schema = d.get("schema", TRACK_SCHEMA)
        version = int(d.get("version", TRACK_SCHEMA_VERSION))
        if schema != TRACK_SCHEMA:
            raise ValueError(f"not a track: schema {schema!r}, expected {TRACK_SCHEMA!r}")
        if version > TRACK_SCHEMA_VERSION:
            raise ValueError(f"track schema version {version} is newer than "
                             f"{TRACK_SCHEMA_VERSION}, which this reader understands")
        state = tuple(float(v) for v in d["state"])
        cov = tuple(tuple(float(v) for v in row) for row in d["covariance"])
        box = tuple(float(v) for v in d["box_px"])
        if len(box) != 4:
            raise ValueError(f"track box_px needs 4 values, got {d['box_px']}")
        geo = d.get("geo")
        return Track(
            track_id=int(d["track_id"]),
            t_us=int(d["t_us"]),
            state=state,  # type: ignore[arg-type]
            covariance=cov,  # type: ignore[arg-type]
            box_px=box,  # type: ignore[arg-type]
            status=TrackStatus(d["status"]),
            hits=int(d["hits"]),
            age_us=int(d["age_us"]),
            misses=int(d.get("misses", 0)),
            score=float(d.get("score", 0.0)),
            geo=None if geo is None else GeoFix.from_json(geo),
        )
