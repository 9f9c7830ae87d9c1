"""Metric regression over the whole evaluation path: a small fixed campaign (three simulated
flights, run by ``payload run`` into MCAP logs, scored by ``payload score``'s code) against
the scores stored in ``tests/baselines/evaluation_metrics.json``.

Fails when detection precision or recall of a flight drops by more than ``TOLERANCE`` or its
MOTA / IDF1 by more than ``TRACK_TOLERANCE`` below the baseline. An improvement beyond the
tolerance only warns (detection is being tuned in parallel; the sibling
``tests/integration/test_detection_metrics.py`` guards detection counts strictly): refresh
with ``UPDATE_BASELINES=1 pytest tests/evaluation/test_metric_regression.py``, from a clean
checkout of the commit (``git worktree add``): the working tree of parallel work may hold
uncommitted detection changes that the baseline must not absorb.
"""

from __future__ import annotations

import json
import os
import warnings
from pathlib import Path

import pytest

from payload.evaluation.campaign import Case, run_cases

BASELINE = Path(__file__).resolve().parents[1] / "baselines" / "evaluation_metrics.json"
TOLERANCE = 0.05  # absolute; a 2.5 s flight has ~230 scored target-windows: 0.05 is ~10 of
# them, far above run-to-run noise (none: fixed packaging, seeded simulator and discard)
TRACK_TOLERANCE = 0.10  # MOTA/IDF1 move in bigger steps: one track confirmed a package later
# shifts ~3 of ~700 matches, one extra false track ~100 false positives
# Night seed 3: in 2.5 s of night seed 1 no track matches a target (IDF1 0), and a
# baseline of 0 cannot fall by TRACK_TOLERANCE: that check would be unable to fail.
CASES = [Case("full", lt, "hover", seed, 2.5)
         for lt, seed in (("day", 1), ("night", 3), ("dynamic", 1))]
BOUNDED_BELOW_BY_ZERO = ("precision", "recall", "idf1")  # MOTA is unbounded below


@pytest.mark.slow
def test_evaluation_metrics_do_not_regress(tmp_path) -> None:
    got = {}
    for o in run_cases(CASES, tmp_path, jobs=2):
        assert o.error is None and o.evaluation is not None, o.error
        ev = o.evaluation
        mot = ev.mot or {}
        got[o.case.lighting] = {"precision": ev.detection.precision,
                                "recall": ev.detection.recall,
                                "mota": mot.get("mota"), "idf1": mot.get("idf1")}
    if os.environ.get("UPDATE_BASELINES"):
        _assert_every_check_can_fail(got)
        BASELINE.write_text(json.dumps({"duration_s": CASES[0].duration_s,
                                        "seeds": {c.lighting: c.seed for c in CASES},
                                        "tolerance": TOLERANCE,
                                        "track_tolerance": TRACK_TOLERANCE, "cases": got},
                                       indent=1) + "\n")
        pytest.skip("baseline rewritten")
    base = json.loads(BASELINE.read_text())["cases"]
    assert set(base) == set(got)
    _assert_every_check_can_fail(base)
    for key, m in got.items():
        for metric, tol in (("precision", TOLERANCE), ("recall", TOLERANCE),
                            ("mota", TRACK_TOLERANCE), ("idf1", TRACK_TOLERANCE)):
            b, v = base[key][metric] or 0.0, m[metric] or 0.0
            assert v >= b - tol, f"{key} {metric} regressed: {v:.3f} < {b:.3f} - {tol}"
            if v > b + tol:
                warnings.warn(f"{key} {metric} improved to {v:.3f} from {b:.3f}: refresh "
                              "the baseline (UPDATE_BASELINES=1)", stacklevel=1)


def _assert_every_check_can_fail(cases: dict) -> None:
    for key, m in cases.items():
        for metric in BOUNDED_BELOW_BY_ZERO:
            tol = TRACK_TOLERANCE if metric == "idf1" else TOLERANCE
            assert (m[metric] or 0.0) > tol, (
                f"{key} {metric} baseline {m[metric]} is within {tol} of 0: its check could "
                "never fail; pick a longer flight or another seed for this case")
