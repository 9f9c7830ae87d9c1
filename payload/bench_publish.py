"""Publishing figures (``payload bench``, sections ``publish_latency`` and ``publish_cost``).

Both run the real run-loop path (:class:`payload.runner.Delivery`: pipeline -> log -> sinks)
on the simulator's streams of :mod:`payload.bench_pipeline`, re-timed to a wanted rate (day
patrol at 346x260, time-compressed: ``dense_stream``).

- ``publish_latency``: real-time pacing at 2 Mev/s and at the 12 Mev/s sensor peak, log on
  (raw events), zenoh on a loopback port and the MAVLink camera on loopback UDP. Latency of a
  package = wall time from the moment a live sensor would have delivered its last event
  (``Pacer.due_wall(t_end_us)``) to (a) receipt by a zenoh subscriber in this process (its
  detection list: one message per package, or per ``zenoh.lists_max_hz`` slot with the
  replaced lists counted as ``zenoh_coalesced``) and (b) the MAVLink thread's send of a
  CAMERA_TRACKING_IMAGE_STATUS carrying the newest package (streamed at the 10 ms minimum
  interval, so up to 10 ms of it is the wait for the next slot).
  The first ``WARMUP_S`` of stream are run but left out of the percentiles (start-up: the
  zenoh link, first wake-ups of every thread); then ``MEASURE_S`` (10 s) at 2 Mev/s, so its
  p99 rests on ~30 packages instead of ~10. Beside the figures each row gives what the
  machine did meanwhile: ``loop_cpu_s`` / ``loop_runqueue_s`` (the loop thread's run time and
  its time runnable but waiting for a core, Linux schedstat), ``system_busy`` (fraction of
  all cores busy, any process) and ``canary_*``: a separate, nearly idle process sleeping
  2 ms at a time counts its wake-ups late by more than 10 / 30 ms: pauses no code of ours
  can cause or avoid (the cores taken by others, or the virtual machine descheduled).
- ``publish_cost``: as fast as possible on the 12 Mev/s stream, whole-pipeline Mev/s with
  logging of raw events off/on and publishing (zenoh, MAVLink, frames, alert rules) off/on,
  and the throughput lost to them (target: at most 20 %), by the median and by the best of
  ``REPEATS`` interleaved repeats (every repeat's figure is printed too). Every
  configuration runs the same packages: packaging fixed at the span the closed loop settles
  at on this stream (``packaging.fixed_floor_max_us``, 8 ms). The closed loop itself
  settles at different spans from run to run: its package count on the 18 M events was
  ~196 or ~470 (a start-up without a cost fit, before ``packaging.fit_dither``) and is
  now spread over 230-660 from run to run (2026-12-12, four benches), which would bury
  the sinks' cost in the packaging's own variation.
  The rows with ``packaging = closed_loop`` run the default packaging (bare, and log +
  publish) with the packages of each run, to show it. Rows give the CPU each thread spent
  per event (of the median run)
  (``cpu_ns_per_event``: loop, recorder, frames, zenoh sender, MAVLink; Linux only; the
  recorder and frame threads finish their queues and count that too). On a machine whose
  other core is taken by other work, the sinks' CPU comes straight off the loop's
  throughput: ``cpu_cost_vs_bare_pct`` is that cost (1 - bare CPU / this row's CPU, all
  threads), steadier than the wall-time figure when other processes come and go; with a
  free core only the ``loop`` figure (and the GIL the sinks hold) does.
- ``publish_writer``: the raw-event writer alone on the 12 Mev/s stream (default
  compression): Mev/s to a finished file, its own ns/event (wall time busy, and CPU time of
  its thread) and MB/s of encoded events, file bytes/event.

Figures are printed, never asserted; this machine's cores are shared.
"""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import zenoh

from payload._net import free_local_port
from payload.bench_pipeline import PEAK_MEV_S, Stream, dense_stream, sim_stream
from payload.config import PayloadConfig, config_to_json
from payload.config.schema import Pacing, PackagingMode
from payload.pipeline import build_pipeline
from payload.publish.messages import Kind
from payload.recording._event_codec import encoded_size
from payload.recording.writer import McapRecorder
from payload.records import Lighting, MotionLevel, RecordingInfo
from payload.runner import Delivery, RunSummary, freeze_heap
from payload.sinks import Sinks
from payload.sources.pacing import Pacer
from payload.warmup import warm_up

Rows = list[dict[str, Any]]
REPEATS = 5  # interleaved repeats of each publish_cost configuration (best kept)
REPEATS_QUICK = 2
WARMUP_S = 2.0  # stream seconds run before the latency percentiles start
MEASURE_S = {2.0: 10.0, PEAK_MEV_S: 3.0}  # measured stream seconds per rate (memory bound)

_CANARY = '''
import sys, time, json
late = []
t_end = time.monotonic() + float(sys.argv[1])
while time.monotonic() < t_end:
    t0 = time.monotonic()
    time.sleep(0.002)
    late.append(time.monotonic() - t0 - 0.002)
s = float(sys.argv[1])
print(json.dumps({"canary_late_gt_10ms_per_s": round(sum(x > 0.01 for x in late) / s, 2),
                  "canary_late_gt_30ms_per_s": round(sum(x > 0.03 for x in late) / s, 2),
                  "canary_late_max_ms": round(max(late, default=0.0) * 1e3, 1)}))
'''


class _Machine:
    """What the machine did during a run: the loop thread's run and run-queue time
    (``/proc/self/task/<tid>/schedstat``), the busy fraction of all cores (``/proc/stat``)
    and the late wake-ups of an idle canary process. Linux only; empty elsewhere."""

    def __init__(self, seconds: float) -> None:
        self._tid = threading.get_native_id()
        self._t0 = self._schedstat()
        self._sys0 = self._busy()
        self._canary: subprocess.Popen[str] | None = None
        try:
            self._canary = subprocess.Popen([sys.executable, "-c", _CANARY, str(seconds)],
                                            stdout=subprocess.PIPE, text=True)
        except OSError:
            pass

    def _schedstat(self) -> tuple[int, int] | None:
        try:
            with open(f"/proc/self/task/{self._tid}/schedstat") as f:
                run, wait, _ = f.read().split()
            return int(run), int(wait)
        except (OSError, ValueError):
            return None

    @staticmethod
    def _busy() -> tuple[int, int] | None:
        try:
            with open("/proc/stat") as f:
                v = [int(x) for x in f.readline().split()[1:]]
            return sum(v) - v[3] - v[4], sum(v)  # busy = all but idle and iowait
        except (OSError, ValueError, IndexError):
            return None

    def finish(self) -> dict[str, Any]:
        out: dict[str, Any] = {}
        t1, sys1 = self._schedstat(), self._busy()
        if self._t0 is not None and t1 is not None:
            out["loop_cpu_s"] = round((t1[0] - self._t0[0]) / 1e9, 2)
            out["loop_runqueue_s"] = round((t1[1] - self._t0[1]) / 1e9, 2)
        if self._sys0 is not None and sys1 is not None and sys1[1] > self._sys0[1]:
            out["system_busy"] = round((sys1[0] - self._sys0[0]) / (sys1[1] - self._sys0[1]),
                                       2)
        if self._canary is not None:
            try:
                text, _ = self._canary.communicate(timeout=30)
                out |= json.loads(text)
            except (subprocess.TimeoutExpired, ValueError):
                self._canary.kill()
                self._canary.wait()
        return out


def _config(log: bool, publish: bool, pacing: Pacing,
            fixed_span_us: int | None = None) -> PayloadConfig:
    """The benchmark's configuration; ``fixed_span_us`` pins the packaging to that span."""
    c = PayloadConfig()
    packaging = c.packaging if fixed_span_us is None else dataclasses.replace(
        c.packaging, mode=PackagingMode.FIXED, fixed_span_us=fixed_span_us)
    return dataclasses.replace(
        c,
        packaging=packaging,
        source=dataclasses.replace(c.source, pacing=pacing),
        recorder=dataclasses.replace(c.recorder, enabled=log, record_events=log),
        zenoh=dataclasses.replace(c.zenoh, enabled=publish,
                                  listen=(f"tcp/127.0.0.1:{free_local_port('tcp')}",)),
        mavlink=dataclasses.replace(c.mavlink, enabled=publish, system_id=1,
                                    connection=f"udpout:127.0.0.1:{free_local_port('udp')}",
                                    stream_at_start=True, image_status_interval_s=0.01),
        frames=dataclasses.replace(c.frames, enabled=publish),
    )


def _info(stream: Stream) -> RecordingInfo:
    return RecordingInfo("sim", stream.sensor.name, stream.sensor.width_px,
                         stream.sensor.height_px, Lighting.DAY, MotionLevel.PATROL)


class _Probe:
    """Receipt times of zenoh detection lists and MAVLink image-status sends, as latency from
    the due wall time of the package they carry."""

    def __init__(self, pacer: Pacer, t_measure_us: int = 0) -> None:
        self.pacer = pacer
        self.t_measure_us = t_measure_us  # packages ending before this are start-up
        self.lock = threading.Lock()
        self.zenoh_s: list[float] = []
        self.mavlink_s: list[float] = []
        self.latest_t_us: int | None = None
        self._mav_done: int | None = None

    def on_zenoh(self, s: zenoh.Sample) -> None:
        now = time.monotonic()
        t_us = int(json.loads(s.payload.to_bytes())["t_us"])
        due = self.pacer.due_wall(t_us)
        if due is not None and t_us >= self.t_measure_us:
            with self.lock:
                self.zenoh_s.append(now - due)

    def on_mavlink(self, direction: str, msg: dict[str, Any]) -> None:
        if direction != "out" or msg.get("mavpackettype") != "CAMERA_TRACKING_IMAGE_STATUS":
            return
        now = time.monotonic()
        with self.lock:
            t = self.latest_t_us
            if t is None or t == self._mav_done:
                return  # no new package since the last send
            self._mav_done = t
        due = self.pacer.due_wall(t)
        if due is not None and t >= self.t_measure_us:
            with self.lock:
                self.mavlink_s.append(now - due)


_THREAD_GROUPS = {"MainThread": "loop", "mcap-recorder": "recorder", "frame-worker": "frames",
                  "zenoh-sender": "zenoh", "mavlink": "mavlink"}


def _thread_cpu_s() -> dict[str, float]:
    """CPU seconds (user + system) of this process's Python threads by role (Linux
    ``/proc``; empty elsewhere). zenoh's own native threads are not Python threads and are
    left out."""
    names = {t.native_id: t.name for t in threading.enumerate()}
    out: dict[str, float] = {}
    try:
        tids = os.listdir("/proc/self/task")
    except OSError:
        return out
    tick = os.sysconf("SC_CLK_TCK")
    for tid in tids:
        role = _THREAD_GROUPS.get(names.get(int(tid), ""))
        if role is None:
            continue
        try:
            with open(f"/proc/self/task/{tid}/stat") as f:
                fields = f.read().rsplit(")", 1)[1].split()
        except OSError:
            continue
        out[role] = out.get(role, 0.0) + (int(fields[11]) + int(fields[12])) / tick
    return out


def _pct(values_s: list[float], prefix: str) -> dict[str, Any]:
    if not values_s:
        return {f"{prefix}_n": 0}
    p = np.percentile(np.asarray(values_s) * 1e3, [50, 99])
    return {f"{prefix}_n": len(values_s), f"{prefix}_p50_ms": round(float(p[0]), 2),
            f"{prefix}_p99_ms": round(float(p[1]), 2)}


def _run(stream: Stream, cfg: PayloadConfig, tmp: Path, probe: bool,
         warmup_s: float = 0.0) -> dict[str, Any]:
    info = _info(stream)
    t_measure_us = stream.batches[0].t_begin_us + int(warmup_s * 1e6)
    pipe = build_pipeline(cfg, stream.sensor, info)
    rec = (McapRecorder(tmp / "bench.mcap", cfg.recorder, stream.sensor, info, "",
                        config_to_json(cfg)) if cfg.recorder.enabled else None)
    sinks = Sinks(cfg, stream.sensor, info, rec, config_to_json(cfg))
    pacer = Pacer(cfg.source.pacing, cfg.source.speed)
    pr = _Probe(pacer, t_measure_us)
    session = None
    closed = False
    try:
        sinks.start()
        if probe and sinks.zenoh is not None:
            conf = zenoh.Config()
            conf.insert_json5("mode", '"peer"')
            conf.insert_json5("connect/endpoints", json.dumps(list(cfg.zenoh.listen)))
            conf.insert_json5("listen/endpoints", "[]")
            conf.insert_json5("scouting/multicast/enabled", "false")
            session = zenoh.open(conf)
            session.declare_subscriber(sinks.zenoh.keys[Kind.DETECTIONS], pr.on_zenoh)
            time.sleep(0.5)  # link up before the stream starts
        if probe and sinks.mavlink is not None:
            sinks.mavlink.on_message = pr.on_mavlink
        summary = RunSummary(log_path=None, info=info)
        delivery = Delivery(pipe, sinks, rec, pacer, cfg.recorder.stats_period_s, summary)
        freeze_heap()  # as payload run does once armed
        machine = _Machine(stream.span_us / 1e6) if probe else None
        cpu0 = _thread_cpu_s()
        t0 = time.perf_counter()
        warm = True  # package latencies of the start-up, left out
        for b in pacer.pace(stream.batches):
            if warm and b.t_begin_us >= t_measure_us:
                delivery.latency.reset()
                warm = False
            delivery.before_feed(b)
            results = pipe.feed(b)
            delivery.deliver(results)
            if results:
                with pr.lock:
                    pr.latest_t_us = results[-1].package.t_end_us
        delivery.deliver(pipe.flush())
        wall_s = time.perf_counter() - t0
        cpu = {k: v - cpu0.get(k, 0.0) for k, v in _thread_cpu_s().items()}
        env = machine.finish() if machine is not None else {}
        # The frames' and the log's queues are part of the run's work: both threads finish
        # them and stamp their own CPU time as they end (frames first: its last frames go to
        # the log). Their start-up before cpu0 is idle waiting.
        if sinks.frame_worker is not None:
            sinks.frame_worker.close()
            cpu["frames"] = sinks.frame_worker.thread_cpu_s or 0.0
        if rec is not None and not probe:  # (probe: the messages still to come are logged)
            sinks.close()  # first: the MAVLink thread logs what it sends
            closed = True
            rec.close()
            cpu["recorder"] = rec.thread_cpu_s or 0.0
        if probe:  # let the last messages in flight arrive (bounded: a loaded machine is slow)
            deadline = time.monotonic() + 5.0
            while time.monotonic() < deadline and sinks.zenoh is not None:
                gauges = sinks.zenoh.stats.gauges
                with pr.lock:
                    if (len(pr.zenoh_s) >= gauges.get("sent_detections", 0)
                            and not gauges.get("queued_detections", 0)):
                        break
                time.sleep(0.05)
        row = {"Mev_per_s": round(stream.n_events / wall_s / 1e6, 2),
               "discard_fraction": round(pipe.control.stats.dropped.get("rate_control", 0)
                                         / max(stream.n_events, 1), 4),
               **_pct((delivery.latency.values() / 1e3).tolist(), "package"),
               "cpu_ns_per_event": {k: round(v * 1e9 / max(stream.n_events, 1), 1)
                                    for k, v in sorted(cpu.items()) if v > 0}}
        if probe:
            with pr.lock:
                row |= _pct(pr.zenoh_s, "zenoh") | _pct(pr.mavlink_s, "mavlink")
            if sinks.zenoh is not None:  # lists replaced by newer ones (zenoh.lists_max_hz)
                row["zenoh_coalesced"] = int(sinks.zenoh.stats.gauges.get(
                    "coalesced_detections", 0))
        row |= env
        dropped: dict[str, int] = {}
        for s in sinks.snapshots() + ([rec.stats.snapshot()] if rec is not None else []):
            dropped |= {f"{s['stage']}.{k}": v for k, v in s["dropped"].items()
                        if k != "rate_limited_frames"}
        row["dropped"] = dropped or "none"
        return row
    finally:
        if session is not None:
            session.close()
        if not closed:
            sinks.close()
            if rec is not None:
                rec.close()


def _total_cpu(row: dict[str, Any]) -> float:
    """CPU ns per event of all the run's Python threads (loop and sinks)."""
    return float(sum(row["cpu_ns_per_event"].values()))


def _writer_row(stream: Stream, cfg: PayloadConfig, tmp: Path) -> dict[str, Any]:
    """The raw-event writer alone: the stream's slices through ``McapRecorder`` (waiting for
    room, so nothing is dropped), timed from the first write to the finished file."""
    info = _info(stream)
    path = tmp / "writer.mcap"
    n = stream.n_events
    t0 = time.perf_counter()
    with McapRecorder(path, cfg.recorder, stream.sensor, info, "", "{}",
                      block_when_full=True) as rec:
        for b in stream.batches:
            rec.write_batch(b)
    wall_s = time.perf_counter() - t0
    busy_s = rec.stats.busy_ns / 1e9
    size = path.stat().st_size
    path.unlink()
    encoded_mb = sum(encoded_size(len(b)) for b in stream.batches) / 1e6
    return {"events": n, "compression": cfg.recorder.compression.value,
            "Mev_per_s": round(n / wall_s / 1e6, 1),
            "writer_ns_per_event": round(busy_s * 1e9 / max(n, 1), 1),
            "writer_cpu_ns_per_event": round((rec.thread_cpu_s or 0.0) * 1e9 / max(n, 1), 1),
            "writer_encoded_MB_per_s": round(encoded_mb / busy_s, 0) if busy_s else None,
            "file_MB_per_s": round(size / 1e6 / wall_s, 0),
            "file_bytes_per_event": round(size / max(n, 1), 2), "state": rec.state.value}


def bench_publish(quick: bool = False) -> dict[str, Rows]:
    """Rows for ``payload bench``: ``publish_latency`` and ``publish_cost``."""
    base = sim_stream(Lighting.DAY, MotionLevel.PATROL, 346, 260, 0.3 if quick else 1.0)
    warm_up(PayloadConfig(), base.sensor)
    seconds = 0.5 if quick else 3.0
    lat_rows: Rows = []
    cost_rows: Rows = []
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        for rate in (2.0, PEAK_MEV_S):
            warm_s = 0.1 if quick else min(WARMUP_S, MEASURE_S[rate] / 2)
            stream = dense_stream(base, rate, seconds if quick else warm_s + MEASURE_S[rate])
            row = _run(stream, _config(True, True, Pacing.REALTIME), tmp, probe=True,
                       warmup_s=warm_s)
            lat_rows.append({"stream_Mev_per_s": round(stream.rate_mev_s, 2),
                             "stream_s": round(stream.span_us / 1e6, 2),
                             "warmup_s_excluded": warm_s, "log_events": True,
                             **{k: v for k, v in row.items() if k != "Mev_per_s"}})
        stream = dense_stream(base, PEAK_MEV_S, seconds / 2)
        span_us = PayloadConfig().packaging.fixed_floor_max_us
        combos = ((False, False), (True, False), (False, True), (True, True))
        runs: dict[tuple[bool, bool, bool], list[dict[str, Any]]] = {}
        for _ in range(REPEATS_QUICK if quick else REPEATS):  # interleaved: the cores
            for closed, combo in ([(False, c) for c in combos]  # are shared
                                  + [(True, c) for c in (combos[0], combos[-1])]):
                row = _run(stream, _config(*combo, Pacing.FAST,
                                           None if closed else span_us), tmp, probe=False)
                runs.setdefault((closed, *combo), []).append(row)
        cost_rows = _cost_rows(stream, runs, False) + _cost_rows(stream, runs, True)
        writer = [_writer_row(stream, _config(True, False, Pacing.FAST), tmp)
                  for _ in range(1 if quick else 3)]
        best_w = min(writer, key=lambda r: r["writer_ns_per_event"])
    return {"publish_latency": lat_rows, "publish_cost": cost_rows, "publish_writer": [best_w]}


def _cost_rows(stream: Stream, runs: dict[tuple[bool, bool, bool], list[dict[str, Any]]],
               closed: bool) -> Rows:
    """One row per configuration: median and best Mev/s of its repeats and their cost
    against the bare pipeline's; CPU per thread of the median run."""
    def median_run(rows: list[dict[str, Any]]) -> dict[str, Any]:
        return sorted(rows, key=lambda r: r["Mev_per_s"])[len(rows) // 2]

    bare = runs[(closed, False, False)]
    ref_med = float(np.median([r["Mev_per_s"] for r in bare]))
    ref_best = max(r["Mev_per_s"] for r in bare)
    ref_cpu = _total_cpu(median_run(bare))
    out: Rows = []
    for (c, log, publish), rows in runs.items():
        if c != closed:
            continue
        mevs = [r["Mev_per_s"] for r in rows]
        med, best = float(np.median(mevs)), max(mevs)
        row = median_run(rows)
        cpu_total = _total_cpu(row)
        out.append({"stream": stream.name, "events": stream.n_events,
                    "packaging": "closed_loop" if closed else "fixed_8ms",
                    "log_raw_events": log, "publish": publish,
                    "Mev_per_s_median": round(med, 2), "Mev_per_s_best": best,
                    "cost_vs_bare_median_pct": round(100 * (1 - med / ref_med), 1),
                    "cost_vs_bare_best_pct": round(100 * (1 - best / ref_best), 1),
                    "all_Mev_per_s": mevs, "all_packages": [r["package_n"] for r in rows],
                    "cpu_ns_per_event": row["cpu_ns_per_event"],
                    "cpu_total_ns_per_event": round(cpu_total, 1),
                    "cpu_cost_vs_bare_pct": round(100 * (1 - ref_cpu / cpu_total), 1)
                    if cpu_total > 0 else None,
                    "dropped": row["dropped"]})
    return out
