"""Counts, metrics and the terminal table of a scoring run.

Metrics (``None`` when the denominator is 0):

- precision = TP / (TP + FP); recall = TP / (TP + FN); F1 = 2 P R / (P + R)
  = 2 TP / (2 TP + FP + FN), so 0 when there are errors and no TP;
- accuracy = (TP + TN) / (TP + TN + FP + FN), the standard definition, which is what the
  tables report as "accuracy";
- accuracy_paper = (TP + FP) / (T + N) with T = TP + TN and N = TN + FN: seed 002's
  formula (1) taken literally. It rewards false positives and counts TN twice, so it reads
  as a typo for the standard formula; it is reported beside it only for comparison with
  the paper's Table III, never used for decisions.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass, field, fields
from typing import Any

from payload.config.schema import ScoringConfig
from payload.detection import Detection
from payload.records import TruthSample
from payload.scoring.matching import WindowRow, score_window


def _ratio(a: int, b: int) -> float | None:
    return a / b if b else None


@dataclass
class Counts:
    tp: int = 0
    fp: int = 0
    fn: int = 0
    tn: int = 0
    ignored: int = 0
    fp_distractor: int = 0
    fp_duplicate: int = 0
    windows: int = 0
    detections: int = 0  # every detection given, scored or not
    unscored_detections: int = 0  # outside any window with truth

    def __add__(self, other: Counts) -> Counts:
        return Counts(**{f.name: getattr(self, f.name) + getattr(other, f.name)
                         for f in fields(self)})

    @property
    def precision(self) -> float | None:
        return _ratio(self.tp, self.tp + self.fp)

    @property
    def recall(self) -> float | None:
        return _ratio(self.tp, self.tp + self.fn)

    @property
    def f1(self) -> float | None:
        # 2 P R / (P + R) written as counts: it is 0, not undefined, when there are errors
        # but no TP (P = R = 0, or no detections at all and R = 0); None only with nothing
        # to score (TP = FP = FN = 0)
        return _ratio(2 * self.tp, 2 * self.tp + self.fp + self.fn)

    @property
    def accuracy(self) -> float | None:
        return _ratio(self.tp + self.tn, self.tp + self.tn + self.fp + self.fn)

    @property
    def accuracy_paper(self) -> float | None:
        return _ratio(self.tp + self.fp, (self.tp + self.tn) + (self.tn + self.fn))

    def metrics(self) -> dict[str, float | None]:
        return {"precision": self.precision, "recall": self.recall, "f1": self.f1,
                "accuracy": self.accuracy, "accuracy_paper": self.accuracy_paper}


@dataclass
class ScoreResult:
    """Counts + metrics of one scoring run, with its per-window rows."""

    counts: Counts
    has_truth: bool
    rows: list[WindowRow] = field(default_factory=list)
    label: str = ""

    @property
    def precision(self) -> float | None:
        return self.counts.precision

    @property
    def recall(self) -> float | None:
        return self.counts.recall

    @property
    def f1(self) -> float | None:
        return self.counts.f1

    @property
    def accuracy(self) -> float | None:
        return self.counts.accuracy

    def merged(self, other: ScoreResult, label: str = "") -> ScoreResult:
        """Pool two results (counts add; rows concatenate)."""
        return ScoreResult(self.counts + other.counts, self.has_truth or other.has_truth,
                           [*self.rows, *other.rows], label or self.label)

    def to_json(self, rows: bool = False) -> dict[str, Any]:
        d: dict[str, Any] = {"label": self.label, "has_truth": self.has_truth,
                             "counts": asdict(self.counts), "metrics": self.counts.metrics()}
        if rows:
            d["rows"] = [asdict(r) for r in self.rows]
        return d


def score_windows(detections: Sequence[Detection], truth: Sequence[TruthSample],
                  cfg: ScoringConfig | None = None, label: str = "") -> ScoreResult:
    """Score ``detections`` against ``truth`` window by window (rule in ``matching``).

    With no truth samples at all nothing can be scored: the result has ``has_truth=False``,
    zero windows, every detection in ``unscored_detections`` and metrics ``None``.
    """
    cfg = cfg or ScoringConfig()
    w = cfg.window_us
    by_win_truth: dict[int, list[TruthSample]] = {}
    for s in truth:
        by_win_truth.setdefault(s.t_us // w, []).append(s)
    by_win_det: dict[int, list[Detection]] = {}
    for d in detections:
        by_win_det.setdefault(d.t_us // w, []).append(d)
    counts = Counts(detections=len(detections))
    rows: list[WindowRow] = []
    for k in sorted(by_win_truth):
        samples = sorted(by_win_truth[k], key=lambda s: s.t_us)
        row = score_window(k, w, samples, by_win_det.get(k, []), cfg)
        rows.append(row)
        counts.tp += row.tp
        counts.fp += row.fp
        counts.fn += row.fn
        counts.tn += row.tn
        counts.ignored += row.ignored
        counts.fp_distractor += row.fp_distractor
        counts.fp_duplicate += row.fp_duplicate
    counts.windows = len(rows)
    counts.unscored_detections = sum(len(v) for k, v in by_win_det.items()
                                     if k not in by_win_truth)
    return ScoreResult(counts, bool(truth), rows, label)


def _fmt(v: float | None) -> str:
    return "   -  " if v is None else f"{v:6.3f}"


def format_table(results: ScoreResult | Mapping[str, ScoreResult]
                 | Iterable[ScoreResult]) -> str:
    """A fixed-width table, one line per result (e.g. per lighting condition)."""
    if isinstance(results, ScoreResult):
        items = [(results.label or "all", results)]
    elif isinstance(results, Mapping):
        # the label, when set, says more than the key: "day (damaged)" for a cut log
        items = [(r.label or k, r) for k, r in results.items()]
    else:
        items = [(r.label or f"#{i}", r) for i, r in enumerate(results)]
    wn = max([10, *(len(name) for name, _ in items)])
    head = (f"{'set':<{wn}} {'windows':>7} {'TP':>6} {'FP':>6} {'FN':>6} {'TN':>6} "
            f"{'precision':>9} {'recall':>7} {'F1':>6} {'accuracy':>8} {'acc(paper)':>10}")
    lines = [head, "-" * len(head)]
    for name, r in items:
        c = r.counts
        note = "" if r.has_truth else f"  (no ground truth; {c.detections} detections)"
        lines.append(
            f"{name:<{wn}} {c.windows:>7} {c.tp:>6} {c.fp:>6} {c.fn:>6} {c.tn:>6} "
            f"{_fmt(c.precision):>9} {_fmt(c.recall):>7} {_fmt(c.f1):>6} "
            f"{_fmt(c.accuracy):>8} {_fmt(c.accuracy_paper):>10}{note}")
    lines.append("accuracy = (TP+TN)/(TP+TN+FP+FN); acc(paper) = seed 002 formula (1) "
                 "literally, (TP+FP)/(T+N)")
    return "\n".join(lines)
