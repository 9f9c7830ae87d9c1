"""kill -9 of a running ``payload run``, then ``payload recover``: all but the last second kept.

The loss is measured on the wall clock, which every MCAP message carries as its
``publish_time`` (when the run loop handed it to the recorder): the newest record in the
recovered log must have been handed over at most ~1 s before the SIGKILL.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from payload.recording import LogReader
from payload.recording import channels as ch

ROOT = Path(__file__).resolve().parents[2]
MAX_LOSS_S = 1.0  # the promise; recorder.flush_period_s = 0.5 s leaves the other half as margin


def _wait_for_size(path: Path, n_bytes: int, proc: subprocess.Popen[bytes], timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise AssertionError(f"payload run ended early: {proc.stderr.read()!r}")  # type: ignore[union-attr]
        if path.exists() and path.stat().st_size >= n_bytes:
            return
        time.sleep(0.05)
    raise AssertionError(f"{path} did not reach {n_bytes} bytes in {timeout_s} s")


@pytest.mark.slow
def test_kill9_then_recover_keeps_all_but_the_last_second(tmp_path: Path) -> None:
    log = tmp_path / "killed.mcap"
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.Popen(
        [sys.executable, "-m", "payload", "run", "--duration", "120", "--out", str(log),
         "--set", "source.pacing=realtime", "--set", "zenoh.enabled=false"],  # not zenoh's test
        cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        _wait_for_size(log, 200_000, proc, timeout_s=40.0)  # events are flowing
        time.sleep(2.5)  # several flush periods and chunks into the run
        kill_ns = time.time_ns()
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)
    assert proc.returncode == -signal.SIGKILL
    cut = LogReader(log, strict=False)
    assert cut.summary().damage is not None  # no footer: the normal reader would refuse it

    fixed = tmp_path / "recovered.mcap"
    res = subprocess.run([sys.executable, "-m", "payload", "recover", str(log), str(fixed),
                          "--json"], cwd=ROOT, env=env, capture_output=True, text=True,
                         timeout=60)
    assert res.returncode == 0, res.stderr
    report = json.loads(res.stdout)
    assert report["damaged"] and report["events"] > 0

    r = LogReader(fixed)
    s = r.summary()
    assert s.complete and s.events == report["events"]
    last_handed_ns = max(m.publish_time_ns for m in r.iter_messages())
    first_handed_ns = min(m.publish_time_ns for m in r.iter_messages())
    loss_s = (kill_ns - last_handed_ns) / 1e9
    kept_s = (last_handed_ns - first_handed_ns) / 1e9
    print(f"kill -9 recovery: kept {s.events:,} events over {kept_s:.2f} s of wall time, "
          f"lost the last {loss_s:.3f} s before the kill (limit {MAX_LOSS_S} s)")
    why = f"loss {loss_s:.3f} s, kept {kept_s:.2f} s, report {report}"
    assert 0.0 <= loss_s <= MAX_LOSS_S, why
    assert kept_s > 1.0, why
    assert s.messages.get(ch.TELEMETRY_TOPIC, 0) > 0 and s.messages.get(ch.STATS_TOPIC, 0) > 0
