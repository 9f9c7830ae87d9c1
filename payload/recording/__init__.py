"""MCAP flight log: the recorder (``writer``), the reader (``reader``), crash recovery.

``McapRecorder`` writes raw events (compact binary, ``_event_codec``), ground truth,
telemetry, stage counters and any JSON channel a later stage adds; ``LogReader`` reads them
back, also from a log cut by a crash; ``recover`` rewrites a damaged log into a valid one.
Every topic and schema name lives in ``channels``; ``docs/mcap_log.md`` documents them.
"""

from payload.recording.reader import LogReader, LogSummary
from payload.recording.recover import RecoverReport, recover
from payload.recording.writer import McapRecorder, RecorderState

__all__ = ["LogReader", "LogSummary", "McapRecorder", "RecorderState", "RecoverReport", "recover"]
