"""The run loop's hand-over of MAVLink link telemetry to the pipeline (``Delivery``)."""

from __future__ import annotations

from types import SimpleNamespace
from typing import Any

from payload.records import TelemetrySample
from payload.runner import Delivery


def _sample(t_us: int) -> TelemetrySample:
    return TelemetrySample(t_us=t_us, lat_deg=47.0, lon_deg=8.0, alt_m=30.0,
                           enu_m=(0.0, 0.0, 30.0), velocity_enu_mps=(0.0, 0.0, 0.0),
                           roll_rad=0.0, pitch_rad=0.0, yaw_rad=0.0)


class _RacingCamera:
    """A MAVLink camera whose thread adds a sample between ``latest_telemetry()`` and
    ``telemetry_history()`` (the two calls are not atomic)."""

    stream_anchored = True

    def __init__(self) -> None:
        self.history = [_sample(100_000)]

    def latest_telemetry(self) -> TelemetrySample:
        latest = self.history[-1]
        self.history.append(_sample(latest.t_us + 100_000))  # arrives meanwhile
        return latest

    def telemetry_history(self) -> list[TelemetrySample]:
        return list(self.history)


def test_a_link_sample_arriving_mid_read_is_taken_once() -> None:
    fed: list[TelemetrySample] = []
    logged: list[TelemetrySample] = []
    cam = _RacingCamera()
    pipeline: Any = SimpleNamespace(tracking=SimpleNamespace(feed_telemetry=fed.extend))
    sinks: Any = SimpleNamespace(mavlink=cam, on_link_telemetry=logged.extend)
    summary: Any = SimpleNamespace(mavlink_telemetry_samples=0)
    delivery = Delivery(pipeline, sinks, None, SimpleNamespace(), 1.0, summary)
    batch: Any = SimpleNamespace(t_begin_us=0, telemetry=())
    for _ in range(3):  # three slices
        delivery.before_feed(batch)
    # THEN every sample went to tracking, the log and the summary once (before: the sample
    # that arrived between the two reads was taken again on the next slice)
    times = [s.t_us for s in fed]
    assert times == sorted(set(times)), times
    assert [s.t_us for s in logged] == times
    assert summary.mavlink_telemetry_samples == len(times)
