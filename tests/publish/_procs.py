"""Helpers for the cross-process zenoh tests: free loopback ports, line readers with time
limits, the two scripts (payload stand-in and plain listener), and a small fake frame."""

from __future__ import annotations

import json
import queue
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[2]
PUB_SCRIPT = REPO / "tests" / "publish" / "zenoh_pub_process.py"
LISTEN_SCRIPT = REPO / "payload" / "publish" / "listen.py"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class LineReader:
    """Reads a child's stdout lines in a thread so the test can wait with a deadline."""

    def __init__(self, proc: subprocess.Popen[str]) -> None:
        self.proc = proc
        self.lines: queue.Queue[str] = queue.Queue()
        threading.Thread(target=self._pump, daemon=True).start()

    def _pump(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.lines.put(line)

    def next(self, deadline: float) -> str | None:
        try:
            return self.lines.get(timeout=max(0.0, deadline - time.monotonic()))
        except queue.Empty:
            return None

    def json_until(self, pred: Any, timeout_s: float) -> list[dict[str, Any]]:
        """Parsed lines until ``pred(line)`` is true (included) or the time is up."""
        deadline = time.monotonic() + timeout_s
        out = []
        while (line := self.next(deadline)) is not None:
            d = json.loads(line)
            out.append(d)
            if pred(d):
                break
        return out


def start_publisher(port: int, vehicle: str, max_s: float = 30.0, *, ros2: bool = False
                    ) -> subprocess.Popen[str]:
    proc = subprocess.Popen([sys.executable, str(PUB_SCRIPT), "--port", str(port),
                             "--vehicle", vehicle, "--max-s", str(max_s)]
                            + (["--ros2"] if ros2 else []),
                            stdout=subprocess.PIPE, text=True, cwd=REPO,
                            env={"PYTHONPATH": str(REPO), "PATH": "/usr/bin:/bin"})
    assert proc.stdout is not None
    line = proc.stdout.readline()  # blocks until the session is up (or the child died)
    assert line.strip() == "READY", f"publisher did not start: {line!r}"
    return proc


def start_listener(port: int, vehicle: str, gets: tuple[str, ...] = (),
                   duration_s: float = 20.0) -> tuple[subprocess.Popen[str], LineReader]:
    args = [sys.executable, str(LISTEN_SCRIPT), "--connect", f"tcp/127.0.0.1:{port}",
            "--vehicle", vehicle, "--duration", str(duration_s)]
    for g in gets:
        args += ["--get", g]
    proc = subprocess.Popen(args, stdout=subprocess.PIPE, text=True, cwd=REPO)
    return proc, LineReader(proc)


def fake_frame(i: int) -> Any:
    """A 4x4 event frame ``i`` spanning 10 µs, with bytes that stand for its JPEG."""
    import numpy as np

    from payload.frames.renderer import Frame  # cv2: only for the tests that publish frames

    img = np.zeros((4, 4, 3), np.uint8)
    return Frame(i * 10, i * 10 + 10, img, img, b"\xff\xd8 fake", 0, 0, ())
