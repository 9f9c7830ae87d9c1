"""``payload run``: source -> window -> slicing -> pacing -> pipeline -> sinks (MCAP log).

The loop never blocks on a sink: the recorder writes from its own thread behind a bounded
queue and counts what it drops. Ctrl-C ends the run cleanly with a finalised log.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from payload.config import PayloadConfig, config_to_json, config_to_toml
from payload.errors import RecorderError
from payload.pipeline import PackageResult, Pipeline, build_pipeline
from payload.recording.writer import McapRecorder
from payload.records import RecordingInfo
from payload.sinks import Sinks
from payload.sources.factory import open_source, window
from payload.sources.pacing import Pacer
from payload.sources.slicing import slice_batches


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
    alerts: list[str] = field(default_factory=list)
    truth_samples: int = 0
    telemetry_samples: int = 0
    stream_s: float = 0.0
    wall_s: float = 0.0
    interrupted: bool = False
    recorder: dict[str, Any] = field(default_factory=dict)
    stages: list[dict[str, Any]] = field(default_factory=list)

    def to_text(self) -> str:
        rate = self.events / self.wall_s / 1e6 if self.wall_s > 0 else 0.0
        rt = self.stream_s / self.wall_s if self.wall_s > 0 else 0.0
        lines = [
            f"source      {self.info.source_kind} {self.info.sensor_name} "
            f"{self.info.width_px}x{self.info.height_px}, lighting {self.info.lighting.value}, "
            f"motion {self.info.motion.value}",
            f"processed   {self.events:,} events in {self.batches:,} packages, "
            f"{self.stream_s:.2f} s of stream in {self.wall_s:.2f} s wall "
            f"({rate:.2f} Mev/s, {rt:.1f}x real time)",
            f"truth       {self.truth_samples} samples, telemetry {self.telemetry_samples} samples",
            f"packages    {self.packages:,} (closed loop), {self.events_processed:,} events after "
            f"rate control; latency ms {self.latency_ms}",
        ]
        lines.append(f"detections  {self.detections:,}; alerts {len(self.alerts)}")
        lines.extend(f"  alert     {a}" for a in self.alerts[:10])
        if self.log_path is not None:
            rec = self.recorder
            lines.append(f"log         {self.log_path} ({rec.get('bytes', 0) / 1e6:.1f} MB, "
                         f"dropped {rec.get('dropped', {})}, state {rec.get('state', '?')})")
        if self.interrupted:
            lines.append("interrupted by the operator; log finalised")
        return "\n".join(lines)


def default_log_path(cfg: PayloadConfig, info: RecordingInfo) -> Path:
    stamp = datetime.now(UTC).strftime("%Y%m%dT%H%M%SZ")
    name = f"{cfg.run.vehicle}_{info.source_kind}_{info.lighting.value}_{stamp}.mcap"
    return Path(cfg.run.out_dir) / name


def run(
    cfg: PayloadConfig,
    out: Path | None = None,
    echo: Callable[[str], None] = lambda s: None,
) -> RunSummary:
    """Run the payload on ``cfg``'s source until it ends, ``run.duration_s`` or Ctrl-C."""
    source = open_source(cfg)
    recorder = None
    sinks: Sinks | None = None
    summary = RunSummary(log_path=None, info=source.info)
    try:
        sensor, info = source.sensor, source.info
        pipeline = build_pipeline(cfg, sensor, info)
        if cfg.recorder.enabled:
            log_path = out if out is not None else default_log_path(cfg, info)
            log_path.parent.mkdir(parents=True, exist_ok=True)
            recorder = McapRecorder(log_path, cfg.recorder, sensor, info,
                                    config_toml(cfg), config_to_json(cfg))
            summary.log_path = log_path
            echo(f"logging to {log_path}")
        sinks = Sinks(cfg, sensor, info, recorder, config_to_json(cfg), echo)
        sinks.start()
        stream = window(iter(source), cfg.source.start_us, int(cfg.run.duration_s * 1e6),
                        cfg.source.max_events)
        stream = slice_batches(stream, cfg.source.slice_mode, cfg.source.slice_span_us,
                               cfg.source.slice_count)
        pacer = Pacer(cfg.source.pacing, cfg.source.speed)
        period_us = int(cfg.recorder.stats_period_s * 1e6)
        next_stats_us: int | None = None
        t_first: int | None = None
        latencies_ms: list[float] = []

        def sink(results: list[PackageResult]) -> None:
            nonlocal next_stats_us
            for r in results:
                pkg = r.package
                due = pacer.due_wall(pkg.t_end_us)
                latencies_ms.append(((time.monotonic() - due) if due is not None
                                     else r.busy_ns / 1e9) * 1e3)
                summary.packages += 1
                summary.events_processed += len(pkg)
                detections = getattr(r, "detections", ())
                tracks = getattr(r, "tracks", ())
                summary.detections += len(detections)
                if recorder is not None:
                    recorder.write_batch(pkg)
                    for topic, schema, t_us, obj in r.messages:
                        recorder.write_json(topic, schema, t_us, obj)
                sinks.on_package(pkg, detections, tracks, pkg.telemetry)
                assert next_stats_us is not None
                if pkg.t_end_us >= next_stats_us:
                    snaps = _snapshots(pipeline, pacer, latencies_ms) + sinks.snapshots()
                    if recorder is not None:
                        snaps.append(recorder.stats.snapshot())
                        recorder.write_stats(snaps, time.time(), t_us=pkg.t_end_us)
                    sinks.on_health(pkg.t_end_us, pipeline.meter.rate_hz,
                                    pipeline.control.discard, snaps)
                    next_stats_us += period_us

        wall0 = time.perf_counter()
        try:
            for batch in pacer.pace(stream):
                if t_first is None:
                    t_first = batch.t_begin_us
                    next_stats_us = t_first + period_us
                summary.batches += 1
                summary.events += len(batch)
                summary.truth_samples += len(batch.truth)
                summary.telemetry_samples += len(batch.telemetry)
                summary.stream_s = (batch.t_end_us - t_first) / 1e6
                sink(pipeline.feed(batch))
            sink(pipeline.flush())
        except KeyboardInterrupt:
            summary.interrupted = True
        summary.wall_s = time.perf_counter() - wall0
        summary.stages = _snapshots(pipeline, pacer, latencies_ms) + sinks.snapshots()
        summary.latency_ms = _percentiles(latencies_ms)
        summary.alerts = [a.text for a in sinks.alerts_sent]
        if recorder is not None and t_first is not None:
            recorder.write_stats(summary.stages, time.time(),
                                 t_us=int(t_first + summary.stream_s * 1e6))
    finally:
        source.close()
        if sinks is not None:
            sinks.close()
        if recorder is not None:
            recorder.close()
            summary.recorder = _recorder_status(recorder)
            if recorder.error:
                echo(f"WARNING: logging stopped: {recorder.error}")
    return summary


def _recorder_status(recorder: McapRecorder) -> dict[str, Any]:
    snap = recorder.stats.snapshot()
    size = recorder.path.stat().st_size if recorder.path.exists() else 0
    return {"state": recorder.state.value, "error": recorder.error, "bytes": size,
            "events_in": snap["events_in"], "dropped": snap["dropped"]}


def _percentiles(values: list[float]) -> dict[str, float]:
    if not values:
        return {}
    arr = np.asarray(values)
    return {f"p{q}": round(float(np.percentile(arr, q)), 3) for q in (50, 90, 99)} | {
        "max": round(float(arr.max()), 3)}


def _snapshots(pipeline: Pipeline, pacer: Pacer, latencies_ms: list[float]) -> list[dict[str, Any]]:
    snaps = [s.snapshot() for s in pipeline.stats()]
    snaps.append({"stage": "loop", "lag_s": round(pacer.lag_s, 4),
                  "max_lag_s": round(pacer.max_lag_s, 4),
                  "package_latency_ms": _percentiles(latencies_ms[-1000:])})
    return snaps


def config_toml(cfg: PayloadConfig) -> str:
    return config_to_toml(cfg)


__all__ = ["RecorderError", "RunSummary", "default_log_path", "run"]
