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

from payload.config import PayloadConfig, config_to_json, config_to_toml
from payload.errors import RecorderError
from payload.pipeline import build_pipeline
from payload.records import RecordingInfo
from payload.sources.factory import open_source, window
from payload.sources.pacing import Pacer
from payload.sources.slicing import slice_batches


@dataclass
class RunSummary:
    log_path: Path | None
    info: RecordingInfo
    batches: int = 0
    events: int = 0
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
        ]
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
    summary = RunSummary(log_path=None, info=source.info)
    try:
        sensor, info = source.sensor, source.info
        pipeline = build_pipeline(cfg, sensor)
        if cfg.recorder.enabled:
            from payload.recording.writer import McapRecorder

            log_path = out if out is not None else default_log_path(cfg, info)
            log_path.parent.mkdir(parents=True, exist_ok=True)
            recorder = McapRecorder(log_path, cfg.recorder, sensor, info,
                                    config_toml(cfg), config_to_json(cfg))
            summary.log_path = log_path
            echo(f"logging to {log_path}")
        stream = window(iter(source), cfg.source.start_us, int(cfg.run.duration_s * 1e6),
                        cfg.source.max_events)
        stream = slice_batches(stream, cfg.source.slice_mode, cfg.source.slice_span_us,
                               cfg.source.slice_count)
        pacer = Pacer(cfg.source.pacing, cfg.source.speed)
        period_us = int(cfg.recorder.stats_period_s * 1e6)
        next_stats_us: int | None = None
        t_first: int | None = None
        wall0 = time.perf_counter()
        try:
            for batch in pacer.pace(stream):
                if t_first is None:
                    t_first = batch.t_begin_us
                    next_stats_us = t_first + period_us
                result = pipeline.process(batch)
                summary.batches += 1
                summary.events += len(batch)
                summary.truth_samples += len(batch.truth)
                summary.telemetry_samples += len(batch.telemetry)
                summary.stream_s = (batch.t_end_us - t_first) / 1e6
                if recorder is not None:
                    recorder.write_batch(batch)
                    for topic, schema, t_us, obj in result.messages:
                        recorder.write_json(topic, schema, t_us, obj)
                    assert next_stats_us is not None
                    if batch.t_end_us >= next_stats_us:
                        snaps = [s.snapshot() for s in pipeline.stats()]
                        snaps.append({"stage": "pacer", "lag_s": round(pacer.lag_s, 4),
                                      "max_lag_s": round(pacer.max_lag_s, 4)})
                        recorder.write_stats(batch.t_end_us, snaps)
                        next_stats_us += period_us
        except KeyboardInterrupt:
            summary.interrupted = True
        summary.wall_s = time.perf_counter() - wall0
        summary.stages = [s.snapshot() for s in pipeline.stats()]
        if recorder is not None and t_first is not None:
            recorder.write_stats(int(t_first + summary.stream_s * 1e6), summary.stages)
    finally:
        source.close()
        if recorder is not None:
            recorder.close()
            summary.recorder = recorder.status()
            if recorder.failed:
                echo(f"WARNING: logging stopped: {recorder.error}")
    return summary


def config_toml(cfg: PayloadConfig) -> str:
    return config_to_toml(cfg)


__all__ = ["RecorderError", "RunSummary", "default_log_path", "run"]
