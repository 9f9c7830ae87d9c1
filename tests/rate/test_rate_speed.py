"""Rate control under a faster-than-real-time replay (``pacing = factor``)."""

from __future__ import annotations

import pytest

from payload.config.schema import RateConfig
from payload.events import Sensor
from payload.rate import RateController
from tests.conftest import batches_of, random_events

SENSOR = Sensor(64, 48)


def test_replay_speed_divides_the_time_the_pipeline_has() -> None:
    # GIVEN a pipeline at 1x real-time load, replayed 3x faster than real time
    cfg = RateConfig(target_load=0.8, max_discard=0.95)
    ctl = RateController(cfg, SENSOR, realtime=True, speed=3.0)
    for b in batches_of(random_events(400_000, span_us=1_000_000), SENSOR, 10_000):
        out = ctl.process(b)
        # 2.5 µs/event at 400 k ev/s = 1 CPU second per stream second
        ctl.feedback(len(out), busy_ns=int(2_500 * len(out)), span_us=b.span_us, n_in=len(b))
    # THEN it keeps what fits in a third of the wall time: 0.8 / 3
    assert ctl.discard == pytest.approx(1 - 0.8 / 3.0, abs=0.02)


def test_speed_must_be_positive() -> None:
    with pytest.raises(ValueError, match="speed"):
        RateController(RateConfig(), SENSOR, realtime=True, speed=0.0)
