"""Processes as Linux's /proc lists them, for the tests that check children are gone."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path


def processes() -> Iterator[tuple[int, list[str]]]:
    """``(pid, fields)`` of every process but zombies: ``fields`` are ``/proc/<pid>/stat``
    after the command name (state, ppid, pgrp, session, ...). Processes may exit meanwhile:
    those are skipped."""
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            fields = (d / "stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if fields[0] != "Z":
            yield int(d.name), fields


def cmdline(pid: int) -> bytes:
    """The process's command line (NUL-separated), empty once it has exited."""
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes()
    except OSError:
        return b""
