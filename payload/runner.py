"""``payload run``: source -> window -> slicing -> pacing -> pipeline -> sinks.

Start-up order: open the source and build the pipeline, warm every numba kernel up (and pull
the source's first slice, which compiles its own kernels), open the MCAP log, then *arm*:
start zenoh (liveliness token) and the MAVLink camera, and print ``armed``. So the first
packages and a SIGTERM never wait on compilation.

The loop never blocks on a sink: the recorder and the publishers run their own threads behind
bounded queues and count what they drop. SIGTERM and SIGINT (Ctrl-C) end the run at the next
slice (a paced replay's wait for it cut short): the links close (zenoh's liveliness token
disappears) and the log is finalised; a second signal interrupts at once (the log is still
finalised).
"""

from __future__ import annotations

import dataclasses
import gc
import itertools
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from payload._files import make_folder
from payload._latency import LatencyLog
from payload._memory import rss_mb, trim_heap
from payload._signals import RunSignals, SafeEcho, StopSignalError
from payload._version import describe
from payload.config import PayloadConfig, config_to_json, config_to_toml
from payload.config.schema import Pacing, SourceKind
from payload.errors import RecorderError, SourceError
from payload.events import EventBatch
from payload.pipeline import PackageResult, Pipeline, build_pipeline
from payload.recording.writer import McapRecorder
from payload.records import RecordingInfo
from payload.sinks import Sinks
from payload.sources.base import Source, SourceBase
from payload.sources.factory import open_source, window
from payload.sources.pacing import Pacer
from payload.sources.slicing import slice_batches
from payload.track import TrackStatus
from payload.warmup import warm_up


@dataclass
class RunSummary:
    log_path: Path | None
    info: RecordingInfo
    batches: int = 0
    events: int = 0
    packages: int = 0
    events_processed: int = 0
    latency_ms: dict[str, float] = field(default_factory=dict)
    detections: int = 0
    confirmed_tracks: set[int] = field(default_factory=set)
    geolocated_tracks: set[int] = field(default_factory=set)
    alerts: list[str] = field(default_factory=list)  # the first Sinks keeps (ALERTS_KEPT)
    alerts_total: int = 0  # every alert raised (more than ``alerts`` holds on a long run)
    truth_samples: int = 0
    telemetry_samples: int = 0
    mavlink_telemetry_samples: int = 0
    imu_samples: int = 0  # the camera's IMU, logged on /imu
    stream_s: float = 0.0
    wall_s: float = 0.0
    warmup_s: float = 0.0
    interrupted: bool = False
    # paced runs that fell behind: how far (s), and the wall time the loop waited for the
    # source (reading or generating batches), the rest being the pipeline and the sinks
    max_lag_s: float = 0.0
    source_wall_s: float = 0.0
    hangups: int = 0  # terminal hang-ups (SIGHUP) flown through (run.on_hangup = continue)
    recorder: dict[str, Any] = field(default_factory=dict)
    publish: dict[str, Any] = field(default_factory=dict)
    stages: list[dict[str, Any]] = field(default_factory=list)
    # the source failed (a corrupt or truncated file): the stream ended there, everything
    # before it was processed and logged (``payload run`` then exits with status 2)
    source_error: SourceError | None = None

    def _source_counters(self) -> str:
        """The source's non-zero counters (camera disconnects, re-opens, clock steps, drops;
        a file's late events), for the operator at the end of a flight."""
        src = next((s for s in self.stages if s.get("stage") == "source"), None)
        if src is None:
            return ""
        got = {k: v for k, v in {**src.get("gauges", {}), **src.get("dropped", {})}.items()
               if v}
        return f"; {', '.join(f'{k} {v}' for k, v in got.items())}" if got else ""

    def to_text(self) -> str:
        rate = self.events / self.wall_s / 1e6 if self.wall_s > 0 else 0.0
        rt = self.stream_s / self.wall_s if self.wall_s > 0 else 0.0
        tel = f"telemetry {self.telemetry_samples} samples"
        if self.mavlink_telemetry_samples:
            tel += f" (+{self.mavlink_telemetry_samples} from the MAVLink link)"
        if self.imu_samples:
            tel += f", camera IMU {self.imu_samples} samples"
        lines = [
            f"source      {self.info.source_kind} {self.info.sensor_name} "
            f"{self.info.width_px}x{self.info.height_px}, lighting {self.info.lighting.value}, "
            f"motion {self.info.motion.value}{self._source_counters()}",
            f"processed   {self.events:,} events in {self.batches:,} slices, "
            f"{self.stream_s:.2f} s of stream in {self.wall_s:.2f} s wall "
            f"({rate:.2f} Mev/s, {rt:.1f}x real time; kernels warmed in {self.warmup_s:.2f} s)",
            f"truth       {self.truth_samples} samples, {tel}",
            f"packages    {self.packages:,} (closed loop), {self.events_processed:,} events after "
            f"rate control; latency ms {self.latency_ms}",
            f"detections  {self.detections:,}",
            f"tracks      {len(self.confirmed_tracks)} confirmed "
            f"{sorted(self.confirmed_tracks)[:12]}, {len(self.geolocated_tracks)} geolocated",
        ]
        n_alerts = max(self.alerts_total, len(self.alerts))
        lines.append(f"alerts      {n_alerts}")
        lines.extend(f"  alert     {a}" for a in self.alerts[:10])
        if n_alerts > 10:
            lines.append(f"  ...       {n_alerts - 10} more")
        lines.extend(f"{k:<11} {v}" for k, v in self.publish.items())
        if self.log_path is not None:
            rec = self.recorder
            lines.append(f"log         {self.log_path} ({rec.get('bytes', 0) / 1e6:.1f} MB, "
                         f"dropped {rec.get('dropped', {})}, state {rec.get('state', '?')})")
        if self.max_lag_s > LAG_NOTE_S:
            lines.append(f"pacing      fell behind the stream by up to {self.max_lag_s:.2f} s "
                         f"(in the package latencies above); the loop waited "
                         f"{self.source_wall_s:.2f} s of its {self.wall_s:.2f} s for the source "
                         "(reading or rendering), the rest was the pipeline and the sinks")
        if self.interrupted:
            lines.append("stopped by a signal; links closed, log finalised")
        if self.hangups:
            lines.append(f"terminal hung up {self.hangups} time(s); the run went on "
                         "(run.on_hangup = continue)")
        if self.source_error is not None:
            lines.append(f"source      ended early: {self.source_error}; every event before it "
                         "was processed and logged")
        return "\n".join(lines)


LAG_NOTE_S = 0.1  # a paced run this far behind gets a line saying where the time went


def default_log_path(cfg: PayloadConfig, info: RecordingInfo) -> Path:
    stamp = datetime.now(UTC).strftime("%Y%m%dT%H%M%SZ")
    base = f"{cfg.run.vehicle}_{info.source_kind}_{info.lighting.value}_{stamp}"
    path = Path(cfg.run.out_dir) / f"{base}.mcap"
    n = 1
    while path.exists():  # two runs in the same second: never over another run's log
        path = Path(cfg.run.out_dir) / f"{base}-{n}.mcap"
        n += 1
    return path


class Delivery:
    """Everything done with the pipeline's package results, shared by :func:`run` and the
    publish benchmark: the log, the sinks, health/stats once per ``stats_period_s`` (of
    stream time, or of wall time when the stream runs slower than real time), the recorder's
    failure as one immediate alert, and MAVLink telemetry into geolocation when the source
    brings none of its own."""

    def __init__(self, pipeline: Pipeline, sinks: Sinks, recorder: McapRecorder | None,
                 pacer: Pacer, stats_period_s: float, summary: RunSummary,
                 source: SourceBase | None = None) -> None:
        self.pipeline = pipeline
        self.source = source
        self.sinks = sinks
        self.recorder = recorder
        self.pacer = pacer
        self.summary = summary
        self.latency = LatencyLog()  # package latencies (ms), bounded memory
        self._period_us = int(stats_period_s * 1e6)
        self._period_s = stats_period_s
        self._next_stats_us: int | None = None
        self._next_stats_wall = time.monotonic() + stats_period_s
        self._source_telemetry = False
        self._mav_last_t_us: int | None = None

    def before_feed(self, batch: EventBatch) -> None:
        """Call before ``pipeline.feed(batch)``."""
        if self._next_stats_us is None:
            self._next_stats_us = batch.t_begin_us + self._period_us
        if batch.telemetry:
            self._source_telemetry = True
        elif not self._source_telemetry and self.sinks.mavlink is not None:
            self._feed_mavlink_telemetry()

    def _feed_mavlink_telemetry(self) -> None:
        cam = self.sinks.mavlink
        if not cam.stream_anchored:  # its samples are not on stream time yet
            return
        latest = cam.latest_telemetry()
        if latest is None or (self._mav_last_t_us is not None
                              and latest.t_us <= self._mav_last_t_us):
            return
        last = self._mav_last_t_us
        new = [s for s in cam.telemetry_history() if last is None or s.t_us > last]
        if not new:
            return
        # up to what was taken: a sample the MAVLink thread added after latest() was read
        # is in ``new`` and must not be taken (counted, fed, logged) a second time next slice
        self._mav_last_t_us = max(s.t_us for s in new)
        self.pipeline.tracking.feed_telemetry(new)
        self.sinks.on_link_telemetry(new)
        self.summary.mavlink_telemetry_samples += len(new)

    def deliver(self, results: list[PackageResult]) -> None:
        s = self.summary
        for r in results:
            pkg = r.package
            due = self.pacer.due_wall(pkg.t_end_us)
            self.latency.add(((time.monotonic() - due) if due is not None
                              else r.busy_ns / 1e9) * 1e3)
            s.packages += 1
            s.events_processed += len(pkg)
            s.detections += len(r.detections)
            for tr in r.tracks:
                if tr.status is TrackStatus.CONFIRMED:
                    s.confirmed_tracks.add(tr.track_id)
                    if tr.geo is not None:
                        s.geolocated_tracks.add(tr.track_id)
            # sinks first (zenoh and MAVLink hand-offs are the latency path), then the log
            self.sinks.on_package(pkg, r.detections, r.tracks, pkg.telemetry)
            rec = self.recorder
            if rec is not None:
                rec.write_batch(pkg)
                for topic, schema, t_us, obj in r.messages:  # fresh per package: handed over
                    rec.write_json_deferred(topic, schema, t_us, obj)
                failure = rec.poll_failure()
                if failure is not None:
                    self.sinks.on_recorder_failure(pkg.t_end_us, failure)
            now = time.monotonic()
            assert self._next_stats_us is not None
            stream_due = pkg.t_end_us >= self._next_stats_us
            if stream_due or now >= self._next_stats_wall:
                self.periodic(pkg.t_end_us)
                nxt = self._next_stats_us + self._period_us
                # on the stream-time grid; after a gap in the stream, or when wall time
                # was due (the stream runs slower than real time), a period from this one
                self._next_stats_us = (nxt if stream_due and nxt > pkg.t_end_us
                                       else pkg.t_end_us + self._period_us)
                self._next_stats_wall = now + self._period_s

    def periodic(self, t_us: int) -> None:
        """Stage counters to the log, health to every sink."""
        snaps = self.snapshots()
        if self.recorder is not None:
            snaps.append(self.recorder.stats.snapshot())
            self.recorder.write_stats(snaps, time.time(), t_us=t_us)
        # the source's own state: a lost camera was reported as "none", so it never
        # raised the payload-degraded alert the operator relies on
        camera = self.source.camera_state if self.source is not None else "none"
        self.sinks.on_health(t_us, self.pipeline.meter.rate_hz, self.pipeline.control.discard,
                             snaps, camera_state=camera)

    def snapshots(self) -> list[dict[str, Any]]:
        snaps = [st.snapshot() for st in self.pipeline.stats()]
        snaps.append({"stage": "loop", "lag_s": round(self.pacer.lag_s, 4),
                      "max_lag_s": round(self.pacer.max_lag_s, 4),
                      "package_latency_ms": _percentiles(self.latency.recent()),
                      "rss_mb": rss_mb()})
        src = self.source.snapshot() if self.source is not None else None
        if src is not None:
            snaps.insert(0, src)
        return snaps + self.sinks.snapshots()


def offline_run(cfg: PayloadConfig) -> bool:
    """A replay as fast as possible of the simulator or a file: nothing waits on it, so the
    log must hold everything and a full recorder queue holds the loop back instead of
    dropping (a fast file replay dropped ~2.5 % of its events from the log). A live camera
    (its config says ``pacing = "fast"``: it paces itself) and paced replays drop, counted,
    as in flight."""
    return cfg.source.pacing is Pacing.FAST and cfg.source.kind is not SourceKind.CAMERA


def run(
    cfg: PayloadConfig,
    out: Path | None = None,
    echo: Callable[[str], None] = lambda s: None,
    source: Source | None = None,
) -> RunSummary:
    """Run the payload on ``cfg``'s source (or ``source``) until it ends, ``run.duration_s``
    or SIGTERM/SIGINT."""
    safe = SafeEcho(echo)
    with RunSignals(cfg.run.on_hangup, safe) as signals:
        summary = _run(cfg, out, safe, source if source is not None else open_source(cfg),
                       signals)
        summary.hangups = signals.hangups
        return summary


def with_camera_model(cfg: PayloadConfig, info: RecordingInfo) -> RecordingInfo:
    """``info`` with the config's ``[camera_model]`` when enabled and the source states no
    camera of its own (a live camera, a recording): geolocation needs one."""
    if not cfg.camera_model.enabled or info.camera is not None:
        return info
    return dataclasses.replace(info, camera=cfg.camera_model.model(info.width_px,
                                                                   info.height_px))


def _run(cfg: PayloadConfig, out: Path | None, echo: Callable[[str], None], source: Source,
         signals: RunSignals) -> RunSummary:
    recorder = None
    sinks: Sinks | None = None
    armed = False
    info = with_camera_model(cfg, source.info)
    summary = RunSummary(log_path=None, info=info)
    try:
        if cfg.source.kind is SourceKind.SIM and cfg.run.duration_s > cfg.sim.duration_s:
            # a run asked to last longer than the flight it replays would end early unsaid
            echo(f"note: the simulated flight ends at sim.duration_s = {cfg.sim.duration_s:g} "
                 f"s, before the run's {cfg.run.duration_s:g} s (run.duration_s, --duration)")
        sensor = source.sensor
        pipeline = build_pipeline(cfg, sensor, info)
        summary.warmup_s = warm_up(cfg, sensor)["warmup_s"]
        stream: Iterator[EventBatch] = window(_until_source_error(source, summary),
                                              cfg.source.start_us,
                                              int(cfg.run.duration_s * 1e6),
                                              cfg.source.max_events)
        stream = slice_batches(stream, cfg.source.slice_mode, cfg.source.slice_span_us,
                               cfg.source.slice_count)
        first = next(stream, None)  # compiles the source's own kernels before arming
        if first is not None:
            stream = itertools.chain([first], stream)
        if cfg.recorder.enabled:
            log_path = out if out is not None else default_log_path(cfg, info)
            why = make_folder(log_path.parent)
            if why is not None:
                raise RecorderError(f"cannot create the log folder {log_path.parent}: {why}")
            recorder = McapRecorder(log_path, cfg.recorder, sensor, info,
                                    config_toml(cfg), config_to_json(cfg),
                                    block_when_full=offline_run(cfg))
            summary.log_path = log_path
            limit = recorder.size_limit
            echo(f"logging to {log_path}" if limit is None else
                 f"logging to {log_path} (files rotate at {recorder.rotate_bytes / 2**30:.2f} "
                 f"GiB: {limit.reason})")
        if signals.stop.is_set():  # stopped while warming up: never arm
            summary.interrupted = True
            return summary
        sinks = Sinks(cfg, sensor, info, recorder, config_to_json(cfg), echo)
        sinks.start()
        armed = True
        freeze_heap()
        echo(f"armed (kernels warmed in {summary.warmup_s:.2f} s; {describe()})")
        # a stop signal ends the pacer's wait for the next slice (seconds at a slow replay)
        pacer = Pacer(cfg.source.pacing, cfg.source.speed, sleep=signals.stop.wait)
        delivery = Delivery(pipeline, sinks, recorder, pacer, cfg.recorder.stats_period_s,
                            summary, source if isinstance(source, SourceBase) else None)
        t_first: int | None = None
        t_last = 0  # t_end_us of the latest slice: the end of the stream so far
        wall0 = time.perf_counter()
        try:
            for batch in pacer.pace(stream):
                if t_first is None:
                    t_first = batch.t_begin_us
                t_last = batch.t_end_us
                summary.batches += 1
                summary.events += len(batch)
                summary.truth_samples += len(batch.truth)
                summary.telemetry_samples += len(batch.telemetry)
                summary.imu_samples += len(batch.imu)
                summary.stream_s = (batch.t_end_us - t_first) / 1e6
                delivery.before_feed(batch)
                delivery.deliver(pipeline.feed(batch))
                if signals.stop.is_set():
                    summary.interrupted = True
                    break
            # stopped by a signal too: the package being filled holds events already counted
            # as processed, so it is detected and logged like the others (one package)
            delivery.deliver(pipeline.flush())
        except (KeyboardInterrupt, StopSignalError):
            summary.interrupted = True
        signals.finalising()
        summary.wall_s = time.perf_counter() - wall0
        summary.latency_ms = delivery.latency.percentiles()
        summary.max_lag_s, summary.source_wall_s = pacer.max_lag_s, pacer.source_s
        # the sinks close before the last counts are taken: the frame worker renders the
        # last, partial frame and the links count what they could not send as they close
        sinks.close()
        summary.stages = delivery.snapshots()
        summary.alerts = [a.text for a in sinks.alerts_sent]
        summary.alerts_total = sinks.alerts_total
        if recorder is not None and t_first is not None:
            # the last record, like the periodic ones, with the recorder's counters
            recorder.write_stats([*summary.stages, recorder.stats.snapshot()], time.time(),
                                 t_us=t_last)
    except (KeyboardInterrupt, StopSignalError):  # a second signal before the loop began
        summary.interrupted = True
    finally:
        signals.finalising()
        try:
            source.close()
        finally:  # a source failing to close (raised after this) still leaves a whole log
            _close_outputs(sinks, recorder, summary, armed, echo)
    return summary


def _close_outputs(sinks: Sinks | None, recorder: McapRecorder | None, summary: RunSummary,
                   armed: bool, echo: Callable[[str], None]) -> None:
    """The links (and the frame worker), then the log."""
    if sinks is not None:
        sinks.close()
        summary.publish = sinks.summary()
    if recorder is not None:
        recorder.close()
        summary.recorder = _recorder_status(recorder)
        if recorder.error:
            echo(f"WARNING: logging stopped: {recorder.error}")
        if not armed:
            _discard_unarmed_log(recorder, summary, echo)


def _discard_unarmed_log(recorder: McapRecorder, summary: RunSummary,
                         echo: Callable[[str], None]) -> None:
    """A run that never armed (a link failed to open, stopped during warm-up) recorded no
    event: its log holds only the config. Left in ``logs/``, every failed start added an
    empty flight that ``payload score logs/`` and the campaign tools then read."""
    for p in recorder.paths or [recorder.path]:
        p.unlink(missing_ok=True)
    summary.log_path = None
    echo(f"log {recorder.path} removed: the run never armed, nothing was recorded")


def _until_source_error(source: Source, summary: RunSummary) -> Iterator[EventBatch]:
    """The source's batches; a ``SourceError`` (corrupt or truncated file, lost camera that
    gave up) ends the stream instead of unwinding the loop, so the slices, packages and
    detections still pending (~1 k events of a DAVIS346 file cut inside a packet) are
    processed and logged like those before; the error is kept in ``summary``. An I/O error
    reading it (``OSError``: EIO from a failing card, a drive pulled out) ends it the same
    way, named: it unwound the loop, losing the package being filled and the last ``/stats``
    record, and its one-line error named no file."""
    try:
        yield from source
    except SourceError as exc:
        summary.source_error = exc
    except OSError as exc:
        name = getattr(source, "path", None) or source.info.source_kind
        summary.source_error = SourceError(f"{name}: read failed: {exc}")


def freeze_heap() -> None:
    """Move every object alive now (modules, compiled kernels, the pipeline's state: ~150 k
    objects after warm-up) out of the garbage collector's reach: a full collection over them
    paused the loop for ~80-100 ms (measured), a package latency spike every few seconds;
    after the freeze it scans only what the run itself creates. Then the heap's free pages go
    back to the system: the set-up's temporaries that glibc keeps (``payload._memory``)."""
    gc.collect()
    gc.freeze()
    trim_heap()


def _recorder_status(recorder: McapRecorder) -> dict[str, Any]:
    snap = recorder.stats.snapshot()
    size = sum(p.stat().st_size for p in (recorder.paths or [recorder.path]) if p.exists())
    return {"state": recorder.state.value, "error": recorder.error, "bytes": size,
            "events_in": snap["events_in"], "dropped": snap["dropped"]}


def _percentiles(values: list[float]) -> dict[str, float]:
    if not values:
        return {}
    arr = np.asarray(values)
    return {f"p{q}": round(float(np.percentile(arr, q)), 3) for q in (50, 90, 99)} | {
        "max": round(float(arr.max()), 3)}


def config_toml(cfg: PayloadConfig) -> str:
    return config_to_toml(cfg)


__all__ = ["Delivery", "RecorderError", "RunSummary", "default_log_path", "freeze_heap", "run"]
