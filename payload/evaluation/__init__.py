"""Offline evaluation of flight logs (issue 7): ``payload score``, campaigns, reports.

- ``load_log(path, truth=None)``: one MCAP log (or a damaged prefix) -> :class:`LogData`;
- ``evaluate_log(data)`` -> :class:`LogEvaluation`; ``pool(evals)`` -> groups by lighting
  condition and motion level plus ``all``;
- ``format_summary`` / ``to_json``: terminal table and JSON; ``payload.evaluation.plots``:
  PNG figures; ``payload.evaluation.groundtruth``: annotation files for recorded flights;
- ``payload.evaluation.campaign``: simulated campaigns and the Markdown report.

Detection counts come from ``payload.scoring`` (its rule is in ``docs/scoring.md``);
``docs/evaluation/`` describes the rest.
"""

from payload.evaluation.logdata import LogData, load_log
from payload.evaluation.metrics import GroupSummary, LogEvaluation, evaluate_log, pool
from payload.evaluation.report import format_summary, to_json

__all__ = ["GroupSummary", "LogData", "LogEvaluation", "evaluate_log", "format_summary",
           "load_log", "pool", "to_json"]
