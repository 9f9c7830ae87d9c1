"""Detection quality on simulated flights: run the pipeline on ``SimSource`` and score it.

``run_case(lighting, seed, ...)`` simulates one flight, feeds it slice by slice through
``payload.pipeline`` (exactly as ``payload run`` does, minus the log) and scores the
detections against the simulator's ground truth with ``payload.scoring.score_windows``.
Packaging is fixed-span by default so that figures do not depend on the CPU's speed.
``scripts/eval_detection.py`` and the metric-regression test build on it.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from payload.apm import ApmFilter
from payload.config import load_config
from payload.config.schema import PayloadConfig
from payload.detection import Detection
from payload.events import EventBatch
from payload.pipeline import build_pipeline
from payload.records import TruthSample
from payload.scoring import ScoreResult, score_windows
from payload.sources.sim import SimSource
from payload.sources.slicing import slice_batches


@dataclass
class CaseResult:
    """One simulated flight: its score, and label statistics of the APM's decisions."""

    lighting: str
    seed: int
    motion: str
    score: ScoreResult
    n_events: int
    n_detections: int
    wall_s: float
    apm_keep: dict[str, float] = field(default_factory=dict)
    """Fraction of events kept by the APM per label class (target / background / noise /
    distractor); only with ``labels=True``."""

    def row(self) -> dict[str, Any]:
        s = self.score
        return {"lighting": self.lighting, "seed": self.seed, "motion": self.motion,
                "precision": s.precision, "recall": s.recall, "accuracy": s.accuracy,
                "f1": s.f1, **asdict(s.counts), "events": self.n_events,
                "detections": self.n_detections, "wall_s": round(self.wall_s, 2),
                "apm_keep": self.apm_keep}


def case_config(lighting: str, seed: int, duration_s: float, motion: str = "hover",
                overrides: list[str] | None = None) -> PayloadConfig:
    """Defaults + the simulated case + fixed 10 ms packaging + ``overrides``."""
    base = [f"sim.lighting={lighting}", f"sim.seed={seed}", f"sim.duration_s={duration_s}",
            f"sim.motion={motion}", "packaging.mode=fixed", "rate.control=false"]
    return load_config(None, base + list(overrides or []))


def run_case(lighting: str, seed: int, duration_s: float = 4.0, motion: str = "hover",
             overrides: list[str] | None = None, labels: bool = False) -> CaseResult:
    """Simulate, detect and score one flight (see the module docstring).

    With ``labels``, a second APM filter on the raw simulator batches measures the fraction
    of each label class it keeps (diagnostics; doubles the APM's cost).
    """

    cfg = case_config(lighting, seed, duration_s, motion, overrides)
    src = SimSource(cfg.sim)
    pipe = build_pipeline(cfg, src.sensor, src.info)  # camera + origin: ground-frame gate
    probe = ApmFilter(cfg.apm, src.sensor) if labels else None
    dets: list[Detection] = []
    truth: list[TruthSample] = []
    kept = {k: [0, 0] for k in ("target", "background", "noise", "distractor")}
    n_events = 0

    def raw() -> Iterator[EventBatch]:
        nonlocal n_events
        for batch, lab in src.iter_labelled():
            truth.extend(batch.truth)
            n_events += len(batch)
            if probe is not None:
                _count_labels(probe, batch, lab, kept)
            yield batch

    t0 = time.perf_counter()
    for sl in slice_batches(raw(), cfg.source.slice_mode, cfg.source.slice_span_us,
                            cfg.source.slice_count):
        for res in pipe.feed(sl):
            dets.extend(res.detections)
    for res in pipe.flush():
        dets.extend(res.detections)
    wall = time.perf_counter() - t0
    score = score_windows(dets, truth, cfg.scoring)
    keep = {k: (v[0] / v[1] if v[1] else float("nan")) for k, v in kept.items()} if labels else {}
    return CaseResult(lighting, seed, motion, score, n_events, len(dets), wall, keep)


def _count_labels(apm: ApmFilter, batch: EventBatch, lab: np.ndarray, kept: dict[str, list[int]]) -> None:
    m = apm.mask(batch)
    classes = {"target": lab > 0, "background": lab == 0, "noise": lab == -1,
               "distractor": lab <= -1000}
    for k, sel in classes.items():
        kept[k][0] += int(np.count_nonzero(m & sel))
        kept[k][1] += int(np.count_nonzero(sel))


def run_file(path: str, overrides: list[str] | None = None) -> tuple[int, list[Detection]]:
    """Run the pipeline on a recording (``open_file``, its own resolution): events, detections.

    Fixed 10 ms packaging and no rate control, as in :func:`run_case`.
    """
    from payload.sources.registry import open_file

    cfg = load_config(None, ["packaging.mode=fixed", "rate.control=false", *(overrides or [])])
    src = open_file(path)
    try:
        pipe = build_pipeline(cfg, src.sensor)
        n = 0
        dets: list[Detection] = []
        for sl in slice_batches(iter(src), cfg.source.slice_mode, cfg.source.slice_span_us,
                                cfg.source.slice_count):
            n += len(sl)
            for res in pipe.feed(sl):
                dets.extend(res.detections)
        for res in pipe.flush():
            dets.extend(res.detections)
    finally:
        src.close()
    return n, dets
