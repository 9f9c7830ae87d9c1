"""``payload run`` on the simulator as a subprocess for the ground-station tests: zenoh on a
free loopback port, MAVLink ``udpout`` to a ground station's free UDP port, real-time
pacing, the MCAP log in a temporary folder, and a clean SIGTERM stop that finalises it."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path
from typing import Any

from tests.gcs._procs import REPO, LineReader, wait_line

CONFIG = REPO / "configs" / "sim_day.toml"
ARMED_TIMEOUT_S = 60.0  # kernels from numba's cache + zenoh session; a cold cache is slower


def start_payload_run(vehicle: str, duration_s: float, log: Path, *, zenoh_port: int | None,
                      mavlink_port: int | None, seed: int = 1, extra: tuple[str, ...] = ()
                      ) -> tuple[subprocess.Popen[str], LineReader]:
    """``python -m payload run`` on ``configs/sim_day.toml`` (stdout+stderr merged)."""
    cmd = [sys.executable, "-m", "payload", "run", "--config", str(CONFIG),
           "--duration", str(duration_s), "--out", str(log), "--set", f"run.vehicle={vehicle}",
           "--set", f"sim.seed={seed}", "--set", "zenoh.frame_max_hz=10"]
    if zenoh_port is None:
        cmd += ["--set", "zenoh.enabled=false"]
    else:
        cmd += ["--set", f'zenoh.listen=["tcp/127.0.0.1:{zenoh_port}"]']
    if mavlink_port is None:
        cmd += ["--set", "mavlink.enabled=false"]
    else:
        cmd += ["--set", f"mavlink.connection=udpout:127.0.0.1:{mavlink_port}",
                "--set", "mavlink.system_id=1"]
    env = dict(os.environ, PYTHONPATH=str(REPO), PYTHONUNBUFFERED="1")
    proc = subprocess.Popen([*cmd, *extra], stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True, cwd=REPO, env=env, stdin=subprocess.DEVNULL)
    return proc, LineReader(proc)


def wait_armed(reader: LineReader, seen: list[str]) -> bool:
    return wait_line(reader, r"^armed", ARMED_TIMEOUT_S, seen) is not None


def terminate(proc: subprocess.Popen[str], timeout_s: float = 30.0) -> int:
    """SIGTERM (the payload finalises its log), SIGKILL if it does not stop in time."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            return proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            proc.kill()
    return proc.wait(10)


def read_log(log: Path, topics: list[str]) -> list[tuple[str, int, dict[str, Any]]]:
    """(topic, log_time ns, JSON body) of a finalised log, CRCs checked."""
    from mcap.reader import SeekingReader

    with open(log, "rb") as fh:
        reader = SeekingReader(fh, validate_crcs=True)
        return [(ch.topic, m.log_time, json.loads(m.data))
                for _s, ch, m in reader.iter_messages(topics=topics)]
