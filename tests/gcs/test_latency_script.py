"""scripts/measure_alert_latency.py runs end to end (few alerts, both paths)."""

from __future__ import annotations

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
