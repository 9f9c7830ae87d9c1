"""Everything scoring needs from one MCAP log, read in one pass (with a progress bar).

``load_log(path, truth=None)`` returns a :class:`LogData`: detections, track lists by stream
time, ground truth, alerts, recording info, the scoring/evaluation config stored in the log,
and the damage (if the log was cut by a crash: everything before it is kept, and a warning
says where it stopped). ``truth`` replaces the log's ``/truth`` with an annotation file
(``payload.evaluation.groundtruth``), for recorded flights.
"""

from __future__ import annotations

import json
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

from payload.alerts import Alert
from payload.config._loader import build
from payload.config.schema import EvaluationConfig, ScoringConfig
from payload.detection import Detection
from payload.errors import ConfigError
from payload.records import Lighting, MotionLevel, RecordingInfo, TruthSample
from payload.track import Track

DETECTIONS_TOPIC = "/detections"
TRACKS_TOPIC = "/tracks"
TRUTH_TOPIC = "/truth"
ALERTS_TOPIC = "/alerts"
FRAME_TOPIC = "/camera/events_frame"
TELEMETRY_TOPIC = "/telemetry"
_TOPICS = {DETECTIONS_TOPIC, TRACKS_TOPIC, TRUTH_TOPIC, ALERTS_TOPIC, TELEMETRY_TOPIC}


@dataclass
class LogData:
    path: str
    info: RecordingInfo
    lighting: str
    motion: str
    detections: list[Detection] = field(default_factory=list)
    tracks_by_time: dict[int, list[Track]] = field(default_factory=dict)
    truth: list[TruthSample] = field(default_factory=list)
    alerts: list[Alert] = field(default_factory=list)
    t_first_us: int | None = None
    t_last_us: int | None = None
    frames: int = 0
    damage: str | None = None
    warnings: list[str] = field(default_factory=list)
    scoring: ScoringConfig = field(default_factory=ScoringConfig)
    evaluation: EvaluationConfig = field(default_factory=EvaluationConfig)
    config: dict[str, Any] = field(default_factory=dict)
    software: dict[str, str] = field(default_factory=dict)  # who wrote the log (may be empty)
    truth_source: str = "log"

    @property
    def has_truth(self) -> bool:
        return bool(self.truth)

    @property
    def duration_s(self) -> float:
        """Stream time covered: the truth's span when there is truth, else the messages'."""
        if self.truth:
            lo, hi = self.truth[0].t_us, self.truth[-1].t_us
            period = (hi - lo) / (len(self.truth) - 1) if len(self.truth) > 1 else 0
            return (hi - lo + period) / 1e6
        if self.t_first_us is None or self.t_last_us is None:
            return 0.0
        return (self.t_last_us - self.t_first_us) / 1e6


class Progress:
    """A one-line progress bar on a stream (stderr), by bytes read; silent when disabled."""

    def __init__(self, label: str, total: int, enabled: bool, stream: IO[str] | None = None
                 ) -> None:
        self.label, self.total, self.enabled = label, max(total, 1), enabled
        self.stream = stream or sys.stderr
        self._last = 0.0

    def update(self, done: int) -> None:
        now = time.monotonic()
        if not self.enabled or now - self._last < 0.2:
            return
        self._last = now
        frac = min(done / self.total, 1.0)
        bar = "#" * int(frac * 30)
        self.stream.write(f"\r{self.label[-40:]:<40} [{bar:<30}] {frac * 100:5.1f} %")
        self.stream.flush()

    def close(self) -> None:
        if self.enabled:
            self.stream.write(f"\r{self.label[-40:]:<40} [{'#' * 30}] done   \n")
            self.stream.flush()


def progress_default() -> bool:
    """Progress bars only on an interactive terminal (never in pipes or CI logs)."""
    return sys.stderr.isatty()


def _section(cfg: dict[str, Any], name: str, cls: Any) -> Any:
    sec = cfg.get(name)
    if not isinstance(sec, dict):
        return cls()
    try:
        return build(cls, sec, name)
    except ConfigError:
        return cls()  # a log written by another version: today's defaults


def _detections_of(obj: Any) -> list[Detection]:
    items = obj["detections"] if isinstance(obj, dict) and "detections" in obj else obj
    items = items if isinstance(items, list) else [items]
    return [Detection.from_json(d) for d in items]


def load_log(path: str | Path, truth: str | Path | None = None, progress: bool = False
             ) -> LogData:
    """Read one log (see the module docstring). Raises ``CorruptFileError`` only when nothing
    usable precedes the damage (not MCAP, no recording metadata)."""
    from payload.recording.reader import LogReader

    reader = LogReader(path, strict=False)
    try:
        cfg = json.loads(reader.config_json or "{}")
    except json.JSONDecodeError:
        cfg = {}
    cfg = cfg if isinstance(cfg, dict) else {}
    info = reader.info
    data = LogData(str(path), info, info.lighting.value, info.motion.value, config=cfg,
                   scoring=_section(cfg, "scoring", ScoringConfig),
                   evaluation=_section(cfg, "evaluation", EvaluationConfig),
                   software=dict(reader.software))
    total = sum(p.stat().st_size for p in reader.paths)
    bar = Progress(Path(path).name, total, progress)
    bad = 0
    for m in reader.iter_messages(_TOPICS | {FRAME_TOPIC}):
        bar.update(m.offset)
        t_us = m.log_time_ns // 1000
        data.t_first_us = t_us if data.t_first_us is None else min(data.t_first_us, t_us)
        data.t_last_us = t_us if data.t_last_us is None else max(data.t_last_us, t_us)
        if m.topic == FRAME_TOPIC:
            data.frames += 1
            continue
        try:
            obj = json.loads(m.data)
            if m.topic == DETECTIONS_TOPIC:
                data.detections.extend(_detections_of(obj))
            elif m.topic == TRACKS_TOPIC:
                data.tracks_by_time[int(obj["t_us"])] = [Track.from_json(d) for d in obj["tracks"]]
            elif m.topic == TRUTH_TOPIC:
                data.truth.append(TruthSample.from_json(obj))
            elif m.topic == ALERTS_TOPIC:
                data.alerts.append(Alert.from_json(obj))
        except (KeyError, TypeError, ValueError) as exc:  # JSONDecodeError is a ValueError
            bad += 1
            if bad == 1:
                data.warnings.append(f"unreadable {m.topic} record at byte {m.offset}: "
                                     f"{type(exc).__name__}: {exc}")
    bar.close()
    if bad:
        data.warnings.append(f"{bad} unreadable JSON record(s) skipped in total")
    if reader.damage is not None:
        data.damage = str(reader.damage)
        upto = "" if data.t_last_us is None else f" (stream time {data.t_last_us / 1e6:.3f} s)"
        data.warnings.append(f"log damaged: scored up to the damage{upto}: {reader.damage}")
    data.truth.sort(key=lambda s: s.t_us)
    if truth is not None:
        _use_annotations(data, truth)
    elif not data.truth:
        data.warnings.append("no ground truth in the log (no /truth records; give --truth FILE "
                             "for a recorded flight): detection/tracking accuracy cannot be "
                             "scored, only counts and rates are reported")
    return data


def _use_annotations(data: LogData, truth: str | Path) -> None:
    from payload.evaluation.groundtruth import read_annotations

    ann = read_annotations(truth)
    if data.truth:
        data.warnings.append(f"the log's own /truth ({len(data.truth)} samples) replaced by {truth}")
    data.truth = sorted(ann.samples, key=lambda s: s.t_us)
    data.truth_source = str(truth)
    if ann.lighting is not Lighting.UNKNOWN:
        data.lighting = ann.lighting.value
    if ann.motion is not MotionLevel.UNKNOWN:
        data.motion = ann.motion.value
    if not data.truth:
        data.warnings.append(f"{truth} holds no annotated instants")
