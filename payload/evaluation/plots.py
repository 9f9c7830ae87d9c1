"""PNG figures of an evaluation (matplotlib, Agg backend: no display needed).

``write_plots(out_dir, groups, datas)`` writes ``pr_curve.png`` (precision against recall as
the detection-score threshold rises), ``conditions.png`` (precision / recall / F1 / accuracy
per lighting condition and motion level), ``errors.png`` (histograms of the pixel and metre
errors) and ``frame.png`` (a logged event frame with the tracks, detections and ground truth
of that instant drawn over it), and returns the paths written.
"""

from __future__ import annotations

import base64
import bisect
import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")  # before pyplot: headless, deterministic
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.patches import Rectangle

from payload.evaluation.logdata import FRAME_TOPIC, LogData
from payload.evaluation.metrics import GroupSummary
from payload.records import TargetKind


def _pr(ax: Any, groups: Mapping[str, GroupSummary]) -> None:
    for name, g in groups.items():
        if name.startswith("motion="):
            continue
        pts = [(p["recall"], p["precision"], p["score_min"]) for p in g.pr_curve()
               if p["recall"] is not None and p["precision"] is not None]
        if not pts:
            continue
        r, p, s = zip(*pts, strict=True)
        ax.plot(r, p, marker="o", ms=3, label=name.replace("lighting=", ""))
        for k in sorted({0, len(s) - 1}):  # the ends: every detection, the strictest cut
            ax.annotate(f"s>={s[k]:.2f}", (r[k], p[k]), fontsize=7, xytext=(3, 3),
                        textcoords="offset points")
    ax.set_xlabel("recall")
    ax.set_ylabel("precision")
    ax.set_xlim(0, 1.02)
    ax.set_ylim(0, 1.02)
    ax.grid(alpha=0.3)
    ax.set_title("precision-recall against the detection score threshold")
    ax.legend(fontsize=8)


def _bars(ax: Any, groups: Mapping[str, GroupSummary]) -> None:
    names = [n for n in groups if groups[n].has_truth]
    keys = ("precision", "recall", "f1", "accuracy")
    width = 0.8 / len(keys)
    x = np.arange(len(names))
    for k, key in enumerate(keys):
        vals = [groups[n].counts.metrics()[key] or 0.0 for n in names]
        ax.bar(x + (k - 1.5) * width, vals, width, label=key)
    ax.set_xticks(x, [n.split("=")[-1] for n in names], rotation=30, fontsize=8)
    ax.set_ylim(0, 1.05)
    ax.grid(axis="y", alpha=0.3)
    ax.set_title("detection per lighting condition / motion level")
    ax.legend(fontsize=8, ncol=4)


def _hists(axes: Sequence[Any], g: GroupSummary) -> None:
    series = [("detection centroid error (px)", g._cat("det_err_px")),
              ("track centre error (px)", g._cat("track_err_px")),
              ("geolocated track error (m)", g._cat("track_err_m"))]
    for ax, (title, vals) in zip(axes, series, strict=True):
        if vals:
            ax.hist(vals, bins=30, color="tab:blue", alpha=0.8)
            ax.axvline(float(np.median(vals)), color="k", ls="--", lw=1,
                       label=f"median {np.median(vals):.2f}")
            ax.legend(fontsize=8)
        else:
            ax.text(0.5, 0.5, "no matched pairs", ha="center", transform=ax.transAxes)
        ax.set_title(title, fontsize=9)


def _frame_image(data: LogData, t_us: int) -> tuple[np.ndarray | None, int]:
    """The logged event frame nearest ``t_us`` (RGB) and its time; None without frames."""
    import cv2

    from payload.recording.reader import LogReader

    best: tuple[int, bytes] | None = None
    reader = LogReader(data.path, strict=False)
    for m in reader.iter_messages({FRAME_TOPIC}):
        t = m.log_time_ns // 1000
        if best is None or abs(t - t_us) < abs(best[0] - t_us):
            best = (t, m.data)
        elif t > t_us:
            break
    if best is None:
        return None, t_us
    obj = json.loads(best[1])
    raw = np.frombuffer(base64.b64decode(obj["data"]), np.uint8)
    img = cv2.imdecode(raw, cv2.IMREAD_COLOR)
    return (None if img is None else img[:, :, ::-1]), best[0]


def _frame(ax: Any, data: LogData) -> None:
    truth = data.truth
    if not truth:
        ax.text(0.5, 0.5, "no ground truth", ha="center", transform=ax.transAxes)
        return
    mid = len(truth) // 2  # a busy instant near the middle of the flight
    k = max(range(len(truth)), key=lambda i: (sum(t.visible and t.kind is not
                                                  TargetKind.DISTRACTOR for t in truth[i].targets),
                                              -abs(i - mid)))
    img, t_us = _frame_image(data, truth[k].t_us)
    w, h = data.info.width_px, data.info.height_px
    scale = 1.0
    if img is not None:
        scale = img.shape[1] / w
        ax.imshow(img, extent=(0, w, h, 0))
    else:
        ax.imshow(np.zeros((h, w, 3)), extent=(0, w, h, 0))
        ax.text(w / 2, h / 2, "no event frames in this log", color="w", ha="center")
    del scale
    s = truth[bisect.bisect_left([x.t_us for x in truth], t_us) - 1 if t_us > truth[0].t_us
              else 0]

    def box(b: Sequence[float], colour: str, label: str, ls: str = "-") -> None:
        ax.add_patch(Rectangle((b[0], b[1]), b[2] - b[0], b[3] - b[1], fill=False,
                               ec=colour, lw=1.2, ls=ls))
        ax.text(b[0], b[1] - 2, label, color=colour, fontsize=7)

    for t in s.targets:
        if t.visible:
            box(t.box_px, "magenta" if t.kind is not TargetKind.DISTRACTOR else "grey",
                f"GT{t.target_id}", "--")
    times = sorted(data.tracks_by_time)
    i = bisect.bisect_right(times, t_us) - 1
    if i >= 0:
        for tr in data.tracks_by_time[times[i]]:
            if tr.is_reported:
                box(tr.box_px, "lime", f"T{tr.track_id}")
    for d in data.detections:
        if abs(d.t_us - t_us) <= 10_000:
            box(d.box_px, "yellow", "", ":")
    ax.set_xlim(0, w)
    ax.set_ylim(h, 0)
    ax.set_title(f"{Path(data.path).name} t={t_us / 1e6:.2f} s: truth (magenta), tracks "
                 "(green), detections (yellow)", fontsize=8)


def write_plots(out_dir: str | Path, groups: Mapping[str, GroupSummary],
                datas: Sequence[LogData]) -> list[Path]:
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    fig, ax = plt.subplots(figsize=(6, 5))
    _pr(ax, groups)
    written.append(_save(fig, out / "pr_curve.png"))
    fig, ax = plt.subplots(figsize=(8, 4))
    _bars(ax, groups)
    written.append(_save(fig, out / "conditions.png"))
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.5))
    _hists(axes, groups["all"])
    written.append(_save(fig, out / "errors.png"))
    with_truth = [d for d in datas if d.has_truth] or list(datas[:1])
    if with_truth:
        fig, ax = plt.subplots(figsize=(7, 5.5))
        _frame(ax, with_truth[0])
        written.append(_save(fig, out / "frame.png", dpi=80))
    return written


def write_vibration_plot(path: str | Path, points: Sequence[tuple[float, float]]) -> Path:
    """Event rate against camera vibration frequency (the seed's Table II as a curve)."""
    pts = sorted(points)
    fig, ax = plt.subplots(figsize=(5, 3.5))
    ax.plot([p[0] for p in pts], [p[1] / 1e6 for p in pts], marker="o")
    ax.set_xlabel("vibration frequency (Hz)")
    ax.set_ylabel("event rate (Mev/s)")
    ax.grid(alpha=0.3)
    ax.set_title("events against vibration frequency")
    return _save(fig, Path(path))


def _save(fig: Any, path: Path, dpi: int = 100) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path
