"""A record the writer thread cannot encode (a value JSON refuses) is dropped and counted; the
log goes on. Before, any such value stopped the log for the rest of the flight, as a disk
error does."""

from __future__ import annotations

import dataclasses
import logging
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import NonSeekingReader, SeekingReader

from payload.config import PayloadConfig
from payload.config.schema import RecorderConfig
from payload.events import EventBatch
from payload.recording import LogReader, McapRecorder, RecorderState
from payload.recording import channels as ch
from payload.sinks import HEALTH_TOPIC, Sinks
from tests.recording._helpers import INFO, SENSOR, make_batches, same_batch

BAD = 6  # the batch holding the bad record, between good ones


def _spoil(b: EventBatch, what: str) -> EventBatch:
    """The batch with one record JSON cannot encode: a numpy int64 in its telemetry (as a
    MAVLink field handed on unconverted) or a set in its truth."""
    if what == "telemetry":
        return dataclasses.replace(b, telemetry=(
            dataclasses.replace(b.telemetry[0], alt_m=np.int64(20)),))
    (s,) = b.truth
    bad = dataclasses.replace(s.targets[0], world_m={1.0, 2.0, 3.0})
    return dataclasses.replace(b, truth=(dataclasses.replace(s, targets=(bad,)),))


def _without(b: EventBatch, what: str) -> EventBatch:
    return dataclasses.replace(b, **{what: ()})


@pytest.mark.parametrize("what", ["telemetry", "truth"])
def test_a_record_that_cannot_be_encoded_is_dropped_and_the_log_goes_on(
        tmp_path: Path, what: str, caplog: pytest.LogCaptureFixture) -> None:
    # GIVEN a flight whose 7th package carries one record JSON refuses
    good = make_batches(12, 3000, seed=3)
    handed = [_spoil(b, what) if i == BAD else b for i, b in enumerate(good)]
    path = tmp_path / "bad.mcap"
    cfg = RecorderConfig(chunk_size_bytes=64 * 1024)  # the bad record inside a chunk
    with (caplog.at_level(logging.WARNING, "payload.recording"),
          McapRecorder(path, cfg, SENSOR, INFO, block_when_full=True) as rec):
        for i, b in enumerate(handed):
            rec.write_batch(b)
            rec.write_json("/alerts", "uas_payload.Alert", b.t_begin_us, {"i": i})
    # THEN only that record is missing, counted once, with one warning naming the channel
    # and the error (before: the log stopped there as after a disk error, state "failed")
    assert rec.state is RecorderState.CLOSED and rec.error is None
    assert rec.stats.dropped == Counter({f"encode_error_{what}": 1})
    topic = f"/{what}"
    warned = [r.getMessage() for r in caplog.records if r.name == "payload.recording"]
    assert len(warned) == 1 and topic in warned[0] and "TypeError" in warned[0]
    assert rec.last_invalid is not None and rec.last_invalid.startswith(f"{topic}: TypeError")
    # and the file, read strictly, holds every good record before and after it
    expected = [_without(b, what) if i == BAD else b for i, b in enumerate(good)]
    r = LogReader(path)
    out = list(r.iter_batches())
    assert len(out) == len(good) and all(map(same_batch, expected, out))
    s = r.summary()
    assert s.complete and r.damage is None
    assert s.messages[topic] == len(good) - 1 and s.messages["/alerts"] == len(good)
    assert rec.stats.events_out == s.events == sum(len(b) for b in good)
    # and mcap's own readers agree, every CRC checked
    with open(path, "rb") as fh:
        linear = Counter(c.topic for _, c, _ in
                         NonSeekingReader(fh, validate_crcs=True).iter_messages())
    with open(path, "rb") as fh:
        reader = SeekingReader(fh, validate_crcs=True)
        indexed = Counter(c.topic for _, c, _ in reader.iter_messages())
        stats = reader.get_summary().statistics  # type: ignore[union-attr]
    assert linear == indexed == Counter(s.messages)
    assert stats is not None and stats.message_count == sum(s.messages.values())


def test_later_bad_records_on_a_channel_are_counted_without_more_warnings(
        tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    good = make_batches(8, 1000, seed=4)
    handed = [_spoil(b, "telemetry") if i % 2 else b for i, b in enumerate(good)]
    with (caplog.at_level(logging.WARNING, "payload.recording"),
          McapRecorder(tmp_path / "bad.mcap", RecorderConfig(), SENSOR, INFO,
                       block_when_full=True) as rec):
        for b in handed:
            rec.write_batch(b)
    assert rec.stats.dropped["encode_error_telemetry"] == 4
    assert sum(r.name == "payload.recording" for r in caplog.records) == 1
    assert LogReader(tmp_path / "bad.mcap").summary().messages[ch.TELEMETRY_TOPIC] == 4


def test_a_record_the_loop_cannot_encode_is_dropped_and_counted_never_raised(
        tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    # GIVEN JSON records the processing loop encodes itself (write_json, write_stats), a bad
    # one (a numpy int64, a set) between good ones, and a location that is no number
    path = tmp_path / "loop.mcap"
    with (caplog.at_level(logging.WARNING, "payload.recording"),
          McapRecorder(path, RecorderConfig(), SENSOR, INFO, block_when_full=True) as rec):
        for i, value in enumerate([1, np.int64(2), 3, np.int64(4), 5]):
            # WHEN they are handed in (before: TypeError raised into the loop)
            rec.write_json("/alerts", "uas_payload.Alert", 1000 * i, {"i": value})
        rec.write_stats([{"stage": "a", "gauges": {"n": 1}}], 1.0, t_us=1000)
        rec.write_stats([{"stage": "b", "gauges": {"n": {1, 2}}}], 2.0, t_us=2000)
        rec.write_stats([{"stage": "c", "gauges": {"n": 3}}], 3.0, t_us=3000)
        rec.write_location(ch.VEHICLE_LOCATION_TOPIC, 1000, 37.41, -6.0, 20.0)
        rec.write_location(ch.VEHICLE_LOCATION_TOPIC, 2000, None, -6.0, 20.0)  # type: ignore[arg-type]
    # THEN each bad record is dropped and counted on its channel, with one warning per
    # channel naming it and the error, and the log holds every good one
    assert rec.state is RecorderState.CLOSED and rec.error is None
    assert rec.stats.dropped == Counter({"encode_error_alerts": 2, "encode_error_stats": 1,
                                         "invalid_vehicle_location": 1})
    warned = [r.getMessage() for r in caplog.records if r.name == "payload.recording"]
    assert len(warned) == 2 and "/alerts" in warned[0] and "TypeError" in warned[0]
    assert "/stats" in warned[1]
    r = LogReader(path)
    assert [obj["i"] for _, obj in r.iter_json("/alerts")] == [1, 3, 5]
    assert [s["stages"][0]["stage"] for s in r.iter_stats()] == ["a", "c"]
    assert [t for t, _ in r.iter_json(ch.VEHICLE_LOCATION_TOPIC)] == [1000]
    assert r.summary().complete and r.damage is None


def test_a_stage_gauge_json_refuses_does_not_disable_the_log(tmp_path: Path) -> None:
    # GIVEN the sinks of a run with a real recorder, zenoh, MAVLink and frames off
    cfg = PayloadConfig()
    cfg = dataclasses.replace(cfg, zenoh=dataclasses.replace(cfg.zenoh, enabled=False),
                              mavlink=dataclasses.replace(cfg.mavlink, enabled=False),
                              frames=dataclasses.replace(cfg.frames, enabled=False))
    path = tmp_path / "run.mcap"
    with McapRecorder(path, RecorderConfig(), SENSOR, INFO, block_when_full=True) as rec:
        sinks = Sinks(cfg, SENSOR, INFO, rec, "{}")
        # WHEN one health report carries a stage gauge that is a numpy int64
        for t_us, n in ((1000, 1), (2000, np.int64(2)), (3000, 3)):
            sinks.on_health(t_us, 1e5, 0.0, [{"stage": "s", "gauges": {"n": n}}])
        sinks.close()
    # THEN that report alone is missing (before: the TypeError disabled the recorder sink,
    # and nothing the sinks handed on was logged for the rest of the flight)
    assert sinks.summary().get("failed") is None
    assert rec.stats.dropped == Counter({"encode_error_health": 1})
    assert [t for t, _ in LogReader(path).iter_json(HEALTH_TOPIC)] == [1000, 3000]
