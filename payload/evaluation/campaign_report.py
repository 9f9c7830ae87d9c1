"""The campaign's Markdown report (``docs/evaluation/report.md``) with its plots and JSON.

Main table: the layout of seed 002's Table III (experiment set x precision / recall /
accuracy) with the paper's numbers beside ours; then motion levels, tracking / localisation /
latency / alerts, the baselines, and the vibration sweep in the layout of Table II.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from payload._version import software
from payload.evaluation.campaign import VARIANTS, CaseOutcome, evaluations
from payload.evaluation.metrics import GroupSummary, LogEvaluation, pool
from payload.evaluation.report import finite_json, hota_json

PAPER_TABLE_III = {"day": (0.98, 0.95, 0.96), "night": (0.95, 0.94, 0.95),
                   "dynamic": (0.95, 0.87, 0.90)}
PAPER_TABLE_II = [("1.6 Hz", "15.9 %", 994_981), ("2.1 Hz", "26.5 %", 1_832_151),
                  ("2.5 Hz", "40.2 %", 2_716_686)]
EXPOSURE_S = 0.010  # frame-camera exposure assumed for the predicted blur column
_LABEL = {"day": "Day", "night": "Night", "dynamic": "Dynamic lighting"}


def _f(v: float | None, digits: int = 3) -> str:
    return "-" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v:.{digits}f}"


def blurred_fraction(vib_hz: float, amp_deg: float, focal_px: float, exposure_s: float) -> float:
    """Fraction of frames whose motion blur exceeds 1 px under a sinusoidal rotation.

    Image motion ``a sin(2 pi f t)`` px with ``a = focal * tan(amp)``; the blur of an exposure
    ``e`` is about ``|v| e``; ``|v| = v_max |cos|`` exceeds ``1/e`` for a fraction
    ``(2/pi) acos(1 / (v_max e))`` of the time (0 when ``v_max e <= 1``).
    """
    v_max = 2 * math.pi * vib_hz * focal_px * math.tan(math.radians(amp_deg))
    c = v_max * exposure_s
    return 0.0 if c <= 1.0 else (2 / math.pi) * math.acos(1.0 / c)


def _git_commit() -> str:
    """The commit the figures come from, and whether the working tree differed from it
    (they are those of the working tree, which may hold uncommitted work)."""
    sw = software()
    if not sw["commit"]:
        return "`unknown`"
    return f"`{sw['commit']}`" + (" with uncommitted changes" if sw["modified"] == "true" else "")


def _group_by(evals: Sequence[LogEvaluation], key: str) -> dict[str, GroupSummary]:
    out: dict[str, GroupSummary] = {}
    for e in evals:
        v = getattr(e, key)
        out.setdefault(v, GroupSummary(v, [])).evals.append(e)
    return out


def _table_iii(full: Sequence[LogEvaluation]) -> list[str]:
    lines = ["| Experiment set | Precision | Recall | Accuracy | F1 | TP | FP | FN | TN | "
             "paper Precision | paper Recall | paper Accuracy |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    by = _group_by(full, "lighting")
    for lt in ("day", "night", "dynamic"):
        if lt not in by:
            continue
        c = by[lt].counts
        p = PAPER_TABLE_III[lt]
        lines.append(f"| {_LABEL[lt]} | {_f(c.precision)} | {_f(c.recall)} | "
                     f"{_f(c.accuracy)} | {_f(c.f1)} | {c.tp} | {c.fp} | {c.fn} | {c.tn} | "
                     f"{p[0]:.2f} | {p[1]:.2f} | {p[2]:.2f} |")
    return lines


def _motion_table(full: Sequence[LogEvaluation]) -> list[str]:
    lines = ["| lighting | motion | logs | Precision | Recall | Accuracy | F1 |",
             "|---|---|---|---|---|---|---|"]
    cells: dict[tuple[str, str], GroupSummary] = {}
    for e in full:
        cells.setdefault((e.lighting, e.motion), GroupSummary("", [])).evals.append(e)
    for m, g in _group_by(full, "motion").items():
        cells[("all", m)] = g
    for (lt, m), g in cells.items():
        c = g.counts
        lines.append(f"| {lt} | {m} | {len(g.evals)} | {_f(c.precision)} | {_f(c.recall)} | "
                     f"{_f(c.accuracy)} | {_f(c.f1)} |")
    return lines


def _tracking_table(groups: dict[str, GroupSummary]) -> list[str]:
    lines = ["| set | MOTA | IDF1 | HOTA | DetA | AssA | id sw./target-min | "
             "track err px (median) | geo err m (median / p95) | within 1 m | "
             "first detection s (median) | never detected | first alert s (median) | "
             "false alerts | false alerts / h |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for name, g in groups.items():
        j = g.to_json()
        t = j["tracking"] or {}
        loc, ttfd = j["localisation"], j["time_to_first_detection_s"]
        lines.append(
            f"| {name} | {_f(t.get('mota'))} | {_f(t.get('idf1'))} | {_f(t.get('hota'))} | "
            f"{_f(t.get('deta'))} | {_f(t.get('assa'))} | "
            f"{_f(t.get('id_switches_per_target_minute'), 2)} | "
            f"{_f(loc['track_px']['median'], 1)} | {_f(loc['track_m']['median'], 2)} / "
            f"{_f(loc['track_m']['p95'], 2)} | {_f(loc['tracking_accuracy_within_bound'])} | "
            f"{_f(ttfd['median'], 2)} | {ttfd['never_detected']}/{ttfd['targets']} | "
            f"{_f(j['time_to_first_alert_s']['median'], 2)} | {j['alerts']['false']} | "
            f"{_f(j['alerts']['false_per_hour'], 0)} |")
    return lines


def _baseline_table(outcomes: Sequence[CaseOutcome]) -> list[str]:
    lines = ["| variant | what changes | lighting | logs | Precision | Recall | F1 | Accuracy "
             "| MOTA | false alerts / h |", "|---|---|---|---|---|---|---|---|---|---|"]
    base_cases = {(o.case.lighting, o.case.motion, o.case.seed) for o in outcomes
                  if o.case.study == "main" and o.case.variant != "full"}
    for v, what in VARIANTS.items():
        evs = [o.evaluation for o in outcomes if o.evaluation is not None
               and o.case.study == "main" and o.case.variant == v
               and (o.case.lighting, o.case.motion, o.case.seed) in base_cases]
        groups = _group_by(evs, "lighting")
        groups["all"] = GroupSummary("all", evs)
        for lt, g in groups.items():
            j = g.to_json()
            c, t = g.counts, j["tracking"] or {}
            lines.append(f"| {v} | {what} | {lt} | {len(g.evals)} | {_f(c.precision)} | "
                         f"{_f(c.recall)} | {_f(c.f1)} | {_f(c.accuracy)} | "
                         f"{_f(t.get('mota'))} | {_f(j['alerts']['false_per_hour'], 0)} |")
    return lines


def _vibration_table(outcomes: Sequence[CaseOutcome], focal_px: float) -> list[str]:
    lines = ["| vibration frequency | amplitude | frame-camera frames blurred > 1 px "
             "(predicted) | number of events | events / s | Precision | Recall |",
             "|---|---|---|---|---|---|---|"]
    for o in sorted((o for o in outcomes if o.case.study == "vibration"),
                    key=lambda o: o.case.vibration_hz or 0.0):
        hz, amp = o.case.vibration_hz or 0.0, o.case.vibration_amp_deg or 0.0
        blur = blurred_fraction(hz, amp, focal_px, EXPOSURE_S)
        ev = o.evaluation
        p = ev.detection.precision if ev else None
        r = ev.detection.recall if ev else None
        rate = o.events / o.stream_s if o.stream_s else 0.0
        lines.append(f"| {hz:g} Hz | {amp:g} deg | {blur * 100:.1f} % | {o.events:,} | "
                     f"{rate:,.0f} | {_f(p)} | {_f(r)} |")
    return lines


def write_report(outcomes: Sequence[CaseOutcome], out_dir: str | Path, command: str,
                 wall_s: float, jobs: int) -> Path:
    """Write ``report.md``, ``report.json`` and ``img/*.png`` into ``out_dir``."""
    from payload.config.schema import SimConfig
    from payload.evaluation.logdata import load_log
    from payload.evaluation.plots import write_plots, write_vibration_plot

    out = Path(out_dir)
    img = out / "img"
    img.mkdir(parents=True, exist_ok=True)
    full = evaluations(outcomes)
    groups = pool(full)
    frame_log = [o.log for o in outcomes if o.evaluation is not None and o.case.study == "main"
                 and o.case.variant == "full"][:1]
    plots = write_plots(img, groups, [load_log(p) for p in frame_log])
    vib = [o for o in outcomes if o.case.study == "vibration" and o.evaluation is not None]
    if vib:
        plots.append(write_vibration_plot(img / "vibration.png",
                                          [(o.case.vibration_hz or 0.0, o.events / o.stream_s
                                            if o.stream_s else 0.0) for o in vib]))
    stream = sum(o.stream_s for o in outcomes)
    busy = sum(o.pipeline_busy_s for o in outcomes)
    failed = [o for o in outcomes if o.error]
    md = [
        "# Evaluation report (generated)",
        "",
        f"Generated by `{command}` on {datetime.now(UTC):%Y-%m-%d %H:%M} UTC at commit "
        f"{_git_commit()}: {len(outcomes)} simulated flights ({stream:.0f} s of stream) in "
        f"{wall_s:.0f} s wall on {jobs} worker processes. Inside the payload's stages the "
        f"flights took {busy:.1f} s of processing, {stream / busy if busy else 0:.1f}x real "
        "time (rate meter to tracking; the rest of the wall time is the simulator rendering "
        "events, sinks, logging and start-up, on a machine shared with other jobs). Packaging is "
        "fixed at 10 ms and rate control off, so the figures do not depend on CPU speed or "
        "load. Every flight was logged to MCAP by `payload run` and scored by the same code as "
        "`payload score` (`payload.evaluation`; rules in `docs/scoring.md` and "
        "`docs/evaluation/README.md`). Simulated data, not the paper's field flights: the "
        "comparison is of method behaviour, not of equal conditions.",
        "",
        "## Detection per lighting condition (layout of seed 002 Table III)",
        "",
        "Full payload; every motion level and seed of the campaign pooled. Accuracy is the "
        "standard (TP+TN)/(TP+TN+FP+FN) (TN counts target-free windows); the paper's formula "
        "(1) read literally is not comparable (see docs/scoring.md).",
        "",
        *_table_iii(full),
        "",
        "## Per motion level",
        "",
        *_motion_table(full),
        "",
        "## Tracking, localisation, latency and alerts (full payload)",
        "",
        "MOTA / IDF1 from py-motmetrics (IoU >= `evaluation.mot_min_iou`); HOTA / DetA / AssA "
        "from TrackEval on the same frames (box IoU similarity, means over its thresholds "
        "alpha = 0.05..0.95; `payload.tracking.hota`). Geo errors compare "
        "geolocated tracks with the targets' true ground positions; 'within 1 m' is the "
        "fraction of visible target-samples held by a track within `evaluation.error_bound_m`.",
        "",
        *_tracking_table(groups),
        "",
        "## Baselines: the value of each stage",
        "",
        "Same flights (hover, every lighting and seed of the baseline set) with one stage "
        "changed through config overrides (`payload.evaluation.campaign.variant_overrides`).",
        "",
        *_baseline_table(outcomes),
        "",
        "## Vibration sweep (layout of seed 002 Table II)",
        "",
        "Day, hover, seed 1, camera vibration of the listed frequency and amplitude. The "
        "blur column is predicted for a frame camera with the same lens and a "
        f"{EXPOSURE_S * 1e3:.0f} ms exposure (`campaign_report.blurred_fraction`): the "
        "simulator renders no frames. The paper's ornithopter numbers follow.",
        "",
        *_vibration_table(outcomes, SimConfig().focal_px),
        "",
        "Paper (DAVIS346 on a flapping-wing ornithopter, Table II):",
        "",
        "| Flapping frequency | Percentage of blurred images | Number of events |",
        "|---|---|---|",
        *[f"| {a} | {b} | {c:,} |" for a, b, c in PAPER_TABLE_II],
        "",
        "## Plots",
        "",
        *[f"![{p.stem}](img/{p.name})" for p in plots],
        "",
    ]
    if failed:
        md += ["## Failed cases", ""] + [f"- `{o.case.name}`: {o.error}" for o in failed] + [""]
    path = out / "report.md"
    path.write_text("\n".join(md), encoding="utf-8")
    doc: dict[str, Any] = {
        "schema": "uas_payload.campaign", "version": 1, "command": command, "wall_s": wall_s,
        "cases": [{"name": o.case.name, "variant": o.case.variant, "lighting": o.case.lighting,
                   "motion": o.case.motion, "seed": o.case.seed, "study": o.case.study,
                   "vibration_hz": o.case.vibration_hz, "events": o.events,
                   "stream_s": o.stream_s, "wall_s": o.wall_s,
                   "pipeline_busy_s": o.pipeline_busy_s, "error": o.error,
                   "metrics": None if o.evaluation is None
                   else o.evaluation.detection.counts.metrics(),
                   "mot": None if o.evaluation is None else o.evaluation.mot,
                   "hota": None if o.evaluation is None else hota_json(o.evaluation.hota)}
                  for o in outcomes],
        "groups": {k: g.to_json() for k, g in groups.items()},
    }
    (out / "report.json").write_text(json.dumps(finite_json(doc), indent=1, allow_nan=False)
                                     + "\n", encoding="utf-8")
    return path
