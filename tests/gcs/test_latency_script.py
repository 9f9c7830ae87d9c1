"""scripts/measure_alert_latency.py runs end to end (few alerts, both paths)."""

from __future__ import annotations

import re
import subprocess
import sys

import pytest

from tests.gcs._procs import REPO


@pytest.mark.timeout(90)
def test_latency_script_measures_both_paths():
    r = subprocess.run([sys.executable, "scripts/measure_alert_latency.py", "--alerts", "5",
                        "--every-s", "0.1"], cwd=REPO, capture_output=True, text=True,
                       timeout=80)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "zenoh    n=5/5" in r.stdout and "mavlink  n=5/5" in r.stdout


@pytest.mark.slow
@pytest.mark.timeout(120)
def test_latency_script_measures_a_payload_run():
    # a real `payload run` (simulator): every intruder alert raised on board is shown on
    # both paths, p99 under 1 s (exit code 0)
    r = subprocess.run([sys.executable, "scripts/measure_alert_latency.py", "--source", "run",
                        "--runs", "1", "--run-s", "6"], cwd=REPO, capture_output=True,
                       text=True, timeout=110)
    assert r.returncode == 0, r.stdout + r.stderr
    m = re.search(r"run seed=1: (\d+) intruder alerts on board, (\d+) shown on both", r.stdout)
    assert m and int(m.group(1)) >= 1 and m.group(1) == m.group(2), r.stdout
    n = m.group(1)
    assert f"zenoh    n={n}/{n}" in r.stdout and f"mavlink  n={n}/{n}" in r.stdout, r.stdout
