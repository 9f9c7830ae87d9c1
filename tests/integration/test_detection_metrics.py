"""Metric regression (norfair style): a small fixed simulator campaign, scored, against the
precision/recall stored in ``tests/baselines/detection_metrics.json``.

Fixed 10 ms packaging and no rate control, so the figures do not depend on CPU speed. The
test fails when precision or recall of any condition drops by more than ``TOLERANCE``
below the baseline; it also fails when one *improves* by more than that, so that the
baseline is refreshed (``UPDATE_BASELINES=1 pytest tests/integration/test_detection_metrics.py``)
and keeps guarding the new level.
"""

from __future__ import annotations

import json
import os
import signal
from multiprocessing import get_context
from pathlib import Path

import pytest

from payload.campaign import run_case

BASELINE = Path(__file__).resolve().parents[1] / "baselines" / "detection_metrics.json"
TOLERANCE = 0.05  # absolute; one 2.5 s flight has ~150 scored target-windows, so +-0.05 is
# ~8 windows: well above run-to-run noise (none: the stream and the pipeline are seeded)
CASES = [("day", 1), ("night", 1), ("dynamic", 1)]
DURATION_S = 2.5


def _score(case: tuple[str, int]) -> dict[str, float | None]:
    r = run_case(case[0], case[1], DURATION_S)
    return {"precision": r.score.precision, "recall": r.score.recall,
            "tp": r.score.counts.tp, "fp": r.score.counts.fp, "fn": r.score.counts.fn}


def _default_signals() -> None:
    # a forked worker must die of the pool's SIGTERM whatever handler the suite's process had
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, signal.SIG_DFL)


@pytest.mark.slow
def test_detection_metrics_do_not_regress() -> None:
    with get_context("fork").Pool(2, initializer=_default_signals) as pool:
        got = dict(zip([f"{c}_{s}" for c, s in CASES], pool.map(_score, CASES), strict=True))
    if os.environ.get("UPDATE_BASELINES"):
        BASELINE.write_text(json.dumps({"duration_s": DURATION_S, "tolerance": TOLERANCE,
                                        "cases": got}, indent=1) + "\n")
        pytest.skip("baseline rewritten")
    base = json.loads(BASELINE.read_text())["cases"]
    assert set(base) == set(got)
    for key, m in got.items():
        for metric in ("precision", "recall"):
            b, v = base[key][metric] or 0.0, m[metric] or 0.0
            assert v >= b - TOLERANCE, f"{key} {metric} regressed: {v:.3f} < {b:.3f} - {TOLERANCE}"
            assert v <= b + TOLERANCE, (f"{key} {metric} improved to {v:.3f} from {b:.3f}: "
                                        "refresh the baseline (UPDATE_BASELINES=1)")
