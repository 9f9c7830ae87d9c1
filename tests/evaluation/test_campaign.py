"""The campaign runs end to end from one command (``--quick``) and writes its report."""

from __future__ import annotations

import json
import sys

import pytest

from payload.cli import main
from payload.evaluation.campaign import Case, plan, variant_overrides
from payload.evaluation.campaign_report import blurred_fraction


def test_plan_sizes_cover_every_axis():
    quick, full = plan("quick"), plan("default")
    for cases in (quick, full):
        assert {c.lighting for c in cases} == {"day", "night", "dynamic"}
        assert {c.variant for c in cases} == {"full", "ba_filter", "no_corners"}
        assert len({c.vibration_hz for c in cases if c.study == "vibration"}) >= 2
    assert {c.motion for c in full} == {"hover", "patrol", "aggressive"}
    assert len({c.name for c in full}) == len(full)
    with pytest.raises(ValueError, match="unknown campaign size"):
        plan("huge")


def test_variants_are_config_overrides_that_load():
    from payload.config import load_config

    for v in ("full", "ba_filter", "no_corners"):
        cfg = load_config(None, Case(v, "night", "patrol", 3, 2.0, 10.0, 0.2).overrides())
        assert cfg.sim.seed == 3 and cfg.sim.vibration_hz == 10.0
    assert load_config(None, variant_overrides("ba_filter")).apm.enabled is False
    cfg = load_config(None, variant_overrides("no_corners"))
    assert cfg.clustering.min_corner_tracks == 0 and cfg.detection.min_corner_tracks == 0
    with pytest.raises(ValueError):
        variant_overrides("magic")


def test_blurred_fraction_by_hand():
    assert blurred_fraction(0.0, 0.2, 324.0, 0.01) == 0.0
    # v_max = 2 pi 50 * 324 tan(0.2 deg) = 113.1 * 1.131 px... -> c = v_max * e
    import math

    c = 2 * math.pi * 50 * 324 * math.tan(math.radians(0.2)) * 0.01
    assert blurred_fraction(50.0, 0.2, 324.0, 0.01) == pytest.approx(2 / math.pi
                                                                      * math.acos(1 / c))


@pytest.mark.slow
def test_quick_campaign_end_to_end(tmp_path, capsys):
    report = tmp_path / "report"
    assert main(["evaluate", "--quick", "--quiet", "--logs", str(tmp_path / "logs"),
                 "--report", str(report)]) == 0
    assert "7 flights in" in capsys.readouterr().out
    md = (report / "report.md").read_text()
    assert "layout of seed 002 Table III" in md and "| Day |" in md and "| Night |" in md
    assert "| Dynamic lighting |" in md and "0.98 | 0.95 | 0.96 |" in md  # paper's day row
    assert "| ba_filter |" in md and "| no_corners |" in md
    assert "Vibration sweep" in md and "| 50 Hz |" in md
    assert "| set | MOTA | IDF1 | HOTA | DetA | AssA |" in md and "HOTA is not" not in md
    for png in ("pr_curve", "conditions", "errors", "frame", "vibration"):
        assert (report / "img" / f"{png}.png").stat().st_size > 1000
    doc = json.loads((report / "report.json").read_text())
    assert len(doc["cases"]) == len(plan("quick"))
    assert all(c["error"] is None for c in doc["cases"])
    hota = doc["groups"]["all"]["tracking"]["hota"]
    assert hota is not None and 0.0 <= hota <= 1.0
    day = doc["groups"]["lighting=day"]["detection"]["counts"]
    assert day["tp"] > 0  # the payload finds something on every quick day flight
    # every log the campaign wrote scores the same through the CLI
    log = next(c for c in doc["cases"] if c["name"] == "main_full_day_hover_s1")
    assert main(["score", str(tmp_path / "logs" / "main_full_day_hover_s1.mcap"), "--json"]) == 0
    got = json.loads(capsys.readouterr().out)["groups"]["all"]["detection"]["metrics"]
    assert got == log["metrics"]


def test_ctrl_c_stops_the_campaign_at_once_with_complete_logs(tmp_path):
    """Ctrl-C as a terminal sends it (SIGINT to the whole process group) while two flights
    run. Before, with multiprocessing.Pool, the campaign hung until a second Ctrl-C."""
    import os
    import signal
    import subprocess
    import threading
    import time
    from pathlib import Path

    from payload.recording.reader import LogReader

    logs = tmp_path / "logs"
    exe = Path(sys.executable).parent / "payload"
    p = subprocess.Popen([str(exe), "evaluate", "--quick", "--jobs", "2", "--logs", str(logs),
                          "--report", str(tmp_path / "report")], stdout=subprocess.PIPE,
                         stderr=subprocess.STDOUT, text=True, start_new_session=True)
    lines: list[str] = []
    reader = threading.Thread(target=lambda: lines.extend(p.stdout or ()), daemon=True)
    reader.start()
    try:
        # once a flight is done: one worker scores or starts the next flight, one flies
        t_end = time.monotonic() + 120
        while not any(line.startswith("[  1/") for line in lines):
            assert p.poll() is None and time.monotonic() < t_end, "".join(lines)
            time.sleep(0.05)
        time.sleep(0.5)
        os.killpg(p.pid, signal.SIGINT)
        p.wait(timeout=60)  # hung for good before
        reader.join(5)
        out = "".join(lines)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()
    assert p.returncode == 130, out[-2000:]
    assert "interrupted after" in out and "no report written" in out
    assert not (tmp_path / "report" / "report.md").exists()
    left = subprocess.run(["pgrep", "-f", str(logs)], capture_output=True, text=True).stdout
    assert left.strip() == ""  # no worker left behind
    for log in logs.glob("*.mcap"):  # the interrupted flights' logs were finalised
        assert LogReader(log).summary().complete, log
