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

from payload.config.schema import RecorderConfig
from payload.events import EventBatch
from payload.recording import LogReader, McapRecorder, RecorderState
from payload.recording import channels as ch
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
