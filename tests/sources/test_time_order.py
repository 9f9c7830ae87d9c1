"""Stream-time order of file events: jitter sorted, timestamp resets and implausible gaps
reported as damage at their event (payload/sources/_time_order.py)."""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from payload.errors import CorruptFileError
from payload.events import make_events
from payload.sources._time_order import MAX_DISORDER_US, TimeOrder
from payload.sources.formats import npz as npz_mod
from payload.sources.registry import open_file
from tests.conftest import random_events


def _events(t: list[int] | np.ndarray) -> np.ndarray:
    t = np.asarray(t, np.int64)
    n = len(t)
    return make_events(t, np.arange(n) % 346, np.arange(n) % 260, np.arange(n) % 2)


def _save_npz(path: Path, t: np.ndarray) -> None:
    n = len(t)
    np.savez(path, t=t.astype(np.int64), x=(np.arange(n) % 346).astype(np.uint16),
             y=(np.arange(n) % 260).astype(np.uint16), p=(np.arange(n) % 2).astype(np.uint8),
             width=346, height=260, time_unit="us")


def test_jitter_is_sorted_and_late_events_of_a_later_chunk_are_clamped() -> None:
    order = TimeOrder("f")
    good, err = order.check(_events([10_000, 30_000, 20_000, 40_000]))
    assert err is None and good["t"].tolist() == [10_000, 20_000, 30_000, 40_000]
    # the next chunk starts 5 ms before the last event (jitter across a chunk boundary)
    good, err = order.check(_events([35_000, 38_000, 50_000]))
    assert err is None
    assert good["t"].tolist() == [40_000, 40_000, 50_000]  # moved up, nothing dropped
    assert order.late_events_clamped == 2


def test_a_reset_is_damage_at_its_event_with_everything_before_it_kept() -> None:
    order = TimeOrder("rec.npz")
    order.check(_events([0, 100, 200]))
    # a second recording joined after this chunk's third event: it restarts at 50 µs
    good, err = order.check(_events([300, 400, 500_000, 50, 60]))
    assert good["t"].tolist() == [300, 400, 500_000]  # not interleaved with the new base
    assert isinstance(err, CorruptFileError)
    assert err.unit == "event" and err.offset == 3 + 3
    assert "go back by 499.9 ms" in err.reason and "timestamp reset" in err.reason


def test_a_jump_ahead_beyond_max_gap_is_damage_and_zero_turns_it_off() -> None:
    t = [0, 10, 20, 3 * 3600 * 10**6, 3 * 3600 * 10**6 + 5]
    good, err = TimeOrder("f", max_gap_us=60_000_000).check(_events(t))
    assert good["t"].tolist() == [0, 10, 20]
    assert err is not None and err.offset == 3
    assert "jump ahead by 3.0 h" in err.reason and "source.max_gap_s" in err.reason
    good, err = TimeOrder("f", max_gap_us=0).check(_events(t))
    assert err is None and len(good) == 5


def test_the_first_gap_or_reset_wins() -> None:
    # a damaged packet: time jumps ahead and comes back; the jump is reported, not the return
    good, err = TimeOrder("f", max_gap_us=1_000_000).check(_events([0, 5, 10**9, 10]))
    assert err is not None and err.offset == 2 and "jump ahead" in err.reason
    assert len(good) == 2


@settings(max_examples=60, deadline=None)
@given(st.lists(st.lists(st.integers(-MAX_DISORDER_US, 50_000), min_size=1, max_size=40),
                min_size=1, max_size=6))
def test_any_jittered_stream_comes_out_ordered_and_complete(chunks: list[list[int]]) -> None:
    # steps between events are at most 50 ms forward or MAX_DISORDER_US back from the
    # running maximum: jitter only, so nothing is refused and every event comes out
    order = TimeOrder("f", max_gap_us=100_000)
    t = 1_000_000
    out = []
    hi = t
    for steps in chunks:
        ts = []
        for s in steps:
            t = max(t + s, hi - MAX_DISORDER_US)
            hi = max(hi, t)
            ts.append(t)
        good, err = order.check(_events(ts))
        assert err is None
        out.append(good["t"])
    flat = np.concatenate(out)
    assert len(flat) == sum(len(c) for c in chunks)
    assert np.all(np.diff(flat) >= 0)


def test_a_file_with_a_reset_across_chunks_ends_at_the_reset(tmp_path: Path,
                                                             monkeypatch) -> None:
    monkeypatch.setattr(npz_mod, "CHUNK_EVENTS", 1000)
    a = random_events(2500, span_us=1_000_000, seed=1)["t"]
    b = random_events(2500, span_us=1_000_000, seed=2)["t"]  # restarts at ~0
    path = tmp_path / "joined.npz"
    _save_npz(path, np.concatenate([a, b]))
    got = []
    with pytest.raises(CorruptFileError, match="go back") as exc:
        for batch in open_file(path):
            got.append(batch.events["t"])
    flat = np.concatenate(got)
    # every event of the first recording, in order, none of the second one mixed in
    assert np.array_equal(flat, a) and exc.value.offset == 2500


def test_the_run_stops_at_a_gap_and_max_gap_zero_replays_across_it(tmp_path: Path,
                                                                   capsys) -> None:
    from payload.cli import main

    t = np.concatenate([random_events(3000, span_us=300_000, seed=3)["t"],
                        5_000_000 + random_events(3000, span_us=300_000, seed=4)["t"]])
    path = tmp_path / "gap.npz"
    _save_npz(path, t)
    common = ["run", "--set", "source.kind=file", "--set", f"source.path={path}",
              "--set", "zenoh.enabled=false", "--set", "source.max_gap_s=2"]
    assert main([*common, "--out", str(tmp_path / "a.mcap")]) == 2
    _out, err = capsys.readouterr()
    assert "jump ahead by" in err and "source.max_gap_s = 2 s" in err
    assert main([*common, "--set", "source.max_gap_s=0", "--out", str(tmp_path / "b.mcap")]) == 0


def test_jitter_across_chunks_is_counted_in_the_log(tmp_path: Path, monkeypatch) -> None:
    import json

    from mcap.reader import make_reader

    from payload.config import load_config
    from payload.runner import run

    monkeypatch.setattr(npz_mod, "CHUNK_EVENTS", 1000)
    t = random_events(5000, span_us=500_000, seed=5)["t"].copy()
    t[1000:1003] -= 3_000  # the second chunk starts with three events 3 ms late
    path = tmp_path / "jitter.npz"
    _save_npz(path, t)
    cfg = load_config(None, ["source.kind=file", f"source.path={path}", "zenoh.enabled=false"])
    summary = run(cfg, tmp_path / "j.mcap")
    assert summary.events == 5000 and summary.source_error is None
    with open(tmp_path / "j.mcap", "rb") as fh:
        stats = [json.loads(m.data) for _s, ch, m in make_reader(fh).iter_messages()
                 if ch.topic == "/stats"]
    source = [s for s in stats[-1]["stages"] if s["stage"] == "source"]
    assert source and source[0]["gauges"]["late_events_clamped"] >= 3


def test_batches_hold_their_events_when_times_tie_or_are_late_across_chunks(
        tmp_path: Path, monkeypatch) -> None:
    monkeypatch.setattr(npz_mod, "CHUNK_EVENTS", 1000)
    t = random_events(5000, span_us=500_000, seed=6)["t"].copy()
    t[1000:1003] = t[999]  # a tie across the first boundary
    t[2000:2002] = t[1999] - 2_000  # two late events at the second one
    path = tmp_path / "ties.npz"
    _save_npz(path, t)
    batches = list(open_file(path))
    for b in batches:
        b.validate()  # every event inside its batch's [t_begin, t_end) (before: ties fell out)
    assert sum(len(b) for b in batches) == 5000
    assert all(a.t_end_us == b.t_begin_us for a, b in itertools.pairwise(batches))
