"""``bash scripts/demo.sh`` as a user runs it, from another directory, in a repo whose path
has a space: a busy zenoh port is one line (exit 2), a SIGTERM to the script ends the
payload and the ground station with it (no orphan keeps the ports), and the summary is of
the log this run wrote. ``scripts/setup_env.sh`` on a machine that cannot make a venv says
what to install.

The demo runs from a copy of the repo's scripts beside links to its configs and to the venv
running these tests. ``setup_env.sh`` there is a no-op: the real one would reinstall into
that venv whenever its stamp is not the copy's (setup itself is not what is tested here).
The demo's ports are fixed (7447, 14550): a test skips when another process holds one."""

from __future__ import annotations

import contextlib
import os
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from tests._proc import processes

ROOT = Path(__file__).resolve().parents[2]
VENV = Path(sys.prefix)


def _demo_root(tmp_path: Path) -> Path:
    if not (VENV / "bin" / "payload").exists():
        pytest.skip("tests do not run from the repo's venv (no bin/payload)")
    root = tmp_path / "repo with space"
    (root / "scripts").mkdir(parents=True)
    (root / "logs").mkdir()
    for name in ("demo.sh", "demo_ground.py"):
        shutil.copy(ROOT / "scripts" / name, root / "scripts" / name)
    (root / "scripts" / "setup_env.sh").write_text("# the test runner's venv is ready\n")
    (root / ".venv").symlink_to(VENV)
    (root / "configs").symlink_to(ROOT / "configs")
    return root


def _bindable(kind: socket.SocketKind, port: int) -> bool:
    with socket.socket(socket.AF_INET, kind) as s:
        if kind == socket.SOCK_STREAM:  # a finished run's TIME_WAIT does not hold the port
            s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


def _need_demo_ports() -> None:
    if not (_bindable(socket.SOCK_STREAM, 7447) and _bindable(socket.SOCK_DGRAM, 14550)):
        pytest.skip("another process holds tcp 7447 or udp 14550 (the demo's fixed ports)")


def _session_pids(sid: int) -> list[int]:
    """Processes still in the demo's session (it was started as a session leader)."""
    return [pid for pid, fields in processes() if int(fields[3]) == sid]


@contextlib.contextmanager
def _demo(root: Path, cwd: Path, *args: str) -> Iterator[tuple[subprocess.Popen[str], list[str]]]:
    """demo.sh in its own session with SIGINT at its default (as from a terminal); output
    lines collected by a thread; whatever is left of the session is killed at the end."""
    proc = subprocess.Popen(
        ["bash", str(root / "scripts" / "demo.sh"), *args], cwd=cwd, text=True,
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
        start_new_session=True, env={**os.environ, "PYTHONUNBUFFERED": "1"},
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    lines: list[str] = []
    assert proc.stdout is not None
    stdout = proc.stdout
    reader = threading.Thread(target=lambda: lines.extend(stdout), daemon=True)
    reader.start()
    try:
        yield proc, lines
    finally:
        for pid in _session_pids(proc.pid):
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)
        proc.wait(10)
        reader.join(10)


def _wait_for(cond: Callable[[], bool], timeout_s: float) -> bool:
    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end:
        if cond():
            return True
        time.sleep(0.1)
    return cond()


@pytest.mark.timeout(180)
def test_a_busy_zenoh_port_is_one_line_and_exit_2(tmp_path: Path) -> None:
    # GIVEN another process listening on the payload's zenoh port
    root = _demo_root(tmp_path)
    with socket.socket() as holder:
        holder.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            holder.bind(("127.0.0.1", 7447))
        except OSError:
            pytest.skip("tcp 7447 is held by another process")
        holder.listen()
        # WHEN the demo starts (from another directory)
        r = subprocess.run(["bash", str(root / "scripts" / "demo.sh"), "--duration", "1"],
                           cwd=tmp_path, capture_output=True, text=True, timeout=150)
    # THEN it says so in one line and exits 2, before flying (no log)
    out = [ln for ln in (r.stdout + r.stderr).splitlines() if ln.strip()]
    assert r.returncode == 2, out
    assert len(out) == 1 and "7447" in out[0] and "in use" in out[0], out
    assert not list((root / "logs").glob("*.mcap"))


@pytest.mark.timeout(240)
def test_sigterm_to_the_demo_ends_the_payload_and_the_ground(tmp_path: Path) -> None:
    _need_demo_ports()
    root = _demo_root(tmp_path)
    with _demo(root, tmp_path, "--duration", "60") as (proc, lines):
        assert _wait_for(lambda: any(ln.startswith("armed") for ln in lines), 150), lines
        time.sleep(1.0)
        # WHEN the script alone is sent SIGTERM (kill, an IDE's stop button, a supervisor)
        proc.send_signal(signal.SIGTERM)
        # THEN it exits 143 with the payload and the ground station gone within seconds,
        # the payload stopped cleanly (log finalised) and the demo's ports free again
        assert proc.wait(60) == 143
        assert _wait_for(lambda: not _session_pids(proc.pid), 20), _session_pids(proc.pid)
        assert any("log finalised" in ln for ln in lines), lines[-20:]
        assert _bindable(socket.SOCK_STREAM, 7447) and _bindable(socket.SOCK_DGRAM, 14550)


@pytest.mark.timeout(240)
def test_the_summary_is_of_this_runs_log_not_the_newest_in_logs(tmp_path: Path) -> None:
    # GIVEN an earlier (here: damaged) log in logs/ and a run told to log elsewhere
    _need_demo_ports()
    root = _demo_root(tmp_path)
    (root / "logs" / "uas1_sim_day_20000101T000000Z.mcap").write_bytes(b"not a log" * 100)
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    with _demo(root, tmp_path, "--duration", "1", "--out", str(elsewhere)) as (proc, lines):
        rc = proc.wait(200)
    # THEN the old log is not summarised as this flight's, and the demo does not pass:
    # the summary it promises is missing
    text = "".join(lines)
    assert list(elsewhere.glob("*.mcap")), text[-3000:]
    assert "20000101" not in text, text[-3000:]
    assert rc != 0 and "wrote no log" in text, text[-3000:]


def _setup_root(tmp_path: Path) -> Path:
    root = tmp_path / "repo with space"
    (root / "scripts").mkdir(parents=True)
    shutil.copy(ROOT / "scripts" / "setup_env.sh", root / "scripts" / "setup_env.sh")
    shutil.copy(ROOT / "pyproject.toml", root / "pyproject.toml")
    return root


def _fake_python(path: Path, body: str) -> Path:
    path.write_text(f"#!/bin/sh\n{body}\n")
    path.chmod(0o755)
    return path


@pytest.mark.timeout(120)
def test_setup_env_on_a_python_without_ensurepip_says_what_to_apt_install(
        tmp_path: Path) -> None:
    # GIVEN the .venv a Debian python3 without python3-venv leaves (bin/python, no pip:
    # venv made it, then ensurepip failed), and that Python still without ensurepip
    root = _setup_root(tmp_path)
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(root / ".venv")],
                   check=True, timeout=60)
    py = _fake_python(tmp_path / "python3", f"""
for a in "$@"; do case "$a" in *ensurepip*)
  echo "ModuleNotFoundError: No module named 'ensurepip'" >&2; exit 1;; esac; done
exec {sys.executable} "$@"
""")
    # WHEN setup runs again (from another directory)
    r = subprocess.run(["bash", str(root / "scripts" / "setup_env.sh")], cwd=tmp_path,
                       env={**os.environ, "PYTHON": str(py)}, capture_output=True,
                       text=True, timeout=60)
    # THEN it names the package to install, instead of "No module named pip" on every run
    want = f"python{sys.version_info[0]}.{sys.version_info[1]}-venv"
    assert r.returncode == 1, r.stderr
    assert f"apt install {want}" in r.stderr and "No module named pip" not in r.stderr, r.stderr


@pytest.mark.timeout(60)
def test_setup_env_on_an_old_python_names_the_version_needed(tmp_path: Path) -> None:
    root = _setup_root(tmp_path)
    py = _fake_python(tmp_path / "python3",
                      'case "$1" in --version) echo "Python 3.10.12"; exit 0;; esac\nexit 1')
    r = subprocess.run(["bash", str(root / "scripts" / "setup_env.sh")], cwd=tmp_path,
                       env={**os.environ, "PYTHON": str(py)}, capture_output=True,
                       text=True, timeout=30)
    assert r.returncode == 1
    assert "Python >= 3.11 required (found Python 3.10.12)" in r.stderr, r.stderr
    assert not (root / ".venv").exists()
