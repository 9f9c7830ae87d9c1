"""End to end: `payload run` on the simulator writes a log whose content is checked;
`payload info` / `convert` work on it; bad input is one clear line with exit code 2."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from payload.cli import main
from payload.config import load_config
from payload.events import concat_events
from payload.recording.reader import LogReader
from payload.runner import run
from payload.sources.sim import SimSource

SHORT = ["sim.duration_s=1.0", "sim.seed=5", "packaging.mode=fixed", "zenoh.enabled=false"]


@pytest.fixture(scope="module")
def sim_log(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, object]:
    out = tmp_path_factory.mktemp("run") / "flight.mcap"
    cfg = load_config(None, SHORT)
    summary = run(cfg, out)
    return out, summary


def test_run_logs_every_event_truth_telemetry_config_and_stats(sim_log) -> None:
    out, summary = sim_log
    cfg = load_config(None, SHORT)
    expected = concat_events([b.events for b in SimSource(cfg.sim)])
    reader = LogReader(out)
    batches = list(reader.iter_batches())
    got = concat_events([b.events for b in batches])
    assert np.array_equal(got, expected)
    assert summary.events == len(expected) > 10_000
    n_truth = sum(len(b.truth) for b in batches)
    assert n_truth == pytest.approx(1.0e6 / cfg.sim.truth_period_us, abs=1)
    assert sum(len(b.telemetry) for b in batches) >= 1.0e6 / cfg.sim.telemetry_period_us - 1
    assert reader.info.source_kind == "sim" and reader.info.has_truth
    assert "seed = 5" in reader.config_toml
    stats = list(reader.iter_stats())
    assert len(stats) >= 1
    stages = {s["stage"] for rec in stats for s in rec["stages"]}
    assert {"rate_meter", "rate_control", "packaging"} <= stages


def test_cli_run_prints_a_summary_and_info_reads_the_log(tmp_path: Path, capsys) -> None:
    out = tmp_path / "cli.mcap"
    rc = main(["run", "--duration", "0.3", "--out", str(out), "--set", "sim.seed=9",
               "--set", "zenoh.enabled=false"])
    assert rc == 0
    text = capsys.readouterr().out
    assert "processed" in text and str(out) in text
    assert main(["info", str(out), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["format"] == "mcap" and info["events"] > 0
    assert info["width_px"] == 346 and info["height_px"] == 260
    assert info["duration_s"] == pytest.approx(0.3, abs=0.01)


def test_convert_sim_to_aedat4_replays_identically_with_truth(tmp_path: Path, capsys) -> None:
    out = tmp_path / "flight.aedat4"
    assert main(["convert", "sim", str(out), "--set", "sim.duration_s=0.5"]) == 0
    assert (tmp_path / "flight.aedat4.truth.json").exists()
    from payload.sources.registry import open_file

    expected = concat_events([b.events for b in SimSource(
        load_config(None, ["sim.duration_s=0.5"]).sim)])
    src = open_file(out)
    batches = list(src)
    got = concat_events([b.events for b in batches])
    assert np.array_equal(got, expected)
    assert src.info.has_truth and sum(len(b.truth) for b in batches) > 0


def test_bad_inputs_are_one_line_errors(tmp_path: Path, capsys) -> None:
    junk = tmp_path / "junk.xyz"
    junk.write_bytes(b"\x00garbage" * 100)
    assert main(["info", str(junk)]) == 2
    err = capsys.readouterr().err
    assert "unknown event-file format" in err and "aedat4" in err and "Traceback" not in err
    assert main(["run", "--set", "sim.vibration_hz=-3"]) == 2
    assert "sim.vibration_hz" in capsys.readouterr().err
    assert main(["info", str(tmp_path / "missing.aedat4")]) == 2


def test_console_script_entry_point_runs() -> None:
    res = subprocess.run([sys.executable, "-m", "payload", "--help"], capture_output=True,
                         text=True, timeout=60)
    assert res.returncode == 0 and "run" in res.stdout and "convert" in res.stdout
