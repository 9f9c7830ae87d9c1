"""The simulator in its child process (``payload.sources.sim.process``): the same stream as
in the loop's thread, errors that name what happened, and no child left behind."""

from __future__ import annotations

import dataclasses
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from payload.config.schema import SimConfig
from payload.errors import SourceError
from payload.imu import same_samples
from payload.sources.sim import SimSource
from payload.sources.sim.process import SimProcessSource

REPO = Path(__file__).resolve().parents[2]
CFG = dataclasses.replace(SimConfig(), duration_s=0.4, seed=11)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    # a zombie still answers kill(0): look at its state
    try:
        state = Path(f"/proc/{pid}/stat").read_text().split(")")[-1].split()[0]
    except OSError:
        return False
    return state != "Z"


def _wait_gone(pid: int, timeout_s: float) -> bool:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if not _alive(pid):
            return True
        time.sleep(0.05)
    return False


def test_the_child_gives_the_same_stream_batch_for_batch() -> None:
    here = list(SimSource(CFG))
    src = SimProcessSource(CFG)
    there = list(src)
    assert src.sensor == SimSource(CFG).sensor and src.info == SimSource(CFG).info
    assert len(there) == len(here) > 10
    for a, b in zip(here, there, strict=True):
        assert (a.t_begin_us, a.t_end_us) == (b.t_begin_us, b.t_end_us)
        assert np.array_equal(a.events, b.events)
        assert list(a.truth) == list(b.truth) and list(a.telemetry) == list(b.telemetry)
        assert same_samples(a.imu, b.imu)
    assert src.child_pid is None  # the stream's end stopped the child
    # and a second iteration replays it from a fresh child
    assert sum(len(b) for b in src) == sum(len(b) for b in here)


def test_output_printed_in_the_child_does_not_corrupt_the_stream(capfd) -> None:
    # GIVEN a child whose interpreter prints to stdout on start (sitecustomize-like noise)
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        Path(d, "sitecustomize.py").write_text(
            "import atexit\n"
            "print('a site hook says hello')\n"
            "atexit.register(lambda: print('a library says goodbye'))\n")
        old = os.environ.get("PYTHONPATH", "")
        os.environ["PYTHONPATH"] = os.pathsep.join(p for p in (d, old) if p)
        try:
            n = sum(len(b) for b in SimProcessSource(CFG))
        finally:
            os.environ["PYTHONPATH"] = old
    # THEN the stream is whole, and the text went to the user's stdout
    assert n == sum(len(b) for b in SimSource(CFG))
    assert "a site hook says hello" in capfd.readouterr().out


def test_a_killed_child_ends_the_stream_with_an_error_naming_it() -> None:
    src = SimProcessSource(dataclasses.replace(CFG, duration_s=5.0))
    it = iter(src)
    next(it)
    pid = src.child_pid
    assert pid is not None
    os.kill(pid, signal.SIGKILL)
    with pytest.raises(SourceError, match=rf"simulator process \(pid {pid}\) ended without "
                                          r"finishing its stream, exit code -9"):
        for _ in it:
            pass
    assert not _alive(pid)


def test_closing_mid_stream_stops_the_child() -> None:
    src = SimProcessSource(dataclasses.replace(CFG, duration_s=30.0))
    it = iter(src)
    next(it)
    pid = src.child_pid
    assert pid is not None and _alive(pid)
    src.close()
    assert _wait_gone(pid, 5.0)
    assert src.child_pid is None


def test_a_child_that_cannot_start_is_a_source_error() -> None:
    # GIVEN a child whose interpreter cannot import the payload (a broken install)
    src = SimProcessSource(CFG)
    saved_exe = sys.executable
    try:
        sys.executable = "/bin/false"
        with pytest.raises(SourceError, match="exit code 1"):
            list(src)
    finally:
        sys.executable = saved_exe


def test_the_child_dies_with_the_run_loop_and_ignores_the_terminal_signals() -> None:
    # GIVEN a process that iterates the simulator and then stops reading (a long flight)
    code = ("import dataclasses, sys, time\n"
            "from payload.config.schema import SimConfig\n"
            "from payload.sources.sim.process import SimProcessSource\n"
            "src = SimProcessSource(dataclasses.replace(SimConfig(), duration_s=60))\n"
            "it = iter(src); next(it)\n"
            "print(src.child_pid, flush=True)\n"
            "time.sleep(60)\n")
    loop = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True,
                            cwd=REPO, env=dict(os.environ, PYTHONPATH=str(REPO)))
    try:
        assert loop.stdout is not None
        child = int(loop.stdout.readline())
        # WHEN the terminal's Ctrl-C or hang-up reaches the child, it goes on (the loop
        # decides; run.on_hangup = continue flies through a hang-up) ...
        os.kill(child, signal.SIGINT)
        os.kill(child, signal.SIGHUP)
        time.sleep(0.3)
        assert _alive(child)
        # ... and WHEN the loop is killed outright, the child goes too
        loop.kill()
        loop.wait(5)
        assert _wait_gone(child, 5.0), "the simulator child outlived its run loop"
    finally:
        if loop.poll() is None:
            loop.kill()
        loop.wait(5)
        if loop.stdout is not None:
            loop.stdout.close()


def test_a_child_killed_while_writing_a_record_is_reported_with_its_exit_code(
        tmp_path, monkeypatch) -> None:
    # GIVEN a child killed in the middle of a record (the usual case: a child that renders
    # ahead waits in write() on a full pipe, with part of its next batch already in it, when
    # the out-of-memory killer or an operator's kill -9 reaches it)
    child = tmp_path / "child"
    child.write_text(
        f"#!{sys.executable}\n"
        "import os, pickle, signal, sys\n"
        "fd = int(sys.argv[-1])\n"
        "rec = pickle.dumps(('batch', b'x' * 300_000), protocol=pickle.HIGHEST_PROTOCOL)\n"
        "os.write(fd, rec[:len(rec) // 2])\n"
        "os.kill(os.getpid(), signal.SIGKILL)\n")
    child.chmod(0o755)
    monkeypatch.setattr(sys, "executable", str(child))
    # THEN the stream ends with the exit code that says it was killed, not "a damaged record"
    with pytest.raises(SourceError, match=r"ended without finishing its stream, exit code -9"):
        list(SimProcessSource(CFG))


def test_a_second_iteration_survives_the_end_of_the_first() -> None:
    # GIVEN a first iteration still open when a second one starts (its replay, a fresh child)
    here = sum(len(b) for b in SimSource(CFG))
    src = SimProcessSource(CFG)
    first = iter(src)
    next(first)
    second = iter(src)
    n = len(next(second))
    pid = src.child_pid
    # WHEN the first one is closed (or collected)
    first.close()
    # THEN the second one's child goes on and its stream is whole
    assert src.child_pid == pid is not None and _alive(pid)
    assert n + sum(len(b) for b in second) == here


def test_a_payload_module_in_the_working_directory_does_not_shadow_the_package(
        tmp_path, monkeypatch) -> None:
    # GIVEN a run started in a folder that holds a script of the user's named payload.py
    (tmp_path / "payload.py").write_text("raise SystemExit('not the payload package')\n")
    monkeypatch.chdir(tmp_path)
    # THEN the child imports the package the run loop runs, not that script
    assert sum(len(b) for b in SimProcessSource(CFG)) == sum(len(b) for b in SimSource(CFG))
