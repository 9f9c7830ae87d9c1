"""The process's resident memory, and handing freed heap back to the system.

A companion computer shares its RAM with the autopilot link, the video and the OS: what the
payload holds resident is a budget, so it is logged (the loop's ``rss_mb`` in ``/stats``)
and measured over long runs (``scripts/bench_soak.py``).

glibc keeps freed memory of the main heap for reuse instead of returning it: after a large
free its mmap threshold rises (up to 32 MB), so later arrays of that size come from the heap
and stay resident once freed. The simulator's ground texture (FFTs of a 2048^2 tile) left
~200 MB resident that nothing used again (it now frees its layers as it goes, which leaves
~10 MB; other set-up work can do the same). :func:`trim_heap` returns such pages
(``malloc_trim``); it is called once, before the payload arms, never in the loop (it walks
the whole heap).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
from functools import cache
from typing import Any

_PAGE_BYTES = os.sysconf("SC_PAGE_SIZE") if hasattr(os, "sysconf") else 4096


@cache
def _libc_trim() -> Any:
    """glibc's ``malloc_trim``, or None (musl, macOS: nothing to call)."""
    name = ctypes.util.find_library("c")
    if name is None:
        return None
    try:
        fn = ctypes.CDLL(name).malloc_trim
    except (OSError, AttributeError):
        return None
    fn.argtypes = [ctypes.c_size_t]
    fn.restype = ctypes.c_int
    return fn


def trim_heap() -> bool:
    """Return the heap's free pages to the system; False where the C library cannot."""
    fn = _libc_trim()
    if fn is None:
        return False
    fn(0)
    return True


def rss_bytes(pid: int | None = None) -> int | None:
    """Resident set size of this process (or of ``pid``), or None where ``/proc`` is not
    there or the process is gone."""
    try:
        with open(f"/proc/{pid or 'self'}/statm", "rb") as f:
            return int(f.read().split()[1]) * _PAGE_BYTES
    except (OSError, ValueError, IndexError):
        return None


def peak_rss_bytes(pid: int | None = None) -> int | None:
    """Largest resident set size so far (``VmHWM``) of this process or of ``pid``."""
    try:
        with open(f"/proc/{pid or 'self'}/status", "rb") as f:
            for line in f:
                if line.startswith(b"VmHWM:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        return None
    return None


def rss_mb(pid: int | None = None) -> float | None:
    """:func:`rss_bytes` in MiB, rounded to 0.1."""
    b = rss_bytes(pid)
    return None if b is None else round(b / 2**20, 1)


__all__ = ["peak_rss_bytes", "rss_bytes", "rss_mb", "trim_heap"]
