#!/usr/bin/env python3
"""Soak benchmark: resident memory of the payload and the ground station over a long flight.

    .venv/bin/python scripts/bench_soak.py [--config configs/sim_day.toml] [--duration-s 600]
        [--set key=value ...] [--json]

Runs ``payload run`` (fast pacing, every sink on: MCAP log with raw events, zenoh on a free
loopback port, MAVLink udpout to a socket this script drains) with ``gcs-ground`` connected
over zenoh, as separate processes like on the vehicle and the ground. The payload's memory is
read from its own log (``rss_mb`` of the loop's ``/stats`` record, 1 Hz of stream time; from
``/proc`` every second of wall time when the recorder is off), the ground's from ``/proc``,
and each process's own peak (``VmHWM``) from ``/proc`` as it runs (the payload's last
second is not seen); the largest of the payload and its children (the simulator's process)
is given apart. Prints both at the start, quartiles and
end, and the growth over the second half as a least squares slope in MB per hour (of stream
for the payload's log, of wall time for ``/proc`` samples): a
leak shows as a slope that stays positive however long the run; a queue or cache filling up
settles in the first half. No threshold: figures for the closing note and README.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from payload._memory import peak_rss_bytes, rss_mb
from payload._net import free_local_port
from payload.recording.reader import LogReader

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--config", default=str(ROOT / "configs" / "sim_day.toml"))
    p.add_argument("--duration-s", type=float, default=600.0, help="seconds of stream")
    p.add_argument("--set", action="append", default=[], dest="overrides",
                   help="payload config override (repeatable)")
    p.add_argument("--no-ground", action="store_true", help="payload only")
    p.add_argument("--json", action="store_true", help="one JSON object instead of text")
    return p.parse_args(argv)


def growth_mb_per_h(t_s: np.ndarray, rss: np.ndarray) -> float:
    """Least-squares slope of the second half of the samples, in MB per hour."""
    half = len(t_s) // 2
    t, r = t_s[half:], rss[half:]
    if len(t) < 3 or float(t[-1] - t[0]) <= 0:
        return float("nan")
    return float(np.polyfit(t, r, 1)[0] * 3600.0)


def profile(t_s: np.ndarray, rss: np.ndarray, peak_mb: float | None) -> dict[str, Any]:
    """Start, quartiles, end, peak and second-half growth of one RSS series."""
    if len(rss) == 0:
        return {"samples": 0}
    q = {f"at_{p}pct": round(float(rss[min(len(rss) - 1, len(rss) * p // 100)]), 1)
         for p in (25, 50, 75)}
    return {"samples": len(rss), "span_s": round(float(t_s[-1] - t_s[0]), 1),
            "start": round(float(rss[0]), 1), **q, "end": round(float(rss[-1]), 1),
            "max_sampled": round(float(rss.max()), 1),
            "peak": None if peak_mb is None else round(peak_mb, 1),
            "growth_mb_per_h": round(growth_mb_per_h(t_s, rss), 1)}


def _drain_udp(sock: socket.socket, stop: threading.Event, counts: dict[str, int]) -> None:
    sock.settimeout(0.2)
    while not stop.is_set():
        try:
            data = sock.recv(65536)
        except TimeoutError:
            continue
        except OSError:
            return
        counts["datagrams"] += 1
        counts["bytes"] += len(data)


def _payload_series(log: Path) -> tuple[np.ndarray, np.ndarray]:
    """``(stream s, rss MB)`` of the loop's ``/stats`` records (all rotated parts)."""
    ts, rs = [], []
    for rec in LogReader(log).iter_stats():  # follows the rotated parts
        loop = next((s for s in rec["stages"] if s.get("stage") == "loop"), None)
        if loop is not None and loop.get("rss_mb") is not None:
            ts.append(rec["t_us"] / 1e6)
            rs.append(loop["rss_mb"])
    order = np.argsort(ts, kind="stable")
    return np.asarray(ts)[order], np.asarray(rs, float)[order]


def run_soak(args: argparse.Namespace, tmp: Path) -> dict[str, Any]:
    zport, mport = free_local_port("tcp"), free_local_port("udp")
    endpoint = f"tcp/127.0.0.1:{zport}"
    udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    udp.bind(("127.0.0.1", mport))
    stop, counts = threading.Event(), {"datagrams": 0, "bytes": 0}
    drain = threading.Thread(target=_drain_udp, args=(udp, stop, counts), daemon=True)
    drain.start()
    log = tmp / "soak.mcap"
    cmd = [str(BIN / "payload"), "run", "--config", args.config,
           "--duration", str(args.duration_s), "--out", str(log),
           "--set", f"sim.duration_s={args.duration_s}", "--set", "source.pacing=fast",
           "--set", f'zenoh.listen=["{endpoint}"]', "--set", "mavlink.enabled=true",
           "--set", f"mavlink.connection=udpout:127.0.0.1:{mport}",
           "--set", "mavlink.system_id=1", "--set", "mavlink.stream_at_start=true"]
    for o in args.overrides:
        cmd += ["--set", o]
    payload = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    ground = None
    g_t: list[float] = []
    g_r: list[float] = []
    w_t: list[float] = []  # the payload from /proc too: its log has none without a recorder
    w_r: list[float] = []
    # the payload's own peak (VmHWM), read as it runs: the kernel's figure at exit
    # (RUSAGE_CHILDREN) is the largest of the payload and every child it reaped, the
    # simulator's process (texture set-up) among them
    p_own_peak: int | None = None
    wall0 = time.monotonic()
    try:
        if not args.no_ground:
            ground = subprocess.Popen(
                [str(BIN / "gcs-ground"), "--connect", endpoint, "--no-http", "--view", "off",
                 "--journal", str(tmp / "alerts.jsonl"), "--events"],
                stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        while payload.poll() is None:
            r = rss_mb(payload.pid)
            if r is not None:
                w_t.append(time.monotonic() - wall0)
                w_r.append(r)
            hwm = peak_rss_bytes(payload.pid)
            if hwm is not None:
                p_own_peak = max(p_own_peak or 0, hwm)
            if ground is not None:
                r = rss_mb(ground.pid)
                if r is not None:
                    g_t.append(time.monotonic() - wall0)
                    g_r.append(r)
            time.sleep(1.0)
        wall_s = time.monotonic() - wall0
        out = payload.stdout.read() if payload.stdout else ""
        # the only child waited for so far: the largest of the payload and its own children
        tree_peak = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
        p_peak = None if p_own_peak is None else p_own_peak / 2**20
    finally:
        if payload.poll() is None:
            payload.kill()
        g_peak = None
        if ground is not None:
            peak_b = peak_rss_bytes(ground.pid)
            g_peak = None if peak_b is None else peak_b / 2**20
            ground.terminate()
            try:
                ground.wait(10)
            except subprocess.TimeoutExpired:
                ground.kill()
                ground.wait()
        stop.set()
        udp.close()
    if payload.returncode != 0:
        raise SystemExit(f"payload run failed (rc {payload.returncode}):\n{out[-3000:]}")
    size_mb = sum(p.stat().st_size for p in tmp.glob("soak*.mcap")) / 2**20
    if log.exists():
        p_t, p_r, p_unit = *_payload_series(log), "stream"
    else:  # recorder off: wall-time samples
        p_t, p_r, p_unit = np.asarray(w_t), np.asarray(w_r), "wall"
    result: dict[str, Any] = {
        "config": args.config, "overrides": args.overrides, "stream_s": args.duration_s,
        "wall_s": round(wall_s, 1), "log_mb": round(size_mb, 1),
        "mavlink_datagrams": counts["datagrams"],
        "payload_rss_mb": profile(p_t, p_r, p_peak) | {"time": p_unit},
        "payload_and_children_peak_mb": round(tree_peak, 1)}
    if ground is not None:
        result["ground_rss_mb"] = profile(np.asarray(g_t), np.asarray(g_r), g_peak) | {
            "time": "wall"}
    return result


def _line(name: str, unit: str, p: dict[str, Any]) -> str:
    if not p.get("samples"):
        return f"{name:8s} no samples"
    return (f"{name:8s} RSS MB start {p['start']}, 25% {p['at_25pct']}, 50% {p['at_50pct']}, "
            f"75% {p['at_75pct']}, end {p['end']}; peak {p['peak']}; second-half growth "
            f"{p['growth_mb_per_h']:+.1f} MB per {unit} hour ({p['samples']} samples)")


def main(args: argparse.Namespace) -> int:
    with tempfile.TemporaryDirectory(prefix="soak-") as d:
        res = run_soak(args, Path(d))
    if args.json:
        print(json.dumps(res))
        return 0
    print(f"soak: {res['config']} {' '.join(res['overrides'])}: {res['stream_s']:.0f} s of "
          f"stream in {res['wall_s']:.0f} s wall, log {res['log_mb']:.0f} MB, "
          f"{res['mavlink_datagrams']} MAVLink datagrams")
    print(_line("payload", res["payload_rss_mb"]["time"], res["payload_rss_mb"]))
    print(f"payload and its children (simulator process): peak "
          f"{res['payload_and_children_peak_mb']} MB")
    if "ground_rss_mb" in res:
        print(_line("ground", "wall", res["ground_rss_mb"]))
    return 0


if __name__ == "__main__":
    os.environ.setdefault("PYTHONDONTWRITEBYTECODE", "1")
    sys.exit(main(parse_args()))
