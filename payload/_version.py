"""Which software made a log or answers on a link (a private helper of the CLI, the
recorder and the publishers).

A researcher comparing flights across updates, or an operator asking what runs on a drone,
needs the package version and, for a source checkout, the commit and whether it was
modified. :func:`software` gathers them once per process (``git`` is asked with a short
timeout; an installed wheel, or a machine without git, has no commit).
"""

from __future__ import annotations

import functools
import platform
import re
import socket
import subprocess
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

from payload import __version__

_ROOT = Path(__file__).resolve().parents[1]
_GIT_TIMEOUT_S = 2.0


def _git(*args: str) -> str | None:
    try:
        out = subprocess.run(["git", "-C", str(_ROOT), *args], capture_output=True, text=True,
                             timeout=_GIT_TIMEOUT_S, check=True)
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip()


def _dist(name: str) -> str:
    try:
        return version(name)
    except PackageNotFoundError:
        return "-"


@functools.cache
def software() -> dict[str, str]:
    """``name``, ``version``, ``commit`` (12 hex digits, or "" outside a git checkout),
    ``modified`` ("true" / "false" / "" when unknown: tracked files differ from the commit),
    ``python``, ``numpy``, ``numba``, ``mcap``, ``host``; all strings (MCAP metadata holds
    strings only)."""
    commit = modified = ""
    if (_ROOT / ".git").exists():
        head = _git("rev-parse", "--short=12", "HEAD")
        if head and re.fullmatch(r"[0-9a-f]{7,40}", head):
            commit = head
            status = _git("status", "--porcelain", "--untracked-files=no")
            modified = "" if status is None else str(bool(status)).lower()
    return {"name": "uas-event-payload", "version": __version__, "commit": commit,
            "modified": modified, "python": platform.python_version(),
            "numpy": _dist("numpy"), "numba": _dist("numba"), "mcap": _dist("mcap"),
            "host": socket.gethostname()}


def describe(sw: dict[str, str] | None = None) -> str:
    """One line: ``uas-event-payload 0.1.0 (git 1a2b3c4d5e6f, modified)``."""
    sw = software() if sw is None else sw
    text = f"{sw.get('name', 'uas-event-payload')} {sw.get('version', '?')}"
    if sw.get("commit"):
        text += f" (git {sw['commit']}{', modified' if sw.get('modified') == 'true' else ''})"
    return text


def firmware_version_u32(ver: str) -> int:
    """MAVLink's firmware_version encoding of a ``major.minor.patch[.dev]`` version:
    ``(dev & 0xff) << 24 | (patch & 0xff) << 16 | (minor & 0xff) << 8 | (major & 0xff)``;
    parts that are not numbers count as 0 (``0.1.0+src``: 0.1.0)."""
    nums = []
    for part in re.split(r"[.+-]", ver)[:4]:
        nums.append(int(part) & 0xFF if part.isdigit() else 0)
    major, minor, patch, dev = [*nums, 0, 0, 0, 0][:4]
    return (dev << 24) | (patch << 16) | (minor << 8) | major
