"""Score MCAP logs: read ``/detections`` and ``/truth``, report per lighting condition."""

from __future__ import annotations

import json
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any

from payload.config._loader import build
from payload.config.schema import ScoringConfig
from payload.detection import Detection
from payload.errors import ConfigError, PayloadError
from payload.records import TruthSample
from payload.scoring.metrics import ScoreResult, score_windows

DETECTIONS_TOPIC = "/detections"
TRUTH_TOPIC = "/truth"
DAMAGED = " (damaged)"  # label suffix of a result with a log cut by a crash in it


def _detections_of(obj: Any) -> Iterator[Detection]:
    """A ``/detections`` record is one Detection JSON, a list of them, or
    ``{"detections": [...]}`` (one message per package)."""
    if isinstance(obj, list):
        items = obj
    elif isinstance(obj, dict) and "detections" in obj:
        items = obj["detections"]
    else:
        items = [obj]
    for d in items:
        yield Detection.from_json(d)


def _log_scoring_config(config_json: str) -> ScoringConfig | None:
    try:
        section = json.loads(config_json or "{}").get("scoring")
    except (json.JSONDecodeError, AttributeError):
        return None
    if not isinstance(section, dict):
        return None
    try:
        return build(ScoringConfig, section, "scoring")
    except ConfigError:
        return None  # a log from another version: fall back to today's defaults


def score_log(path: str | Path, cfg: ScoringConfig | None = None) -> dict[str, ScoreResult]:
    """Score one log; ``{lighting: ScoreResult}`` (one key: a log has one lighting condition).

    ``cfg`` defaults to the ``scoring`` section stored in the log, else the schema defaults.
    A log cut by a crash is scored on everything before the damage; the result's label then
    ends with ``(damaged)``.
    """
    from payload.recording.reader import LogReader

    reader = LogReader(path, strict=False)
    cfg = cfg or _log_scoring_config(reader.config_json) or ScoringConfig()
    dets = [d for _, obj in reader.iter_json(DETECTIONS_TOPIC) for d in _detections_of(obj)]
    truth = [TruthSample.from_json(obj) for _, obj in reader.iter_json(TRUTH_TOPIC)]
    lighting = reader.info.lighting.value
    damaged = getattr(reader, "damage", None) is not None
    res = score_windows(dets, truth, cfg, label=lighting + (DAMAGED if damaged else ""))
    return {lighting: res}


def _flights(paths: Iterable[str | Path]) -> list[Path]:
    """``paths`` less those another of them reads: ``logs/*.mcap`` of a log rotated into
    three parts scored the second part twice and the third three times."""
    from payload.recording.reader import LogReader

    given: dict[Path, Path] = {}
    for p in paths:
        given.setdefault(Path(p).resolve(), Path(p))
    reads: dict[Path, set[Path]] = {}
    for key, p in given.items():
        try:
            reads[key] = {q.resolve() for q in LogReader(p, strict=False).paths} - {key}
        except (PayloadError, OSError):
            reads[key] = set()  # not a log: score_log names the problem
    return [p for key, p in given.items()
            if not any(key in other for k, other in reads.items() if k != key)]


def score_logs(paths: Iterable[str | Path], cfg: ScoringConfig | None = None
               ) -> dict[str, ScoreResult]:
    """Pool several logs by lighting condition, plus ``"all"`` when there are several sets.

    Each file is scored once: a file given twice, or a rotated log's part that another given
    file reads (its first file reads its parts), is not scored again on its own.
    """
    out: dict[str, ScoreResult] = {}
    damaged: set[str] = set()
    for p in _flights(paths):
        for lighting, res in score_log(p, cfg).items():
            if res.label.endswith(DAMAGED):
                damaged.add(lighting)
            out[lighting] = out[lighting].merged(res, lighting) if lighting in out else res
            # a pool holding a log cut by a crash keeps saying so (relabelled, it read as
            # scored in full)
            out[lighting].label = lighting + (DAMAGED if lighting in damaged else "")
    if len(out) > 1:
        total: ScoreResult | None = None
        for res in out.values():
            total = res if total is None else total.merged(res, "all")
        assert total is not None
        total.label = "all" + (DAMAGED if damaged else "")
        out["all"] = total
    return out
