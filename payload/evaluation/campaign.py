"""Evaluation campaign: simulated flights -> ``payload run`` -> MCAP logs -> ``payload score``.

``plan(size)`` lists the cases (lighting x motion x seed x vibration x variant); ``run_cases``
runs them on worker processes (fixed 10 ms packaging and no rate control, so the figures do
not depend on the CPU's speed or load), each case writing a real log with the real runner
and scoring it exactly as ``payload score`` does; ``payload.evaluation.campaign_report``
writes the Markdown report. Variants (the baselines of issue 7):

- ``full``: the payload as configured by default;
- ``ba_filter``: the APM replaced by the plain background-activity filter
  (``apm.enabled=false`` with ``noise_filter.enabled=true``);
- ``no_corners``: clustering and the detection gate without corner-track support
  (``clustering.min_corner_tracks=0``, ``detection.min_corner_tracks=0``).
"""

from __future__ import annotations

import signal
import sys
import time
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from payload.evaluation._workers import run_parallel
from payload.evaluation.metrics import LogEvaluation

_COMMON = ["packaging.mode=fixed", "rate.control=false", "recorder.record_events=false",
           "zenoh.enabled=false", "mavlink.enabled=false", "source.kind=sim"]


# Stages whose busy time is not the pipeline's: the sinks and the threads behind them (frame
# worker, zenoh sender, MAVLink: other threads' time; the frame worker's made a campaign's
# "x real time" too low), and the tracker's parts, already inside the "tracking" stage's time.
_NOT_PIPELINE = {"sinks", "recorder", "loop", "alerts", "frames", "frame_worker", "zenoh",
                 "mavlink", "tracker", "track_check"}


def pipeline_busy_s(stages: list[dict[str, Any]]) -> float:
    """CPU-busy seconds of the detection and tracking stages in a run's stage snapshots."""
    return sum(int(s.get("busy_ns", 0)) for s in stages
               if s.get("stage") not in _NOT_PIPELINE) / 1e9


def _has_section(name: str) -> bool:
    from payload.config.schema import PayloadConfig

    return hasattr(PayloadConfig(), name)


def variant_overrides(variant: str) -> list[str]:
    """Config overrides of a variant (see the module docstring)."""
    if variant == "full":
        return []
    if variant == "ba_filter":
        nf = ["noise_filter.enabled=true"] if _has_section("noise_filter") else []
        return ["apm.enabled=false", *nf]
    if variant == "no_corners":
        return ["clustering.min_corner_tracks=0", "detection.min_corner_tracks=0"]
    raise ValueError(f"unknown variant {variant!r} (full, ba_filter, no_corners)")


VARIANTS = {"full": "the payload as configured (noise filter + APM + corner support)",
            "ba_filter": "APM replaced by the plain background-activity filter",
            "no_corners": "no corner-track support in clustering and the detection gate"}


@dataclass(frozen=True)
class Case:
    variant: str
    lighting: str
    motion: str
    seed: int
    duration_s: float
    vibration_hz: float | None = None  # None: the simulator's default
    vibration_amp_deg: float | None = None
    study: str = "main"  # "main" (Table III) or "vibration" (Table II)
    extra_overrides: tuple[str, ...] = ()  # e.g. scripts/tracking_table.py --set key=value

    @property
    def name(self) -> str:
        vib = "" if self.vibration_hz is None else f"_vib{self.vibration_hz:g}"
        return f"{self.study}_{self.variant}_{self.lighting}_{self.motion}_s{self.seed}{vib}"

    def overrides(self) -> list[str]:
        o = [f"sim.lighting={self.lighting}", f"sim.motion={self.motion}",
             f"sim.seed={self.seed}", f"sim.duration_s={self.duration_s}", *_COMMON]
        if self.vibration_hz is not None:
            o.append(f"sim.vibration_hz={self.vibration_hz}")
        if self.vibration_amp_deg is not None:
            o.append(f"sim.vibration_amp_deg={self.vibration_amp_deg}")
        return o + variant_overrides(self.variant) + list(self.extra_overrides)


@dataclass
class CaseOutcome:
    case: Case
    log: str
    evaluation: LogEvaluation | None
    events: int = 0
    stream_s: float = 0.0
    wall_s: float = 0.0
    pipeline_busy_s: float = 0.0  # time inside the payload's stages (not the simulator)
    error: str | None = None
    stages: list[dict[str, object]] = field(default_factory=list)


LIGHTINGS = ("day", "night", "dynamic")
MOTIONS = ("hover", "patrol", "aggressive")
VIB_SWEEP_HZ = (0.0, 5.0, 10.0, 25.0, 50.0)
VIB_SWEEP_AMP_DEG = 0.2  # 4x the default: a light frame near its rotor/flapping resonance


def plan(size: str = "default") -> list[Case]:
    """The cases of a campaign size: ``quick`` (tests, ~1 min) or ``default`` (~10 min)."""
    if size == "quick":
        cases = [Case("full", lt, "hover", 1, 1.5) for lt in LIGHTINGS]
        cases += [Case(v, "day", "hover", 1, 1.5) for v in ("ba_filter", "no_corners")]
        cases += [Case("full", "day", "hover", 1, 1.0, hz, VIB_SWEEP_AMP_DEG, "vibration")
                  for hz in (0.0, 50.0)]
        return cases
    if size != "default":
        raise ValueError(f"unknown campaign size {size!r} (quick, default)")
    seeds, dur = (1, 2), 4.0
    cases = [Case("full", lt, m, s, dur) for lt in LIGHTINGS for m in MOTIONS for s in seeds]
    cases += [Case(v, lt, "hover", s, dur) for v in ("ba_filter", "no_corners")
              for lt in LIGHTINGS for s in seeds]
    cases += [Case("full", "day", "hover", 1, dur, hz, VIB_SWEEP_AMP_DEG, "vibration")
              for hz in VIB_SWEEP_HZ]
    return cases


def run_one(job: tuple[Case, str]) -> CaseOutcome:
    """Simulate, run and score one case (a worker's job); errors are returned, not raised."""
    case, out_dir = job
    log = Path(out_dir) / f"{case.name}.mcap"
    try:
        from payload.config import load_config
        from payload.errors import RecorderError
        from payload.evaluation.logdata import load_log
        from payload.evaluation.metrics import evaluate_log
        from payload.runner import run

        cfg = load_config(None, case.overrides())
        summary = run(cfg, log)
        if summary.interrupted:
            # Ctrl-C: the flight's log is finalised; no result. A worker leaves (its parent
            # stops the campaign); in the parent itself (jobs=1) the run caught the Ctrl-C,
            # and the campaign stops as its caller expects, not scoring a cut flight as a
            # whole one and flying the next case
            if _IN_WORKER:
                raise SystemExit(130)
            raise KeyboardInterrupt
        # a flight that ended early or lost its log is a failed case, not a short one
        if summary.source_error is not None:
            raise summary.source_error
        if summary.recorder.get("error"):
            raise RecorderError(f"logging stopped: {summary.recorder['error']}")
        busy = pipeline_busy_s(summary.stages)
        ev = evaluate_log(load_log(log))
        ev.path = str(log)
        return CaseOutcome(case, str(log), ev, summary.events, summary.stream_s,
                           summary.wall_s, busy)
    except Exception as exc:  # one failing case must not lose the campaign
        return CaseOutcome(case, str(log), None, error=f"{type(exc).__name__}: {exc}")


_IN_WORKER = False  # set in pool workers by _worker_start


def _worker_start() -> None:
    """Worker start-up (``payload.evaluation._workers``: one child per case). The parent's
    SIGTERM makes a worker outside a flight leave by SystemExit (no traceback); one in a
    flight has the run's own handlers, which finalise the log, and leaves after it (see
    run_one). A worker also dies with its parent (Linux PR_SET_PDEATHSIG): none is left
    orphaned."""
    global _IN_WORKER
    _IN_WORKER = True
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, _leave)
    if sys.platform.startswith("linux"):
        import ctypes

        try:
            ctypes.CDLL(None).prctl(1, int(signal.SIGTERM))  # PR_SET_PDEATHSIG
        except (OSError, AttributeError):
            pass


def _leave(signum: int, frame: object) -> None:
    raise SystemExit(128 + signum)


def _lost(job: tuple[Case, str], exitcode: int | None) -> CaseOutcome:
    case, out_dir = job
    return CaseOutcome(case, str(Path(out_dir) / f"{case.name}.mcap"), None,
                       error=f"worker process exited with code {exitcode} and no result")


def run_cases(cases: Sequence[Case], out_dir: str | Path, jobs: int = 2,
              progress: bool = False) -> list[CaseOutcome]:
    """Run ``cases`` on ``jobs`` processes; outcomes in the order of ``cases``."""
    Path(out_dir).mkdir(parents=True, exist_ok=True)
    work = [(c, str(out_dir)) for c in cases]
    done: list[CaseOutcome] = []
    t0 = time.monotonic()

    def note(o: CaseOutcome) -> None:
        done.append(o)
        if progress:
            state = "FAILED " + (o.error or "") if o.error else f"{o.wall_s:5.1f} s"
            sys.stderr.write(f"[{len(done):>3}/{len(work)}] {time.monotonic() - t0:6.1f} s  "
                             f"{o.case.name:<48} {state}\n")
            sys.stderr.flush()

    if jobs > 1:
        run_parallel(run_one, work, jobs, _worker_start, note, _lost)
    else:
        for w in work:
            note(run_one(w))
    order = {c.name: i for i, c in enumerate(cases)}
    return sorted(done, key=lambda o: order[o.case.name])


def evaluations(outcomes: Iterable[CaseOutcome], variant: str = "full", study: str = "main"
                ) -> list[LogEvaluation]:
    return [o.evaluation for o in outcomes if o.evaluation is not None
            and o.case.variant == variant and o.case.study == study]
