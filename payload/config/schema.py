"""THE configuration schema: one frozen dataclass per section, validated on construction.

Every threshold lives here with the reason for its default (``doc=``). ``configs/*.toml``
files give only the values that differ from these defaults; the resolved tree is written into
every MCAP log. Later stages add their section here and to :class:`PayloadConfig`.
"""

from __future__ import annotations

from dataclasses import dataclass

from payload.config._detection import (
    ApmConfig,
    ClusterConfig,
    CornerConfig,
    CornerMethod,
    CornerTrackConfig,
    DetectionGateConfig,
    NoiseFilterConfig,
    PackagingConfig,
    PackagingMode,
    RateConfig,
    StationaryFrame,
)
from payload.config._evaluation import (
    EvaluationConfig,
    ScoringConfig,
)
from payload.config._guidance import KeepInViewConfig, KeepInViewMethod
from payload.config._loader import section
from payload.config._outputs import (
    AlertConfig,
    Compression,
    FrameConfig,
    FrameFormat,
    MavlinkConfig,
    RecorderConfig,
    ZenohConfig,
    ZenohMode,
)
from payload.config._sources import (
    CameraConfig,
    HangupAction,
    NoiseFilterKind,
    Pacing,
    RunConfig,
    SimConfig,
    SliceMode,
    SourceConfig,
    SourceKind,
)
from payload.config._tracking import (
    CameraModelConfig,
    GeolocationConfig,
    ModeConfig,
    TrackCheckConfig,
    TrackingConfig,
)

__all__ = [
    "AlertConfig",
    "ApmConfig",
    "CameraConfig",
    "CameraModelConfig",
    "ClusterConfig",
    "Compression",
    "CornerConfig",
    "CornerMethod",
    "CornerTrackConfig",
    "DetectionGateConfig",
    "EvaluationConfig",
    "FrameConfig",
    "FrameFormat",
    "GeolocationConfig",
    "HangupAction",
    "KeepInViewConfig",
    "KeepInViewMethod",
    "MavlinkConfig",
    "ModeConfig",
    "NoiseFilterConfig",
    "NoiseFilterKind",
    "Pacing",
    "PackagingConfig",
    "PackagingMode",
    "PayloadConfig",
    "RateConfig",
    "RecorderConfig",
    "RunConfig",
    "ScoringConfig",
    "SimConfig",
    "SliceMode",
    "SourceConfig",
    "SourceKind",
    "StationaryFrame",
    "TrackCheckConfig",
    "TrackingConfig",
    "ZenohConfig",
    "ZenohMode",
]


@dataclass(frozen=True)
class PayloadConfig:
    """Root of the configuration tree."""

    run: RunConfig = section(RunConfig)
    source: SourceConfig = section(SourceConfig)
    sim: SimConfig = section(SimConfig)
    rate: RateConfig = section(RateConfig)
    packaging: PackagingConfig = section(PackagingConfig)
    recorder: RecorderConfig = section(RecorderConfig)
    noise_filter: NoiseFilterConfig = section(NoiseFilterConfig)
    apm: ApmConfig = section(ApmConfig)
    corners: CornerConfig = section(CornerConfig)
    corner_tracks: CornerTrackConfig = section(CornerTrackConfig)
    clustering: ClusterConfig = section(ClusterConfig)
    detection: DetectionGateConfig = section(DetectionGateConfig)
    scoring: ScoringConfig = section(ScoringConfig)
    evaluation: EvaluationConfig = section(EvaluationConfig)
    camera: CameraConfig = section(CameraConfig)
    tracking: TrackingConfig = section(TrackingConfig)
    track_check: TrackCheckConfig = section(TrackCheckConfig)
    modes: ModeConfig = section(ModeConfig)
    geolocation: GeolocationConfig = section(GeolocationConfig)
    camera_model: CameraModelConfig = section(CameraModelConfig)
    zenoh: ZenohConfig = section(ZenohConfig)
    frames: FrameConfig = section(FrameConfig)
    alerts: AlertConfig = section(AlertConfig)
    mavlink: MavlinkConfig = section(MavlinkConfig)
    keep_in_view: KeepInViewConfig = section(KeepInViewConfig)
