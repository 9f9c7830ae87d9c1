"""What the benchmarks time and count (never how fast anything ran: the machine is shared).

First-use costs (numba kernels compiled or loaded from their cache, OpenCV's import) must
fall outside every timed region; each run checks it in a fresh interpreter, where no kernel
of this test process has been compiled yet. Also: ``--help`` prints usage instead of
running the benchmark, the publish bench accounts for coalesced lists, and the soak's
payload peak is the payload's own.
"""

from __future__ import annotations

import importlib.util
import json
import os
import subprocess
import sys
import textwrap
from argparse import Namespace
from pathlib import Path
from typing import Any

import pytest

ROOT = Path(__file__).resolve().parents[2]

pytestmark = pytest.mark.skipif(os.environ.get("NUMBA_DISABLE_JIT") == "1",
                                reason="checks numba compilation")

# Compiled signatures of every numba kernel of the payload's imported modules.
_SIGS = textwrap.dedent("""
    import json, sys
    from numba.core.registry import CPUDispatcher

    def sigs():
        out = {}
        for name, mod in list(sys.modules.items()):
            if not name.startswith("payload") or mod is None:
                continue
            for v in list(vars(mod).values()):
                if isinstance(v, CPUDispatcher):
                    out[f"{v.py_func.__module__}.{v.py_func.__name__}"] = len(v.signatures)
        return out

    def compiled_since(before):
        now = sigs()
        return sorted(k for k in now if now[k] > before.get(k, 0))
""")


def _fresh(code: str, timeout: float = 600) -> object:
    """Run ``code`` (after the kernel-signature helpers) in a new interpreter; its last
    stdout line, parsed as JSON."""
    out = subprocess.run([sys.executable, "-c", _SIGS + textwrap.dedent(code)], cwd=ROOT,
                         capture_output=True, text=True, timeout=timeout)
    assert out.returncode == 0, out.stderr[-3000:]
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_recorder_bench_clocks_start_after_every_first_use() -> None:
    # WHEN the recorder bench runs in a fresh interpreter, every clock read noting whether
    # the packing kernel was compiled and OpenCV (JPEG frames) imported by then
    seen = _fresh("""
        import time
        import payload.recording.bench as rb
        from payload.recording import _kernels
        seen, real = [], time.perf_counter
        class _Clock:
            @staticmethod
            def perf_counter():
                seen.append([len(_kernels.pack_columns.signatures) > 0, "cv2" in sys.modules])
                return real()
        rb.time = _Clock
        res = rb.bench_recorder(n_events=60_000)
        assert {"lz4", "zstd", "none", "lz4+views"} <= set(res), res
        print(json.dumps(seen))
    """)
    # THEN the lz4, zstd, none and lz4+views sections each read the clock (start, submit, end)
    assert isinstance(seen, list) and len(seen) == 12, seen
    # and no clock started before the kernel and OpenCV were ready (before: the lz4 figure
    # held the kernel's first call, the lz4+views figure OpenCV's import)
    assert all(kernel and cv2 for kernel, cv2 in seen), seen


def test_pipeline_bench_warm_up_leaves_nothing_to_compile_in_the_timed_runs() -> None:
    # GIVEN the pipeline bench's warm-up, then its timed runs on a hover stream and on the
    # dense stream, fast and overloaded (rate control discarding)
    res = _fresh("""
        from payload import bench_pipeline as bp
        from payload.config.schema import Pacing
        from payload.records import Lighting, MotionLevel
        hover = bp.sim_stream(Lighting.DAY, MotionLevel.HOVER, 346, 260, 0.3)
        base = bp.sim_stream(Lighting.DAY, MotionLevel.PATROL, 346, 260, 0.1)
        dense = bp.dense_stream(base, 12.0, 0.2)
        bp.warm_up(hover.sensor)
        before = sigs()
        bp.run_fast(hover)
        fast, _ = bp.run_fast(dense)
        ov = bp.run_paced(dense, Pacing.FACTOR, 10 * fast["pipeline_Mev_per_s"] / dense.rate_mev_s)
        print(json.dumps({"compiled": compiled_since(before),
                          "discard": ov["discard_fraction"]}))
    """)
    assert isinstance(res, dict)
    assert res["discard"] > 0, res  # a 10x overload: the discard path ran
    # THEN no kernel was compiled (or loaded from the cache) inside them: before, the
    # overload's first discard compiled the rate control's kernel, inside its latencies
    assert res["compiled"] == [], res


def test_apm_bench_times_no_first_kernel_call() -> None:
    # WHEN bench_apm runs in a fresh interpreter, kernel signatures taken as its timed loop
    # starts (its second cut of the stream into batches; the first is the warm-up's)
    res = _fresh("""
        import payload.apm.bench as ab
        marks, cut = [], ab._batches
        def _batches(*a, **k):
            marks.append(sigs())
            return cut(*a, **k)
        ab._batches = _batches
        row = ab.bench_apm(346, 260, 12.0, 0.05, with_dv=False)
        assert row["corner_tracks_ns_per_event"] > 0, row
        print(json.dumps({"cuts": len(marks), "compiled": compiled_since(marks[-1])}))
    """)
    assert isinstance(res, dict) and res["cuts"] == 2, res
    # THEN nothing compiled inside the timing (before: the corner tracker's kernels, in
    # corner_tracks_ns_per_event)
    assert res["compiled"] == [], res


@pytest.mark.parametrize("module", ["payload.publish.bench", "payload.recording.bench"])
def test_bench_help_prints_usage_and_runs_nothing(module: str) -> None:
    # WHEN asked for --help (before: both ran the benchmark, a recorder writing 4 x 5 M
    # events, zenoh listeners for 3 x 7 s)
    out = subprocess.run([sys.executable, "-m", module, "--help"], cwd=ROOT,
                         capture_output=True, text=True, timeout=300)
    # THEN usage, exit 0, and no figure (the benchmarks print JSON)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.startswith("usage:"), out.stdout[:500]
    assert "{" not in out.stdout, out.stdout[:500]


def test_publish_bench_row_accounts_for_coalesced_lists() -> None:
    from payload.publish.bench import _run

    # WHEN track lists go out at 300 Hz, ten times zenoh.lists_max_hz (30)
    row = _run(300.0, 0.5, 2, False, 0)
    # THEN the lists replaced by newer ones are counted beside the received ones (before: a
    # row of ~10 % received and nothing dropped), and none goes unaccounted
    for kind in ("tracks", "detections"):
        pub, coal, got = (row[f"{kind}_published"], row[f"{kind}_coalesced"],
                          row[f"{kind}_received"])
        lost = sum(v for k, v in row["dropped"].items() if k.endswith(kind))
        assert pub == 150 and coal > 0, row
        assert got + coal + lost == pub, row


def _soak_module() -> Any:
    spec = importlib.util.spec_from_file_location("bench_soak", ROOT / "scripts" /
                                                  "bench_soak.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_soak_payload_peak_is_its_own_not_its_childs(tmp_path: Path,
                                                    monkeypatch: pytest.MonkeyPatch) -> None:
    soak = _soak_module()
    # GIVEN a stand-in for `payload run` that stays small itself but runs (and reaps) a
    # child holding 200 MB, as the payload runs the simulator in a process of its own
    fake_bin = tmp_path / "bin"
    fake_bin.mkdir()
    fake = fake_bin / "payload"
    child = "b = bytearray(200 * 2**20); b[::4096] = b'x' * len(b[::4096])"
    fake.write_text(f"#!{sys.executable}\n"
                    "import subprocess, sys, time\n"
                    f"subprocess.run([sys.executable, '-c', {child!r}], check=True)\n"
                    "time.sleep(2.5)\n")
    fake.chmod(0o755)
    monkeypatch.setattr(soak, "BIN", fake_bin)
    args = Namespace(config="unused.toml", duration_s=1.0, overrides=[], no_ground=True,
                     json=True)
    work = tmp_path / "work"
    work.mkdir()
    res = soak.run_soak(args, work)
    # THEN the payload's peak is the stand-in's own (tens of MB; before: the child's 200 MB,
    # from the kernel's children figure) and the children's peak is given apart
    peak = res["payload_rss_mb"]["peak"]
    assert peak is not None and peak < 150, res
    assert res["payload_and_children_peak_mb"] >= 200, res
