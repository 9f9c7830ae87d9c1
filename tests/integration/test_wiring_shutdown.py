"""Shutdown order of ``payload run``: whatever fails while closing, the links close and the
log is finalised."""

from __future__ import annotations

import threading
from pathlib import Path

import pytest

from payload.config import load_config
from payload.recording.reader import LogReader
from payload.runner import run
from payload.sources.sim import SimSource


class _SourceFailingToClose(SimSource):
    def close(self) -> None:
        raise OSError("device gone while closing")


def test_a_source_that_fails_to_close_still_leaves_a_finalised_log(tmp_path: Path) -> None:
    cfg = load_config(None, ["sim.duration_s=0.2", "zenoh.enabled=false",
                             "mavlink.enabled=false", "recorder.record_events=false"])
    before = set(threading.enumerate())
    out = tmp_path / "c.mcap"
    # WHEN the source raises from close() at the end of the run
    with pytest.raises(OSError, match="device gone"):
        run(cfg, out, source=_SourceFailingToClose(cfg.sim))
    # THEN the error is not hidden, but the log was finalised and no sink thread is left
    # running (before: the sinks and the recorder were never closed)
    assert LogReader(out).summary().complete
    assert not [t for t in set(threading.enumerate()) - before if t.is_alive()]
