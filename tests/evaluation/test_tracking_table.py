"""scripts/tracking_table.py: rows pooled per lighting and judged against issue 5's targets."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

from payload.evaluation import evaluate_log, load_log
from payload.evaluation.campaign import Case, CaseOutcome
from payload.records import Lighting
from tests.evaluation._logs import hand_flight, write_log

_SPEC = importlib.util.spec_from_file_location(
    "tracking_table", Path(__file__).resolve().parents[2] / "scripts" / "tracking_table.py")
assert _SPEC is not None and _SPEC.loader is not None
tt = importlib.util.module_from_spec(_SPEC)
_SPEC.loader.exec_module(tt)


@pytest.fixture()
def outcomes(tmp_path):
    # the hand-worked log (docs/evaluation/README.md) as a day flight and as a night flight
    out = []
    for lt, light in (("day", Lighting.DAY), ("night", Lighting.NIGHT)):
        path = tmp_path / f"{lt}.mcap"
        write_log(path, *hand_flight(), lighting=light)
        out.append(CaseOutcome(Case("full", lt, "hover", 1, 0.2), str(path),
                               evaluate_log(load_log(path))))
    return out


def test_rows_pool_seeds_and_judge_targets(outcomes):
    rows = tt.rows(outcomes, per_case=True)
    assert [r["set"] for r in rows] == ["main_full_day_hover_s1", "main_full_night_hover_s1",
                                        "day", "night", "all"]
    day, night, every = rows[2], rows[3], rows[4]
    # MOTA of the hand log: 1 - 16/24 (test_score_hand); below both targets
    assert day["mota"] == pytest.approx(1 - 16 / 24)
    assert (day["mota_target"], day["mota_ok"]) == (0.8, False)
    assert (night["mota_target"], night["mota_ok"]) == (0.7, False)
    assert every["mota_target"] is None and every["mota_ok"] is None
    # no switches: 0 per target-minute, within the target; all = both logs pooled
    assert (day["id_switches"], day["id_switches_per_target_minute"], day["switches_ok"]) == (
        0, 0.0, True)
    assert every["flights"] == 2
    assert every["target_minutes"] == pytest.approx(2 * day["target_minutes"])
    assert every["hota"] == pytest.approx(day["hota"])  # two equal sequences pooled
    assert day["hota"] == pytest.approx(0.5073, abs=1e-4)  # by hand in test_score_hand
    text = tt.format_table(rows)
    line = next(ln for ln in text.splitlines() if ln.startswith("day "))
    assert ">=0.8 MISS" in line and "<=1 ok" in line and "0.507" in line


def test_parse_args_defaults():
    a = tt.parse_args([])
    assert (a.lighting, a.seeds, a.motion, a.duration, a.jobs) == (
        ["day", "night", "dynamic"], [1, 2, 3], "hover", 6.0, 2)
    with pytest.raises(SystemExit):
        tt.parse_args(["--motion", "warp"])
