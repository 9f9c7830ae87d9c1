"""Alert latency on loopback: intruder confirmed on board (the Alert is created and handed
to the publisher) to the alert shown on the ground, over two paths:

- zenoh: a ``ZenohPublisher`` process (tests/gcs/fleet_pub_process.py) -> ``gcs-ground``
  process; "shown" = the ground app has journaled it (fsync) and printed its event line,
  stamped when this script reads that line;
- MAVLink: a ``MavlinkCamera`` process (tests/gcs/mav_payload_process.py) -> a real
  MAVProxy with ``uaspayload``; "shown" = the module's ``PAYLOAD ALERT`` line, stamped when
  this script reads it.

``--source run``: a real ``payload run`` on the simulator (``configs/sim_day.toml``, real-time,
``--runs`` runs with seeds 1..N) publishes over zenoh to a ``gcs-ground`` process (which
listens; the payload connects to it, so no alert precedes the ground's session) and over
MAVLink to a real MAVProxy with ``uaspayload``. "Confirmed on board" = the payload prints
``ALERT [intruder_new] Intruder #N ...`` (printed before it is handed to the publishers),
stamped when this script's reader thread reads the line; "shown" = the ground's
``intruder_new`` event line for track N (whether its payload alert or its track list came
first) / MAVProxy's ``PAYLOAD ALERT`` line for #N, stamped the same way (the run's STATUSTEXT budget is raised above the alert rate, as in
the stand-in mode). For ground alerts
that came from the payload's alert message, the latency from the envelope's
``wall_time_ns`` (stamped on board when queued) is printed too.

All processes share this machine's clock (``time.time_ns``). Prints p50/p90/p99/max (ms)
per path and exits 1 when a p99 is 1 s or more, or alerts went missing::

    .venv/bin/python scripts/measure_alert_latency.py --alerts 100
    .venv/bin/python scripts/measure_alert_latency.py --source run --runs 5
"""

from __future__ import annotations

import argparse
import json
import os
import queue
import re
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from tests.gcs._procs import (  # noqa: E402 - after the path setup
    MAVPROXY,
    LineReader,
    free_port,
    start_mavproxy,
    start_py,
    stop,
    wait_json,
    wait_line,
)


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--alerts", type=int, default=100, help="alerts per path")
    ap.add_argument("--every-s", type=float, default=0.1, help="seconds between alerts")
    ap.add_argument("--path", choices=("both", "zenoh", "mavlink"), default="both")
    ap.add_argument("--source", choices=("standin", "run"), default="standin",
                    help="payload stand-in processes, or a real `payload run` (simulator)")
    ap.add_argument("--runs", type=int, default=3, help="--source run: runs (seeds 1..N)")
    ap.add_argument("--run-s", type=float, default=8.0, help="--source run: sim seconds")
    return ap.parse_args(argv)


def _pct(xs: list[float], q: float) -> float:
    s = sorted(xs)
    return s[min(len(s) - 1, max(0, round(q * (len(s) - 1))))]


def summary(name: str, lat_ms: list[float], expected: int) -> bool:
    if not lat_ms:
        print(f"{name:8s} no alert arrived (of {expected})")
        return False
    print(f"{name:8s} n={len(lat_ms)}/{expected}  p50={statistics.median(lat_ms):7.2f} ms  "
          f"p90={_pct(lat_ms, 0.9):7.2f} ms  p99={_pct(lat_ms, 0.99):7.2f} ms  "
          f"max={max(lat_ms):7.2f} ms")
    return len(lat_ms) == expected and _pct(lat_ms, 0.99) < 1000.0


def _created(reader: LineReader, into: dict[int, int], wait_s: float) -> None:
    """Drain the payload's ``alert`` lines (alert id -> creation wall ns)."""
    while (line := reader.next(time.monotonic() + wait_s)) is not None:
        try:
            e = json.loads(line)
        except ValueError:
            continue
        if isinstance(e, dict) and e.get("event") == "alert":
            into[int(e["alert_id"])] = int(e["created_ns"])


def measure_zenoh(n: int, every_s: float) -> list[float]:
    port = free_port()
    pub, pub_out = start_py("fleet_pub_process.py", "--port", str(port), "--vehicle", "lat",
                            "--alerts", str(n), "--alert-every-s", str(every_s),
                            "--alert-delay-s", "3", "--max-s", str(5 + n * every_s + 5))
    g = None
    try:
        if not wait_json(pub_out, lambda d: d.get("event") == "ready", 20):
            raise RuntimeError("zenoh publisher did not start")
        with tempfile.TemporaryDirectory() as tmp:
            g, g_out = start_py("-m gcs_plugin.ground.cli", "--connect",
                                f"tcp/127.0.0.1:{port}", "--journal", f"{tmp}/j.jsonl",
                                "--no-http", "--view", "off", "--events")
            created: dict[int, int] = {}
            shown: dict[int, int] = {}
            t_end = time.monotonic() + 10 + n * every_s
            while len(shown) < n and time.monotonic() < t_end:
                d = wait_json(g_out, lambda d: d.get("event") == "alert", 0.5)
                # the fleet stand-in's first alerts precede the ground: they come from the
                # payload's alert history ("late"), not the live path measured here
                if (d is not None and d["detail"].get("source") == "payload"
                        and not d["detail"].get("late")):
                    shown[int(d["detail"]["alert_id"])] = time.time_ns()
                _created(pub_out, created, 0.0)
            _created(pub_out, created, 0.5)
            return [(shown[k] - created[k]) / 1e6 for k in created if k in shown]
    finally:
        stop(pub, *([g] if g is not None else []))


def measure_mavlink(n: int, every_s: float) -> list[float]:
    port = free_port()
    mp, mp_out = start_mavproxy(port, interactive=False)
    pl = None
    try:
        if not wait_line(mp_out, r"Loaded module uaspayload", 20):
            raise RuntimeError("MAVProxy did not load uaspayload")
        # the STATUSTEXT budget is raised above the alert rate: this measures latency, not
        # the rate limiter (which drops, counted, rather than delays)
        pl, pl_out = start_py("mav_payload_process.py", "--port", str(port), "--alerts",
                              str(n), "--alert-every-s", str(every_s), "--alert-delay-s", "1.0",
                              "--rate-hz", str(2.0 / every_s), "--max-s",
                              str(3 + n * every_s + 3))
        created: dict[int, int] = {}
        shown: dict[int, int] = {}
        pat = re.compile(r"PAYLOAD ALERT \[\d+\] .*: Intruder #(\d+)")
        t_end = time.monotonic() + 8 + n * every_s
        while len(shown) < n and time.monotonic() < t_end:
            line = mp_out.next(time.monotonic() + 0.2)
            if line is not None and (m := pat.search(line)):
                shown[int(m.group(1))] = time.time_ns()
            _created(pl_out, created, 0.0)
        _created(pl_out, created, 0.5)
        return [(shown[k] - created[k]) / 1e6 for k in created if k in shown]
    finally:
        stop(*([pl] if pl is not None else []), mp)


class _Stamped:
    """A child's stdout lines, each stamped (``time.time_ns``) by a thread as it is read."""

    def __init__(self, proc: subprocess.Popen[str]) -> None:
        self.lines: queue.Queue[tuple[int, str]] = queue.Queue()
        threading.Thread(target=self._pump, args=(proc,), daemon=True).start()

    def _pump(self, proc: subprocess.Popen[str]) -> None:
        assert proc.stdout is not None
        for line in proc.stdout:
            self.lines.put((time.time_ns(), line.rstrip("\n")))

    def drain(self) -> list[tuple[int, str]]:
        out = []
        while True:
            try:
                out.append(self.lines.get_nowait())
            except queue.Empty:
                return out


def _spawn(cmd: list[str]) -> tuple[subprocess.Popen[str], _Stamped]:
    env = dict(os.environ, PYTHONPATH=str(REPO), PYTHONUNBUFFERED="1")
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            cwd=REPO, env=env, stdin=subprocess.DEVNULL)
    return proc, _Stamped(proc)


_CREATED = re.compile(r"^ALERT \[intruder_new\] Intruder #(\d+) ")
_MAV_SHOWN = re.compile(r"PAYLOAD ALERT \[\d+\] .*: Intruder #(\d+) ")


def measure_run(seed: int, run_s: float, into: dict[str, list[float]]) -> tuple[int, int]:
    """One ``payload run``: latencies appended to ``into`` per path; (alerts created,
    alerts shown on both paths)."""
    gport, mport = free_port(), free_port()
    procs: list[subprocess.Popen[str]] = []
    created: dict[int, int] = {}
    zen: dict[int, tuple[int, int | None]] = {}
    mav: dict[int, int] = {}
    try:
        with tempfile.TemporaryDirectory() as tmp:
            g, g_out = _spawn([sys.executable, "-m", "gcs_plugin.ground.cli", "--listen",
                               f"tcp/127.0.0.1:{gport}", "--journal", f"{tmp}/j.jsonl",
                               "--no-http", "--view", "off", "--events"])
            mp, mp_out = _spawn([sys.executable, str(MAVPROXY),
                                 f"--master=udpin:127.0.0.1:{mport}", "--nowait", "--no-state",
                                 "--default-modules=", "--cmd=module load uaspayload",
                                 "--non-interactive"])
            procs += [g, mp]
            ready = {"ground": False, "mavproxy": False}
            deadline = time.monotonic() + 30
            while not all(ready.values()) and time.monotonic() < deadline:
                ready["ground"] |= any('"event": "ready"' in ln for _t, ln in g_out.drain())
                ready["mavproxy"] |= any("Loaded module uaspayload" in ln
                                         for _t, ln in mp_out.drain())
                time.sleep(0.05)
            if not all(ready.values()):
                raise RuntimeError(f"ground side did not start: {ready}")
            pl, pl_out = _spawn([
                sys.executable, "-m", "payload", "run", "--config",
                str(REPO / "configs" / "sim_day.toml"), "--duration", str(run_s),
                "--out", f"{tmp}/run.mcap", "--set", "run.vehicle=lat", "--set",
                f"sim.seed={seed}", "--set", 'zenoh.listen=[]', "--set",
                f'zenoh.connect=["tcp/127.0.0.1:{gport}"]', "--set",
                f"mavlink.connection=udpout:127.0.0.1:{mport}", "--set", "mavlink.system_id=1",
                # as in the stand-in mode: STATUSTEXT budget above the alert rate (the sim's
                # track churn gives bursts of intruder alerts); this measures latency, not
                # the limiter, which drops (counted) rather than delays
                "--set", "mavlink.statustext_rate_hz=20", "--set", "mavlink.statustext_burst=50"])
            procs.append(pl)
            deadline = time.monotonic() + 60 + run_s
            while time.monotonic() < deadline:
                for t, ln in pl_out.drain():
                    if m := _CREATED.search(ln):
                        created.setdefault(int(m.group(1)), t)
                for t, ln in g_out.drain():
                    if ln.startswith("{"):
                        d = json.loads(ln)
                        if (d.get("event") == "alert" and d.get("rule") == "intruder_new"
                                and not d["detail"].get("late")):  # history: not live
                            zen.setdefault(int(d["subject"]),
                                           (t, d["detail"].get("source_wall_ns")))
                for t, ln in mp_out.drain():
                    if m := _MAV_SHOWN.search(ln):
                        mav.setdefault(int(m.group(1)), t)
                if pl.poll() is not None and created.keys() <= (zen.keys() & mav.keys()):
                    break
                time.sleep(0.005)
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
            p.wait(10)
    for tid, t0 in created.items():
        if tid in zen:
            into["zenoh"].append((zen[tid][0] - t0) / 1e6)
            if zen[tid][1] is not None:
                into["zenoh (envelope t)"].append((zen[tid][0] - zen[tid][1]) / 1e6)
        if tid in mav:
            into["mavlink"].append((mav[tid] - t0) / 1e6)
    return len(created), len(created.keys() & zen.keys() & mav.keys())


def main_run(args: argparse.Namespace) -> int:
    print(f"alert latency, `payload run` on the simulator, {args.runs} runs of {args.run_s} s,"
          " loopback")
    lat: dict[str, list[float]] = {"zenoh": [], "zenoh (envelope t)": [], "mavlink": []}
    n_created = n_both = 0
    for seed in range(1, args.runs + 1):
        c, b = measure_run(seed, args.run_s, lat)
        print(f"run seed={seed}: {c} intruder alerts on board, {b} shown on both paths")
        n_created += c
        n_both += b
    if n_created == 0:
        print("no intruder alert was raised on board")
        return 1
    ok = True
    for name in ("zenoh", "mavlink"):
        ok &= summary(name, lat[name], n_created)
    if lat["zenoh (envelope t)"]:
        summary("zenoh, from the envelope's wall_time_ns", lat["zenoh (envelope t)"],
                len(lat["zenoh (envelope t)"]))
    return 0 if ok else 1


def main(args: argparse.Namespace) -> int:
    if args.source == "run":
        return main_run(args)
    ok = True
    print(f"alert latency, {args.alerts} alerts every {args.every_s} s, loopback")
    if args.path in ("both", "zenoh"):
        ok &= summary("zenoh", measure_zenoh(args.alerts, args.every_s), args.alerts)
    if args.path in ("both", "mavlink"):
        ok &= summary("mavlink", measure_mavlink(args.alerts, args.every_s), args.alerts)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main(parse_args()))
