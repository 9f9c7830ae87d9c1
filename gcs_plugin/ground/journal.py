"""The alert journal: one JSON object per line, appended, flushed and fsynced per record, so
an alert the operator was shown survives a crash or power cut of the ground station.

Records: ``{"record": "alert", ...GroundAlert...}``, ``{"record": "ack", "alert_id",
"acked_ns", "by"}`` and ``{"record": "payload_alert", "vehicle", "seq", "wall_time_ns"}`` (a
payload alert that reached the ground and raised nothing: its key was active, or it was a
recovery). A partial last line (cut mid-write) is skipped by :func:`read_journal`.

A restarted ground app asks the payloads' alert histories for everything kept; the alerts of
:func:`payload_alerts_in` are the ones it had, and it does not raise them again.
"""

from __future__ import annotations

import json
import os
import threading
from pathlib import Path
from typing import Any

from payload import _json


class Journal:
    """Append-only JSON-lines file; thread-safe.

    :param path: the file (created with its directory; appended to if it exists).
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        # unbuffered: a refused write leaves nothing behind for close() to fail on again
        self._f = open(self.path, "ab", buffering=0)  # noqa: SIM115 - open for the app's life
        self._lock = threading.Lock()
        self.records = 0
        self.errors = 0
        self.last_error: str | None = None
        self._cut = False  # the last failed write left part of its line in the file

    def write(self, record: dict[str, Any]) -> bool:
        """Append one record (NaN written as null); False when it could not be written (a
        full disk, a removed drive: counted in ``errors``, the text in ``last_error``). The
        caller goes on: an alert the journal cannot take must still reach the operator
        (before, the exception lost it and every alert raised with it)."""
        try:
            line = _json.dumps(record)[0] + b"\n"
        except (TypeError, ValueError) as exc:
            return self._failed(f"record not JSON: {exc}")
        with self._lock:
            if self._cut:  # a record cut by an earlier failure: end it (read_journal skips it)
                line = b"\n" + line
            try:
                done = 0
                while done < len(line):  # an unbuffered write may take part of it
                    done += self._f.write(line[done:]) or 0
                os.fsync(self._f.fileno())
            except (OSError, ValueError) as exc:  # ValueError: written after close
                self._cut = self._cut or done > 0
                return self._failed(f"{self.path}: {exc}")
            self._cut = False
            self.records += 1
        return True

    def _failed(self, why: str) -> bool:
        self.errors += 1
        self.last_error = why
        return False

    def close(self) -> None:
        with self._lock:
            if not self._f.closed:
                try:
                    self._f.close()
                except OSError as exc:
                    self._failed(f"{self.path}: {exc}")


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


def payload_alerts_in(path: str | Path) -> set[tuple[str, int, int]]:
    """``(vehicle, seq, wall_time_ns)`` of every payload alert a journal has (raised, or
    ``payload_alert`` records); empty when there is no journal yet. The pair (seq, wall
    time) names one alert of one run (``_history``)."""
    if not Path(path).is_file():  # none yet, or a device (/dev/full reads zeros for ever)
        return set()
    try:
        records = read_journal(path)
    except OSError:  # unreadable: opening it to append says why, if it matters
        return set()
    out: set[tuple[str, int, int]] = set()
    for r in records:
        if not isinstance(r, dict):
            continue
        d = r.get("detail")
        if r.get("record") == "alert" and isinstance(d, dict) and d.get("source") == "payload":
            key = (r.get("vehicle"), d.get("seq"), d.get("source_wall_ns"))
        elif r.get("record") == "payload_alert":
            key = (r.get("vehicle"), r.get("seq"), r.get("wall_time_ns"))
        else:
            continue
        vehicle, seq, wall_ns = key
        if (isinstance(vehicle, str) and isinstance(seq, int) and not isinstance(seq, bool)
                and isinstance(wall_ns, int) and not isinstance(wall_ns, bool)):
            out.add((vehicle, seq, wall_ns))
    return out
