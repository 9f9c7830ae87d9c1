"""Events, truth, telemetry, config and stats -> MCAP -> LogReader: identical."""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader

from payload.config.schema import Compression, RecorderConfig
from payload.events import EventBatch, make_events
from payload.recording import LogReader, McapRecorder, RecorderState
from payload.recording import channels as ch
from tests.recording._helpers import INFO, SENSOR, make_batches, same_batch, telemetry_at, truth_at


def _write(path: Path, batches: list[EventBatch], cfg: RecorderConfig | None = None) -> McapRecorder:
    with McapRecorder(path, cfg or RecorderConfig(), SENSOR, INFO, "[run]\nvehicle = 'x'\n",
                      '{"run": {"vehicle": "x"}}') as rec:
        for b in batches:
            rec.write_batch(b)
    return rec


@pytest.mark.parametrize("comp", list(Compression))
def test_batches_truth_telemetry_round_trip(tmp_path: Path, comp: Compression) -> None:
    batches = make_batches(30, 5000, seed=3)
    rec = _write(tmp_path / "a.mcap", batches, RecorderConfig(compression=comp,
                                                                chunk_size_bytes=64 * 1024))
    assert rec.state is RecorderState.CLOSED and rec.error is None
    assert rec.stats.events_out == sum(len(b) for b in batches)
    r = LogReader(tmp_path / "a.mcap")
    out = list(r.iter_batches())
    assert len(out) == len(batches)
    assert all(same_batch(a, b) for a, b in zip(batches, out, strict=True))
    assert r.info == INFO and r.sensor == SENSOR
    assert r.config_toml == "[run]\nvehicle = 'x'\n"
    assert json.loads(r.config_json) == {"run": {"vehicle": "x"}}
    s = r.summary()
    assert s.complete and s.damage is None
    assert s.events == sum(len(b) for b in batches)
    assert s.events_on == sum(int(b.events["p"].sum()) for b in batches)
    assert s.messages[ch.TRUTH_TOPIC] == 30 and s.messages[ch.TELEMETRY_TOPIC] == 30


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(sizes=st.lists(st.integers(0, 2000), max_size=8), t0=st.integers(-(2**50), 2**60),
       seed=st.integers(0, 1000))
def test_random_batches_round_trip(tmp_path: Path, sizes: list[int], t0: int, seed: int) -> None:
    rng = np.random.default_rng(seed)
    batches = []
    a = t0
    for n in sizes:
        span = int(rng.integers(1, 10**7))
        t = np.sort(rng.integers(a, a + span, n))
        ev = make_events(t, rng.integers(0, 346, n), rng.integers(0, 260, n), rng.integers(0, 2, n))
        batches.append(EventBatch(ev, SENSOR, a, a + span))
        a += span
    path = tmp_path / f"h{seed}_{len(sizes)}.mcap"
    _write(path, batches)
    out = list(LogReader(path).iter_batches())
    assert len(out) == len(batches)
    assert all(same_batch(x, y) for x, y in zip(batches, out, strict=True))


def test_log_time_is_stream_time_and_other_tools_read_it(tmp_path: Path) -> None:
    batches = make_batches(5, 100)
    _write(tmp_path / "a.mcap", batches)
    with open(tmp_path / "a.mcap", "rb") as fh:  # the stock mcap reader agrees
        msgs = [(c.topic, m.log_time) for _, c, m in make_reader(fh).iter_messages(log_time_order=False)]
    ev_times = [t for topic, t in msgs if topic == ch.EVENTS_TOPIC]
    assert ev_times == [b.t_begin_us * 1000 for b in batches]
    assert [t for topic, t in msgs if topic == ch.TRUTH_TOPIC] == [(b.t_begin_us + 5) * 1000
                                                                    for b in batches]


def test_json_and_stats_channels(tmp_path: Path) -> None:
    with McapRecorder(tmp_path / "j.mcap", RecorderConfig(), SENSOR, INFO) as rec:
        rec.write_batch(make_batches(1, 10)[0])
        rec.write_json("/detections", "uas_payload.Detection", 1234, {"boxes": [[1, 2, 3, 4]]})
        snaps = [{"stage": "apm", "events_in": 5, "dropped": {"x": 1}}]
        rec.write_stats(snaps, 1700000000.5)
        rec.write_stats(snaps, 1700000001.5, t_us=99)
    r = LogReader(tmp_path / "j.mcap")
    assert list(r.iter_json("/detections")) == [(1234, {"boxes": [[1, 2, 3, 4]]})]
    stats = list(r.iter_stats())
    assert stats[0] == {"t_us": 10_000, "wall_time_s": 1700000000.5, "stages": snaps}
    assert stats[1]["t_us"] == 99


def test_deferred_json_is_encoded_by_the_recorder_thread_and_bad_objects_are_counted(
        tmp_path: Path) -> None:
    # GIVEN records handed over as objects and as builders, one not serialisable, one raising
    built_on: list[str] = []

    def build() -> dict[str, object]:
        import threading
        built_on.append(threading.current_thread().name)
        return {"t_us": 7, "tracks": [{"id": 3}]}

    def broken() -> dict[str, object]:
        raise KeyError("no such track")

    with McapRecorder(tmp_path / "d.mcap", RecorderConfig(), SENSOR, INFO) as rec:
        rec.write_json_deferred("/detections", "uas_payload.Detection", 5, {"detections": []})
        rec.write_json_deferred("/tracks", "uas_payload.TrackList", 7, build)
        rec.write_json_deferred("/tracks", "uas_payload.TrackList", 8, {"bad": {1, 2}})
        rec.write_json_deferred("/tracks", "uas_payload.TrackList", 9, broken)
        rec.write_json_deferred("/tracks", "uas_payload.TrackList", 10, {"t_us": 10})
    # THEN the good ones are in the log in order, built on the recorder's thread, and the
    # bad ones are counted, not raised, and do not stop the log
    r = LogReader(tmp_path / "d.mcap")
    assert list(r.iter_json("/detections")) == [(5, {"detections": []})]
    assert list(r.iter_json("/tracks")) == [(7, {"t_us": 7, "tracks": [{"id": 3}]}),
                                            (10, {"t_us": 10})]
    assert built_on == ["mcap-recorder"]
    assert rec.stats.dropped["invalid_tracks"] == 2
    assert rec.last_invalid is not None and "KeyError" in rec.last_invalid
    assert rec.state is RecorderState.CLOSED


def test_side_records_without_events(tmp_path: Path) -> None:
    b = make_batches(2, 50)
    with McapRecorder(tmp_path / "n.mcap", RecorderConfig(record_events=False), SENSOR, INFO) as rec:
        for x in b:
            rec.write_batch(x)
    assert rec.stats.dropped["not_recorded_events"] == len(b[0]) + len(b[1])
    out = list(LogReader(tmp_path / "n.mcap").iter_batches())
    assert len(out) == 1 and len(out[0]) == 0
    assert out[0].truth == (truth_at(5, 0), truth_at(10_005, 1))
    assert out[0].telemetry == (telemetry_at(7), telemetry_at(10_007))


def test_close_is_idempotent_and_late_writes_are_counted(tmp_path: Path) -> None:
    rec = McapRecorder(tmp_path / "c.mcap", RecorderConfig(), SENSOR, INFO)
    rec.close()
    rec.close()
    ev = make_events([1, 2], [0, 0], [0, 0], [1, 1])
    rec.write_batch(EventBatch(ev, SENSOR, 0, 3))
    rec.write_stats([], time.time())
    assert rec.stats.dropped["recorder_closed_events"] == 2
    assert rec.stats.dropped["recorder_closed_stats"] == 1
    assert LogReader(tmp_path / "c.mcap").summary().complete
