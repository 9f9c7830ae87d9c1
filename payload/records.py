"""Side records that travel with the event stream: ground truth, telemetry, recording info.

All times are stream-time µs (the event timebase). Boxes are ``(x0, y0, x1, y1)`` in pixels,
``x1``/``y1`` exclusive. World coordinates are metres in a local East-North-Up frame whose
origin is ``RecordingInfo.origin_lat_deg/lon_deg`` at ground level.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from enum import Enum
from typing import Any


class Lighting(str, Enum):
    """Lighting condition of a recording (the paper's three experiment sets)."""

    DAY = "day"
    NIGHT = "night"
    DYNAMIC = "dynamic"
    UNKNOWN = "unknown"


class MotionLevel(str, Enum):
    """How much the camera itself moves (drives background events)."""

    HOVER = "hover"
    PATROL = "patrol"
    AGGRESSIVE = "aggressive"
    STATIC = "static"
    UNKNOWN = "unknown"


class TargetKind(str, Enum):
    PERSON = "person"
    VEHICLE = "vehicle"
    DISTRACTOR = "distractor"


def _float(v: Any) -> float:
    """A JSON number, or NaN for ``null``: the finite-JSON writers (logs, sidecars) write an
    unknown value (a target without a ground position) as null, JSON having no NaN."""
    return math.nan if v is None else float(v)


def _floats(vs: Any) -> tuple[float, ...]:
    return tuple(_float(v) for v in vs)


@dataclass(frozen=True, slots=True)
class TargetTruth:
    """One target at one instant.

    ``visible`` is true when the target's box overlaps the image by at least the simulator's
    visibility fraction; an invisible target's box is still given (clipped) for diagnostics.
    Distractors (``kind == DISTRACTOR``) move but are not intruders: scoring ignores them.
    """

    target_id: int
    kind: TargetKind
    box_px: tuple[float, float, float, float]
    world_m: tuple[float, float, float]
    velocity_mps: tuple[float, float]
    visible: bool

    @property
    def box_known(self) -> bool:
        """False when the box is unknown (NaN: an annotation without one, null in a log)."""
        return all(math.isfinite(v) for v in self.box_px)


@dataclass(frozen=True, slots=True)
class TruthSample:
    t_us: int
    targets: tuple[TargetTruth, ...]

    def to_json(self) -> dict[str, Any]:
        return {
            "t_us": self.t_us,
            "targets": [
                {**asdict(t), "kind": t.kind.value} for t in self.targets
            ],
        }

    @staticmethod
    def from_json(d: dict[str, Any]) -> TruthSample:
        return TruthSample(
            int(d["t_us"]),
            tuple(
                TargetTruth(
                    int(t["target_id"]),
                    TargetKind(t["kind"]),
                    _floats(t["box_px"]),  # type: ignore[arg-type]
                    _floats(t["world_m"]),  # type: ignore[arg-type]
                    _floats(t["velocity_mps"]),  # type: ignore[arg-type]
                    bool(t["visible"]),
                )
                for t in d["targets"]
            ),
        )


@dataclass(frozen=True, slots=True)
class TelemetrySample:
    """Vehicle state as an autopilot reports it (GLOBAL_POSITION_INT + ATTITUDE).

    Angles in radians (roll, pitch, yaw; yaw from North, clockwise positive, NED
    convention as in MAVLink); position both as local ENU metres and as WGS84.
    """

    t_us: int
    lat_deg: float
    lon_deg: float
    alt_m: float
    enu_m: tuple[float, float, float]
    velocity_enu_mps: tuple[float, float, float]
    roll_rad: float
    pitch_rad: float
    yaw_rad: float

    def to_json(self) -> dict[str, Any]:
        return asdict(self)

    @staticmethod
    def from_json(d: dict[str, Any]) -> TelemetrySample:
        return TelemetrySample(
            int(d["t_us"]), _float(d["lat_deg"]), _float(d["lon_deg"]), _float(d["alt_m"]),
            _floats(d["enu_m"]), _floats(d["velocity_enu_mps"]),  # type: ignore[arg-type]
            _float(d["roll_rad"]), _float(d["pitch_rad"]), _float(d["yaw_rad"]),
        )


@dataclass(frozen=True, slots=True)
class CameraModel:
    """Pinhole camera with OpenCV distortion and its mounting on the vehicle.

    ``mount_rpy_rad`` rotates the camera from the body frame; the default points the
    optical axis straight down (nadir), image x to the body's right.
    """

    width_px: int
    height_px: int
    fx_px: float
    fy_px: float
    cx_px: float
    cy_px: float
    dist_coeffs: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0, 0.0)
    mount_rpy_rad: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def to_json(self) -> dict[str, Any]:
        return asdict(self)

    @staticmethod
    def from_json(d: dict[str, Any]) -> CameraModel:
        return CameraModel(
            int(d["width_px"]), int(d["height_px"]), float(d["fx_px"]), float(d["fy_px"]),
            float(d["cx_px"]), float(d["cy_px"]), tuple(d["dist_coeffs"]),
            tuple(d["mount_rpy_rad"]),  # type: ignore[arg-type]
        )


@dataclass(frozen=True, slots=True)
class RecordingInfo:
    """What is known about a recording as a whole."""

    source_kind: str
    sensor_name: str
    width_px: int
    height_px: int
    lighting: Lighting = Lighting.UNKNOWN
    motion: MotionLevel = MotionLevel.UNKNOWN
    has_truth: bool = False
    camera: CameraModel | None = None
    origin_lat_deg: float | None = None
    origin_lon_deg: float | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        d = asdict(self)
        d["lighting"] = self.lighting.value
        d["motion"] = self.motion.value
        return d

    @staticmethod
    def from_json(d: dict[str, Any]) -> RecordingInfo:
        cam = d.get("camera")
        return RecordingInfo(
            source_kind=str(d["source_kind"]),
            sensor_name=str(d["sensor_name"]),
            width_px=int(d["width_px"]),
            height_px=int(d["height_px"]),
            lighting=Lighting(d.get("lighting", "unknown")),
            motion=MotionLevel(d.get("motion", "unknown")),
            has_truth=bool(d.get("has_truth", False)),
            camera=CameraModel.from_json(cam) if cam else None,
            origin_lat_deg=d.get("origin_lat_deg"),
            origin_lon_deg=d.get("origin_lon_deg"),
            extra=dict(d.get("extra", {})),
        )
