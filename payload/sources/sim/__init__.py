"""Ground-truth event-camera flight simulator (the embedded default input).

``SimSource(cfg.sim)`` yields gap-free :class:`~payload.events.EventBatch` es with ground truth,
telemetry and the camera's IMU samples; ``iter_labelled()`` adds a label per event (-1 noise,
0 static background, k > 0 target id, -(1000 + j) distractor j). Modules: ``trajectory``
(vehicle pose), ``camera`` (pinhole, ray maps, ENU <-> WGS84), ``texture`` (ground albedo),
``scene`` (targets, distractors, lights), ``_kernels`` (render + DVS pixel model + noise),
``imu`` (the camera's gyro and accelerometer), ``source``.
"""

from payload.sources.sim.source import LABEL_BACKGROUND, LABEL_NOISE, SimSource

__all__ = ["LABEL_BACKGROUND", "LABEL_NOISE", "SimSource"]
