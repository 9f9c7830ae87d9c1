"""The alert journal: one JSON object per line, appended, flushed and fsynced per record, so
an alert the operator was shown survives a crash or power cut of the ground station.

Records: ``{"record": "alert", ...GroundAlert...}`` and ``{"record": "ack", "alert_id",
"acked_ns", "by"}``. A partial last line (cut mid-write) is skipped by :func:`read_journal`.
"""

from __future__ import annotations

import json
import os
import threading
from pathlib import Path
from typing import Any


class Journal:
    """Append-only JSON-lines file; thread-safe.

    :param path: the file (created with its directory; appended to if it exists).
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._f = open(self.path, "ab")  # noqa: SIM115 - kept open for the app's lifetime
        self._lock = threading.Lock()
        self.records = 0

    def write(self, record: dict[str, Any]) -> None:
        line = json.dumps(record, separators=(",", ":"), allow_nan=False).encode() + b"\n"
        with self._lock:
            self._f.write(line)
            self._f.flush()
            os.fsync(self._f.fileno())
            self.records += 1

    def close(self) -> None:
        with self._lock:
            if not self._f.closed:
                self._f.close()


def read_journal(path: str | Path) -> list[dict[str, Any]]:
    """Every complete record of a journal (a cut last line is ignored)."""
    out = []
    with open(path, "rb") as f:
        for line in f:
            if not line.endswith(b"\n"):
                break
            try:
                out.append(json.loads(line))
            except ValueError:
                continue
    return out
