"""End to end: `payload run` on the simulator writes a log whose content is checked;
`payload info` / `convert` work on it; bad input is one clear line with exit code 2."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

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
    # the process's resident memory, for memory over a flight (scripts/bench_soak.py)
    rss = [s["rss_mb"] for rec in stats for s in rec["stages"] if s["stage"] == "loop"]
    assert rss and all(50 < r < 20_000 for r in rss)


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


def _npz(path: Path, n: int) -> np.ndarray:
    from payload.events import EVENT_DTYPE

    rng = np.random.default_rng(4)
    ev = np.zeros(n, EVENT_DTYPE)
    ev["t"] = np.sort(rng.integers(0, 1_000_000, n))
    ev["x"] = rng.integers(0, 346, n)
    ev["y"] = rng.integers(0, 260, n)
    ev["p"] = rng.integers(0, 2, n)
    np.savez(path, events=ev, width=346, height=260)
    return ev


def test_a_fast_file_replay_logs_every_event_even_with_a_tiny_recorder_queue(
        tmp_path: Path) -> None:
    # GIVEN a file replayed as fast as possible in 1 ms slices, the recorder queue 2 items
    ev = _npz(tmp_path / "f.npz", 100_000)
    cfg = load_config(None, ["source.kind=file", f"source.path={tmp_path / 'f.npz'}",
                             "source.pacing=fast", "source.slice_span_us=1000",
                             "recorder.queue_max_items=2", "zenoh.enabled=false"])
    summary = run(cfg, tmp_path / "o.mcap")
    # THEN nothing was dropped from the log (offline: the loop waits for the writer) and
    # the log holds every event (before: queue_full_events, ~2.5 % of a fast replay lost)
    assert not summary.recorder["dropped"], summary.recorder["dropped"]
    got = concat_events([b.events for b in LogReader(tmp_path / "o.mcap").iter_batches()])
    assert np.array_equal(got["t"], ev["t"]) and np.array_equal(got["x"], ev["x"])


def test_a_live_camera_config_is_not_an_offline_run() -> None:
    from payload.runner import offline_run

    assert offline_run(load_config(None, ["source.pacing=fast"]))  # the simulator
    assert not offline_run(load_config(None, ["source.pacing=realtime"]))
    # a live camera paces itself: its config says "fast", but it must never wait on the log
    assert not offline_run(load_config(None, ["source.kind=camera", "source.pacing=fast"]))


def test_a_file_cut_mid_packet_ends_the_run_with_everything_before_it_logged(
        tmp_path: Path, capsys) -> None:
    from payload.errors import CorruptFileError
    from tests.conftest import cut_real_recording

    # GIVEN a real DAVIS346 recording cut at 60 % of its bytes (inside an AEDAT4 packet)
    cut, before = cut_real_recording(tmp_path / "cut.aedat4")
    n_before = len(before)
    # WHEN the payload runs on it
    cfg = load_config(None, ["source.kind=file", f"source.path={cut}", "source.pacing=fast",
                             "zenoh.enabled=false"])
    summary = run(cfg, tmp_path / "o.mcap")
    # THEN the run ends at the damage with the error kept, and the log holds every event
    # the reader gave before it (before: the slices and package still pending were lost)
    assert isinstance(summary.source_error, CorruptFileError)
    logged = sum(len(b.events) for b in LogReader(tmp_path / "o.mcap").iter_batches())
    assert logged == n_before > 0
    # and the command line prints the summary, then the error, with status 2
    assert main(["run", "--set", "source.kind=file", "--set", f"source.path={cut}",
                 "--set", "zenoh.enabled=false", "--out", str(tmp_path / "o2.mcap")]) == 2
    out, err = capsys.readouterr()
    assert "ended early" in out and "corrupt or truncated at byte" in err


def test_convert_never_destroys_a_recording(tmp_path: Path, capsys) -> None:
    from tests.conftest import real_data_dir

    src = real_data_dir() / "davis346-lab-robot-flicker" / "davis.aedat4"
    if not src.exists():
        pytest.skip("real recordings not present")
    rec = tmp_path / "d.aedat4"
    rec.write_bytes(src.read_bytes())
    size = rec.stat().st_size
    # onto itself: refused, the recording intact (it was truncated to 773 bytes before)
    assert main(["convert", str(rec), str(rec)]) == 2
    assert "is the input" in capsys.readouterr().err and rec.stat().st_size == size
    # onto an existing file: refused without --force, replaced with it
    other = tmp_path / "o.h5"
    other.write_bytes(b"keep me")
    assert main(["convert", str(rec), str(other)]) == 2
    assert "--force" in capsys.readouterr().err and other.read_bytes() == b"keep me"
    assert main(["convert", str(rec), str(other), "--force"]) == 0
    assert other.stat().st_size > 1000
    # a conversion that fails half-way (a cut input) leaves no partial output behind
    cut = tmp_path / "cut.aedat4"
    cut.write_bytes(src.read_bytes()[: size * 6 // 10])
    assert main(["convert", str(cut), str(tmp_path / "c.h5")]) == 2
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cut.aedat4", "d.aedat4", "o.h5"]


def test_run_keeps_a_previous_log_at_out_unless_forced(tmp_path: Path, capsys) -> None:
    out = tmp_path / "flight.mcap"
    base = ["run", "--duration", "0.2", "--set", "zenoh.enabled=false", "--out", str(out)]
    # GIVEN a first flight logged in two rotated parts
    assert main([*base, "--set", "recorder.rotate_s=0.1"]) == 0
    first = out.read_bytes()
    assert (tmp_path / "flight_001.mcap").exists()
    capsys.readouterr()
    # WHEN a second run is given the same --out: refused, the first log untouched
    assert main(base) == 2
    assert "already there" in capsys.readouterr().err and out.read_bytes() == first
    # WITH --force it replaces the log and removes the old rotated parts (else read back
    # as part of the new log)
    assert main([*base, "--force"]) == 0
    assert not (tmp_path / "flight_001.mcap").exists()
    assert LogReader(out).summary().t_last_us is not None


def test_out_as_a_folder_puts_the_log_inside_and_a_file_in_the_way_is_named(
        tmp_path: Path, capsys) -> None:
    base = ["run", "--duration", "0.2", "--set", "zenoh.enabled=false"]
    # an existing folder: the log goes in it under its default name (before: "a log is
    # already there", and --force tried to unlink the folder)
    folder = tmp_path / "flights"
    folder.mkdir()
    assert main([*base, "--out", str(folder)]) == 0
    logs = list(folder.glob("*.mcap"))
    assert len(logs) == 1 and LogReader(logs[0]).summary().complete
    # a file where the log's folder should be: one line, status 2 (before: a traceback)
    blocker = tmp_path / "not_a_dir"
    blocker.write_text("x")
    capsys.readouterr()
    assert main([*base, "--out", str(blocker / "f.mcap")]) == 2
    assert f"{blocker} is a file, not a folder" in capsys.readouterr().err


def test_default_log_names_of_runs_in_the_same_second_differ(tmp_path: Path) -> None:
    from payload.runner import default_log_path
    from payload.sources.sim import SimSource

    cfg = load_config(None, [f"run.out_dir={tmp_path}"])
    info = SimSource(cfg.sim).info
    first = default_log_path(cfg, info)
    first.write_bytes(b"a previous run's log")
    second = default_log_path(cfg, info)
    assert second != first and second.parent == first.parent and second.suffix == ".mcap"


def test_a_paced_replay_that_falls_behind_says_where_the_time_went(
        tmp_path: Path, sim_log, monkeypatch: pytest.MonkeyPatch) -> None:
    # GIVEN a file replayed at 1000x real time (1 s of stream in 1 ms: no loop keeps up),
    # and the summary's note from 5 ms of lag on (instead of 100 ms: a short test file)
    _npz(tmp_path / "f.npz", 100_000)
    monkeypatch.setattr("payload.runner.LAG_NOTE_S", 0.005)
    cfg = load_config(None, ["source.kind=file", f"source.path={tmp_path / 'f.npz'}",
                             "source.pacing=factor", "source.speed=1000",
                             "zenoh.enabled=false", "mavlink.enabled=false"])
    summary = run(cfg, tmp_path / "o.mcap")
    # THEN the summary says how far it fell behind and how much of it the source took
    text = summary.to_text()
    assert summary.max_lag_s > 0.005 and 0 < summary.source_wall_s < summary.wall_s
    assert "pacing      fell behind the stream by up to" in text, text
    # while an as-fast-as-possible run (the module's simulator flight) has no such line
    assert "fell behind" not in sim_log[1].to_text()


def test_a_second_signal_while_closing_still_finalises_the_log(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import os
    import signal

    from payload.sinks import Sinks

    # GIVEN a run stopped by SIGTERM, and an impatient second SIGTERM while the links close
    on_package, close = Sinks.on_package, Sinks.close
    seen = {"packages": 0}

    def first(self: Sinks, *a: object, **k: object) -> None:
        seen["packages"] += 1
        if seen["packages"] == 10:
            os.kill(os.getpid(), signal.SIGTERM)
        on_package(self, *a, **k)  # type: ignore[arg-type]

    def second(self: Sinks) -> None:
        os.kill(os.getpid(), signal.SIGTERM)
        close(self)

    monkeypatch.setattr(Sinks, "on_package", first)
    monkeypatch.setattr(Sinks, "close", second)
    out = tmp_path / "o.mcap"
    summary = run(load_config(None, [*SHORT, "mavlink.enabled=false"]), out)
    # THEN the run returns, stopped, with its log finalised (before: StopSignalError out of
    # the close, the recorder never closed, the log left without its footer)
    assert summary.interrupted
    s = LogReader(out).summary()
    assert s.complete and s.events > 0


def test_a_signal_between_packages_still_logs_the_package_being_filled(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import os
    import signal

    from payload.runner import Delivery

    # GIVEN a file in 1 ms slices, 10 ms packages, and SIGTERM after slice 205 (mid-package)
    _npz(tmp_path / "f.npz", 100_000)
    before_feed = Delivery.before_feed
    seen = {"slices": 0}

    def feed(self: Delivery, batch: object) -> None:
        seen["slices"] += 1
        if seen["slices"] == 205:
            os.kill(os.getpid(), signal.SIGTERM)
        before_feed(self, batch)  # type: ignore[arg-type]

    monkeypatch.setattr(Delivery, "before_feed", feed)
    cfg = load_config(None, ["source.kind=file", f"source.path={tmp_path / 'f.npz'}",
                             "source.slice_span_us=1000", "packaging.mode=fixed",
                             "zenoh.enabled=false", "mavlink.enabled=false"])
    summary = run(cfg, tmp_path / "o.mcap")
    assert summary.interrupted and summary.batches == 205
    # THEN every event the summary says was processed went through detection into the log
    # (before: the last 5 ms, fed to the packager but never flushed, were lost)
    logged = sum(len(b.events) for b in LogReader(tmp_path / "o.mcap").iter_batches())
    assert summary.events_processed == summary.events == logged


def test_out_as_a_folder_whose_name_reads_as_a_toml_value(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys) -> None:
    # GIVEN folders named by flight day and by number, given relative to the cwd
    monkeypatch.chdir(tmp_path)
    for name in ("2026-12-24", "3"):
        (tmp_path / name).mkdir()
        # THEN the log goes inside (before: "run.out_dir: expected a string, got
        # datetime.date(2026, 12, 24)", status 2)
        assert main(["run", "--duration", "0.1", "--set", "zenoh.enabled=false",
                     "--set", "mavlink.enabled=false", "--out", name]) == 0, \
            capsys.readouterr().err
        assert len(list((tmp_path / name).glob("*.mcap"))) == 1


def test_two_signals_during_warm_up_end_the_run_without_a_traceback(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys) -> None:
    import os
    import signal

    import payload.runner as runner

    warm_up = runner.warm_up

    def impatient(*a: object) -> dict[str, float]:
        os.kill(os.getpid(), signal.SIGINT)
        os.kill(os.getpid(), signal.SIGINT)  # Ctrl-C twice while the kernels compile
        return warm_up(*a)  # type: ignore[arg-type]

    monkeypatch.setattr(runner, "warm_up", impatient)
    out = tmp_path / "o.mcap"
    # THEN the run ends, never armed, with no log and no traceback (before:
    # StopSignalError out of payload run)
    assert main(["run", "--duration", "0.2", "--set", "zenoh.enabled=false",
                 "--set", "mavlink.enabled=false", "--out", str(out)]) == 0
    captured = capsys.readouterr()
    assert "stopped by a signal" in captured.out and "Traceback" not in captured.err
    assert not out.exists()


def test_convert_with_force_leaves_no_stale_truth_beside_the_new_output(
        tmp_path: Path, capsys) -> None:
    from payload.sources.registry import open_file

    out = tmp_path / "o.h5"
    side = tmp_path / "o.h5.truth.json"
    assert main(["convert", "sim", str(out), "--set", "sim.duration_s=0.2"]) == 0
    assert side.exists()
    # GIVEN a recording without truth converted over it with --force
    ev = _npz(tmp_path / "real.npz", 5_000)
    assert main(["convert", str(tmp_path / "real.npz"), str(out), "--force"]) == 0
    # THEN the simulated flight's truth is gone with it (before: it stayed and was read
    # back as the recording's truth: lighting, boxes, telemetry of another flight)
    assert not side.exists()
    src = open_file(out)
    batches = list(src)
    assert not src.info.has_truth and sum(len(b.truth) for b in batches) == 0
    assert sum(len(b.events) for b in batches) == len(ev)
    # and a sidecar left without its events file is not replaced without --force
    out.unlink()
    side.write_text("annotations")
    capsys.readouterr()
    assert main(["convert", str(tmp_path / "real.npz"), str(out)]) == 2
    assert "o.h5.truth.json: exists" in capsys.readouterr().err
    assert side.read_text() == "annotations" and not out.exists()


def test_convert_of_a_file_takes_source_max_gap_s_from_set(tmp_path: Path, capsys) -> None:
    from payload.events import EVENT_DTYPE
    from payload.sources.registry import open_file

    # GIVEN a recording paused for 200 s (more than source.max_gap_s = 60 s)
    ev = np.zeros(2_000, EVENT_DTYPE)
    ev["t"] = np.r_[np.arange(1_000) * 100, 200_000_000 + np.arange(1_000) * 100]
    ev["x"], ev["y"], ev["p"] = 5, 7, 1
    src = tmp_path / "gap.npz"
    np.savez(src, events=ev, width=346, height=260)
    out = tmp_path / "gap.h5"
    assert main(["convert", str(src), str(out)]) == 2
    assert "set source.max_gap_s higher, or 0" in capsys.readouterr().err
    # WHEN the user does what the error says: the whole recording converts (before: --set
    # was ignored for a file input, and the same error came back)
    assert main(["convert", str(src), str(out), "--set", "source.max_gap_s=0"]) == 0
    back = open_file(out)
    back.max_gap_us = 0  # type: ignore[attr-defined]
    got = concat_events([b.events for b in back])
    assert np.array_equal(got["t"], ev["t"])
    # and a mistyped key is refused, not ignored
    assert main(["convert", str(src), str(tmp_path / "g2.h5"), "--set", "source.max_gap=0"]) == 2
    assert "source.max_gap" in capsys.readouterr().err


def test_convert_and_info_file_system_errors_are_one_line_errors(
        tmp_path: Path, capsys, monkeypatch: pytest.MonkeyPatch) -> None:
    _npz(tmp_path / "f.npz", 1_000)
    blocker = tmp_path / "not_a_dir"
    blocker.write_text("x")
    # a file where the output's folder should be (before: a FileExistsError traceback)
    assert main(["convert", str(tmp_path / "f.npz"), str(blocker / "o.h5")]) == 2
    err = capsys.readouterr().err
    assert f"{blocker} is a file, not a folder" in err and "Traceback" not in err
    # the output is a folder (before, with --force: IsADirectoryError on the rename)
    (tmp_path / "d.h5").mkdir()
    assert main(["convert", str(tmp_path / "f.npz"), str(tmp_path / "d.h5"), "--force"]) == 2
    assert "d.h5: is a directory" in capsys.readouterr().err
    # an input that cannot be read (no permission; faked, tests may run as root)
    real_open = Path.open

    def refuse(self: Path, *args: Any, **kwargs: Any) -> Any:
        if self.name == "f.npz":
            raise PermissionError(13, "Permission denied", str(self))
        return real_open(self, *args, **kwargs)

    monkeypatch.setattr(Path, "open", refuse)
    assert main(["info", str(tmp_path / "f.npz")]) == 2
    assert "f.npz: cannot be read: Permission denied" in capsys.readouterr().err
