"""``payload run`` in a terminal that hangs up (SIGHUP: the SSH session to the companion
computer dropped). Before: killed at once, the log left without its footer."""

from __future__ import annotations

import os
import pty
import sys
import time
from pathlib import Path

import pytest

from payload.recording import LogReader

REPO = Path(__file__).resolve().parents[2]


def _run_in_a_terminal_that_hangs_up(log: Path, *extra: str) -> tuple[int, float]:
    """``payload run`` (sim, real time, 4 s) on a pty whose master is closed 1 s after the
    run armed; returns (exit status, seconds from the hang-up to the exit)."""
    pid, fd = pty.fork()
    if pid == 0:  # the child: a session leader with the pty as its terminal
        os.chdir(REPO)
        os.execv(sys.executable, [sys.executable, "-m", "payload", "run", "--config",
                                  "configs/sim_day.toml", "--set", "sim.duration_s=4",
                                  "--set", "source.pacing=realtime", "--set",
                                  "mavlink.enabled=false", "--set", "zenoh.enabled=false",
                                  "--out", str(log), *extra])
    seen = b""
    t_end = time.monotonic() + 120
    while b"armed" not in seen and time.monotonic() < t_end:
        try:
            seen += os.read(fd, 4096)
        except OSError:
            break
    assert b"armed" in seen, seen[-2000:]
    time.sleep(1.0)
    os.close(fd)  # the terminal goes away: the kernel sends SIGHUP
    t0 = time.monotonic()
    _, status = os.waitpid(pid, 0)
    return status, time.monotonic() - t0


@pytest.mark.timeout(180)
def test_a_hangup_stops_the_run_cleanly_by_default(tmp_path: Path) -> None:
    log = tmp_path / "stop.mcap"
    status, after_s = _run_in_a_terminal_that_hangs_up(log)
    # THEN it stops soon, normally (not killed by the signal), with a finalised log
    assert os.WIFEXITED(status) and os.WEXITSTATUS(status) == 0, status
    assert after_s < 10
    s = LogReader(log).summary()
    assert s.complete and s.events > 0


@pytest.mark.timeout(180)
def test_with_on_hangup_continue_the_flight_goes_on(tmp_path: Path) -> None:
    log = tmp_path / "cont.mcap"
    status, _ = _run_in_a_terminal_that_hangs_up(log, "--set", "run.on_hangup=continue")
    assert os.WIFEXITED(status) and os.WEXITSTATUS(status) == 0, status
    # THEN the run went to the end of its 4 s flight although nobody could see it
    s = LogReader(log).summary()
    assert s.complete
    assert s.t_last_us is not None and s.t_first_us is not None
    assert s.t_last_us - s.t_first_us > 3_900_000


@pytest.mark.timeout(180)
def test_under_nohup_a_hangup_is_still_ignored(tmp_path: Path) -> None:
    import signal

    # GIVEN payload run started with SIGHUP ignored (nohup); the default on_hangup = stop
    # must not override the user's choice
    log = tmp_path / "nohup.mcap"
    prev = signal.signal(signal.SIGHUP, signal.SIG_IGN)  # inherited by the forked child
    try:
        status, _ = _run_in_a_terminal_that_hangs_up(log)
    finally:
        signal.signal(signal.SIGHUP, prev)
    assert os.WIFEXITED(status) and os.WEXITSTATUS(status) == 0, status
    s = LogReader(log).summary()
    assert s.complete and s.t_last_us is not None and s.t_first_us is not None
    assert s.t_last_us - s.t_first_us > 3_900_000  # flew the whole 4 s
