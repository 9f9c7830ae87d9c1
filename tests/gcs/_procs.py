"""Process helpers for the ground-station tests: MAVProxy with the module, payload
stand-ins, the ground app; text-line waits with deadlines."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from tests.publish._procs import LineReader, free_port

REPO = Path(__file__).resolve().parents[2]
HERE = Path(__file__).resolve().parent
MAVPROXY = Path(sys.executable).parent / "mavproxy.py"

__all__ = ["REPO", "LineReader", "free_port", "start_mavproxy", "start_py", "stop",
           "wait_json", "wait_line"]


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env.update(PYTHONPATH=str(REPO), PYTHONUNBUFFERED="1")
    return env


def start_py(script: str, *args: str, stdin: bool = False) -> tuple[subprocess.Popen[str],
                                                                     LineReader]:
    """Run ``tests/gcs/<script>`` (or a ``-m module``) with this interpreter."""
    cmd = [sys.executable, *(["-m", script[3:]] if script.startswith("-m ") else
                             [str(HERE / script)]), *args]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            cwd=REPO, env=_env(),
                            stdin=subprocess.PIPE if stdin else subprocess.DEVNULL)
    return proc, LineReader(proc)


def start_mavproxy(port: int, *extra: str, interactive: bool = True
                   ) -> tuple[subprocess.Popen[str], LineReader]:
    """A real MAVProxy listening on udpin:127.0.0.1:<port>, no default modules, no state,
    with ``uaspayload`` loaded; interactive = commands are written to its stdin."""
    cmd = [sys.executable, str(MAVPROXY), f"--master=udpin:127.0.0.1:{port}", "--nowait",
           "--no-state", "--default-modules=", "--cmd=module load uaspayload", *extra]
    if not interactive:
        cmd.append("--non-interactive")
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            cwd=REPO, env=_env(),
                            stdin=subprocess.PIPE if interactive else subprocess.DEVNULL)
    return proc, LineReader(proc)


def send(proc: subprocess.Popen[str], line: str) -> None:
    assert proc.stdin is not None
    proc.stdin.write(line + "\n")
    proc.stdin.flush()


def wait_line(reader: LineReader, pattern: str, timeout_s: float,
              seen: list[str] | None = None) -> re.Match[str] | None:
    """The first line matching ``pattern`` (regex search) within the time; every line read
    is appended to ``seen``."""
    deadline = time.monotonic() + timeout_s
    while (line := reader.next(deadline)) is not None:
        if seen is not None:
            seen.append(line.rstrip())
        m = re.search(pattern, line)
        if m:
            return m
    return None


def wait_json(reader: LineReader, pred: Any, timeout_s: float) -> dict[str, Any] | None:
    """The first JSON line for which ``pred`` holds (non-JSON lines skipped)."""
    deadline = time.monotonic() + timeout_s
    while (line := reader.next(deadline)) is not None:
        try:
            d = json.loads(line)
        except ValueError:
            continue
        if isinstance(d, dict) and pred(d):
            return d
    return None


def stop(*procs: subprocess.Popen[str]) -> None:
    for p in procs:
        if p.poll() is None:
            p.kill()
        p.wait(5)


__all__ += ["send"]
