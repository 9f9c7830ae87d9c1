"""Offline scoring of detections against ground truth (the rule: ``payload.scoring.matching``).

``score_windows(detections, truth, cfg) -> ScoreResult``; ``score_log(path)`` /
``score_logs(paths)`` for MCAP logs (per lighting condition); ``format_table(result)``.
"""

from payload.scoring.log import score_log, score_logs
from payload.scoring.matching import WindowRow, iou
from payload.scoring.metrics import Counts, ScoreResult, format_table, score_windows

__all__ = ["Counts", "ScoreResult", "WindowRow", "format_table", "iou", "score_log",
           "score_logs", "score_windows"]
