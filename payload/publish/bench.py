"""Publish latency on loopback: enqueue (``publish_*`` call) to receipt by a zenoh
subscriber in another process (``listen.py``), for track lists, detections and event frames
at a steady rate. Also the loop-side cost of each ``publish_*`` call and of rendering a frame.

    .venv/bin/python -m payload.publish.bench [--duration-s 4]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from payload._net import free_local_port
from payload.config.schema import FrameConfig, ZenohConfig
from payload.detection import Detection
from payload.events import EventBatch, Sensor, make_events
from payload.frames import EventFrameRenderer
from payload.publish.messages import Health
from payload.publish.zenoh_pub import ZenohPublisher
from payload.track import Track, TrackStatus

_LISTEN = Path(__file__).with_name("listen.py")
_COV = tuple(tuple(float(i == j) for j in range(4)) for i in range(4))


def _pct(v: list[float], q: float, nd: int = 3) -> float | None:
    return round(float(np.percentile(v, q)), nd) if v else None


def _run(rate_hz: float, duration_s: float, n_tracks: int, frames: bool,
         ev_per_frame: int) -> dict[str, Any]:
    port = free_local_port()
    vehicle = "bench"
    cfg = ZenohConfig(listen=(f"tcp/127.0.0.1:{port}",), frame_max_hz=1000.0)
    sensor = Sensor(346, 260, "davis346")
    renderer = EventFrameRenderer(FrameConfig(period_us=int(1e6 / rate_hz)), sensor)
    rng = np.random.default_rng(0)
    listener = subprocess.Popen(
        [sys.executable, str(_LISTEN), "--connect", f"tcp/127.0.0.1:{port}", "--vehicle",
         vehicle, "--duration", str(duration_s + 3.0)], stdout=subprocess.PIPE, text=True)
    stdout = listener.stdout
    assert stdout is not None
    lines: list[str] = []
    # drain the pipe as it fills: a blocked listener would delay its own receipts
    reader = threading.Thread(target=lambda: lines.extend(iter(stdout.readline, "")),
                              daemon=True)
    call_us: dict[str, list[float]] = {"tracks": [], "detections": [], "frames": []}
    render_ms: list[float] = []
    with ZenohPublisher(cfg, vehicle, handle_sigterm=False) as pub:
        stdout.readline()  # "ready"
        reader.start()
        time.sleep(1.0)  # link establishment before the clock starts
        period_s = 1.0 / rate_hz
        period_us = int(1e6 / rate_hz)
        n = int(duration_s * rate_hz)
        t_next = time.perf_counter()
        for k in range(n):
            t_us = k * period_us
            tracks = [Track(i + 1, t_us, (10.0 * i, 20.0, 1.0, 0.0), _COV,  # type: ignore[arg-type]
                            (10.0 * i, 15.0, 10.0 * i + 8, 25.0), TrackStatus.CONFIRMED, 9, t_us)
                      for i in range(n_tracks)]
            dets = [Detection(t_us, tr.box_px, tr.position_px, 50, 3, 0.5) for tr in tracks]
            t0 = time.perf_counter_ns()
            pub.publish_tracks(t_us, tracks)
            t1 = time.perf_counter_ns()
            pub.publish_detections(t_us, dets)
            t2 = time.perf_counter_ns()
            call_us["tracks"].append((t1 - t0) / 1e3)
            call_us["detections"].append((t2 - t1) / 1e3)
            if frames:
                ev = make_events(np.sort(rng.integers(t_us, t_us + period_us, ev_per_frame)),
                                 rng.integers(0, 346, ev_per_frame),
                                 rng.integers(0, 260, ev_per_frame),
                                 rng.integers(0, 2, ev_per_frame))
                r0 = time.perf_counter_ns()
                out = renderer.process(EventBatch(ev, sensor, t_us, t_us + period_us), tracks)
                render_ms.append((time.perf_counter_ns() - r0) / 1e6)
                for f in out:
                    f0 = time.perf_counter_ns()
                    pub.publish_frame(f)
                    call_us["frames"].append((time.perf_counter_ns() - f0) / 1e3)
            if k % max(1, int(rate_hz)) == 0:
                pub.publish_health(Health(t_us, 2e6, 0.0, "open", "none",
                                          (pub.stats.snapshot(),)))
            t_next += period_s
            time.sleep(max(0.0, t_next - time.perf_counter()))
        time.sleep(0.5)
        stats = pub.stats.snapshot()
    listener.wait(timeout=duration_s + 10)
    reader.join(5)
    lat_ms: dict[str, list[float]] = {}
    for line in lines:
        d = json.loads(line)
        if d["event"] == "sample":
            kind = d["key"].rsplit("/", 1)[1]
            lat_ms.setdefault(kind, []).append((d["recv_ns"] - d["message"]["wall_time_ns"]) / 1e6)
    row: dict[str, Any] = {"rate_hz": rate_hz, "duration_s": duration_s, "n_tracks": n_tracks,
                           "frames": frames, "dropped": stats["dropped"]}
    for kind in ("tracks", "detections", "frames"):
        v = lat_ms.get(kind, [])
        # track and detection lists are coalesced (zenoh.lists_max_hz, newest wins): the
        # latencies are of the lists that went out; the replaced ones are counted here
        row[f"{kind}_published"] = len(call_us[kind])
        row[f"{kind}_coalesced"] = int(stats["gauges"].get(f"coalesced_{kind}", 0))
        row[f"{kind}_received"] = len(v)
        row[f"{kind}_latency_p50_ms"] = _pct(v, 50)
        row[f"{kind}_latency_p99_ms"] = _pct(v, 99)
        row[f"{kind}_call_p99_us"] = _pct(call_us[kind], 99, 1)
    row["render_frame_p50_ms"] = _pct(render_ms, 50)
    row["render_frame_p99_ms"] = _pct(render_ms, 99)
    return row


def bench_publish(duration_s: float = 4.0, n_tracks: int = 5,
                  ev_per_frame: int = 66_000) -> list[dict[str, Any]]:
    """Latency rows: 30 Hz tracks + detections + frames (2 Mev/s worth of events per frame),
    30 Hz without frames, and 300 Hz track lists (stress)."""
    return [
        _run(30.0, duration_s, n_tracks, True, ev_per_frame),
        _run(30.0, duration_s, n_tracks, False, ev_per_frame),
        _run(300.0, duration_s, n_tracks, False, ev_per_frame),
    ]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m payload.publish.bench",
                                 description="zenoh publish latency on loopback")
    ap.add_argument("--duration-s", type=float, default=4.0, help="seconds per case")
    args = ap.parse_args(argv)
    for r in bench_publish(args.duration_s):
        print(json.dumps(r), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
