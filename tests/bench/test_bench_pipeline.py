"""Smoke test of ``payload bench --quick --json`` (figures are checked for sanity only:
the machine is shared, so no speed is asserted)."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys

import pytest

from payload.bench_pipeline import dense_stream, sim_stream
from payload.records import Lighting, MotionLevel
from tests._proc import processes

STAGES = {"rate_meter", "rate_control", "packaging", "apm", "corners", "corner_tracks",
          "clustering"}


def _positive(v: object) -> bool:
    return isinstance(v, (int, float)) and math.isfinite(v) and v > 0


@pytest.mark.slow
def test_bench_quick_json_has_every_section_with_sane_figures() -> None:
    # WHEN the pipeline sections run in quick mode
    out = subprocess.run([sys.executable, "-m", "payload", "bench", "--quick", "--json",
                          "--only", "pipeline"], capture_output=True, text=True, timeout=300,
                         check=True).stdout
    res = json.loads(out)
    rows, stages = res["pipeline"], res["pipeline_stages"]
    # THEN every stream has throughput, latency and the dv reference
    names = {(r["stream"], r["sensor"]) for r in rows}
    assert {("day_hover", "346x260"), ("night_hover", "346x260"), ("dynamic_hover", "346x260"),
            ("day_hover", "1280x720"), ("dense_day_patrol", "346x260")} <= names
    for r in rows:
        for k in ("pipeline_Mev_per_s", "realtime_latency_p50_ms", "realtime_latency_p99_ms",
                  "apm_ns_per_event_same_events", "dv_ba_filter_ns_per_event"):
            assert _positive(r[k]), (r["stream"], k, r[k])
        assert r["discard_fraction"] == 0.0  # no deadline, no discard
        assert r["realtime_latency_p50_ms"] <= r["realtime_latency_p99_ms"]
    dense = next(r for r in rows if r["stream"].startswith("dense"))
    assert 8.0 < dense["stream_Mev_per_s"] < 16.0  # near the DAVIS346 peak
    assert "time-compressed" in dense["how"]
    # the overload replay ran faster than the pipeline sustains and had to discard
    assert dense["overload_speed"] > 1.0 and 0.0 < dense["overload_discard_fraction"] < 1.0
    assert _positive(dense["overload_latency_p99_ms"])
    # and every stage of every stream has its cost
    for name, sensor in names:
        got = {s["stage"]: s for s in stages if s["stream"] == name and s["sensor"] == sensor}
        assert set(got) >= STAGES
        assert all(_positive(got[s]["ns_per_event"]) for s in STAGES)


def test_dense_stream_is_compressed_to_the_rate_and_tiled_in_order() -> None:
    # GIVEN 50 ms of simulated patrol (~1.2 Mev/s)
    base = sim_stream(Lighting.DAY, MotionLevel.PATROL, 346, 260, 0.05)
    # WHEN compressed to 12 Mev/s and tiled to 40 ms
    dense = dense_stream(base, 12.0, 0.04)
    t = [int(b.events["t"][-1]) for b in dense.batches if len(b)]
    # THEN it has the rate, covers the span, and stays time-ordered and gap-free
    assert dense.rate_mev_s == pytest.approx(12.0, rel=0.1)
    assert dense.span_us >= 40_000
    assert t == sorted(t)
    for a, b in zip(dense.batches, dense.batches[1:], strict=False):
        assert a.t_end_us == b.t_begin_us
        if len(a):
            assert a.t_begin_us <= a.events["t"][0] and a.events["t"][-1] < a.t_end_us


def test_bench_cores_measures_the_kernel_alone_and_beside_each_sibling() -> None:
    from payload.bench_cores import bench_cores

    rows = bench_cores(quick=True)
    if "error" in rows[0]:
        pytest.skip(rows[0]["error"])
    assert [r["case"] for r in rows] == ["alone", "alu_sibling", "l2_sibling", "dram_sibling"]
    assert all(_positive(r["noise_filter_ns_per_event"]) for r in rows)
    assert rows[0]["slowdown_pct"] == 0.0
    # the spinners were stopped: no child of this process is left running
    assert not _children()


def _children() -> list[int]:
    """Pids whose parent is this process (Linux /proc; processes may exit meanwhile)."""
    me = str(os.getpid())
    return [pid for pid, fields in processes() if fields[1] == me]


def test_an_unknown_bench_section_is_an_error_naming_the_sections(capsys) -> None:
    from payload.cli import main

    # before: a typo ran no section and exited 0
    assert main(["bench", "--only", "pipline"]) == 2
    err = capsys.readouterr().err
    assert "unknown bench section(s) ['pipline']" in err and "pipeline_stages" in err
