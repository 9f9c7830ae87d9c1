"""Alert latency on loopback: intruder confirmed on board (the Alert is created and handed
to the publisher) to the alert shown on the ground, over two paths:

- zenoh: a ``ZenohPublisher`` process (tests/gcs/fleet_pub_process.py) -> ``gcs-ground``
  process; "shown" = the ground app has journaled it (fsync) and printed its event line,
  stamped when this script reads that line;
- MAVLink: a ``MavlinkCamera`` process (tests/gcs/mav_payload_process.py) -> a real
  MAVProxy with ``uaspayload``; "shown" = the module's ``PAYLOAD ALERT`` line, stamped when
  this script reads it.

All processes share this machine's clock (``time.time_ns``). Prints p50/p90/p99/max (ms)
per path and exits 1 when a p99 is 1 s or more, or alerts went missing::

    .venv/bin/python scripts/measure_alert_latency.py --alerts 100
"""

from __future__ import annotations

import argparse
import json
import re
import statistics
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from tests.gcs._procs import (  # noqa: E402 - after the path setup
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
                if d is not None and d["detail"].get("source") == "payload":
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


def main(args: argparse.Namespace) -> int:
    ok = True
    print(f"alert latency, {args.alerts} alerts every {args.every_s} s, loopback")
    if args.path in ("both", "zenoh"):
        ok &= summary("zenoh", measure_zenoh(args.alerts, args.every_s), args.alerts)
    if args.path in ("both", "mavlink"):
        ok &= summary("mavlink", measure_mavlink(args.alerts, args.every_s), args.alerts)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main(parse_args()))
