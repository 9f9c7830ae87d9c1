"""The largest file the log's folder can take, so the recorder rotates before it.

A DAVIS346 in daylight logs ~5 MB/s of raw events: one file reaches FAT32's 4 GiB limit
after ~13 minutes. Many SD cards and USB sticks of companion computers come formatted FAT32
(``vfat``). Past the limit every write fails with EFBIG, logging stops for the rest of the
flight and the last file is cut without its summary. A process file-size limit
(``ulimit -f``, RLIMIT_FSIZE) does the same (Python ignores SIGXFSZ, so the write fails).

``os.pathconf(..., "PC_FILESIZEBITS")`` cannot tell: glibc answers 32 for every filesystem it
does not know (tmpfs included, which takes files of any size). The filesystem type comes
from the mount table instead.
"""

from __future__ import annotations

import os
import resource
from dataclasses import dataclass
from pathlib import Path

# Filesystems whose files stop at 4 GiB - 1 (FAT12/16/32 as Linux mounts them).
FAT_TYPES = frozenset({"vfat", "msdos", "fat", "umsdos"})
FAT_MAX_FILE_BYTES = 2**32 - 1


@dataclass(frozen=True)
class SizeLimit:
    """:param max_bytes: the largest file that can be written.
    :param reason: what sets it, for the operator (``"vfat filesystem at /media/sd"``)."""

    max_bytes: int
    reason: str


def _unescape(field: str) -> str:
    """Mount table fields escape space, tab, newline and backslash as octal (``\\040``)."""
    out, i = [], 0
    while i < len(field):
        if field[i] == "\\" and i + 3 < len(field) and field[i + 1:i + 4].isdigit():
            out.append(chr(int(field[i + 1:i + 4], 8)))
            i += 4
        else:
            out.append(field[i])
            i += 1
    return "".join(out)


def fs_type_of(path: Path, mounts_text: str) -> tuple[str, str] | None:
    """``(fs type, mount point)`` of the mount holding ``path`` (already resolved), from a
    ``/proc/self/mounts`` text; the longest mount point that contains it wins."""
    best: tuple[str, str] | None = None
    p = str(path)
    for line in mounts_text.splitlines():
        parts = line.split()
        if len(parts) < 3:
            continue
        mnt, fstype = _unescape(parts[1]), parts[2]
        inside = p == mnt or p.startswith(mnt.rstrip("/") + "/")
        if inside and (best is None or len(mnt) >= len(best[1])):
            best = (fstype, mnt)
    return best


def file_size_limit(folder: Path, mounts_path: str = "/proc/self/mounts") -> SizeLimit | None:
    """The smallest file-size limit on logs written in ``folder``, or None when there is
    none worth rotating for (64-bit filesystems, no process limit)."""
    limits: list[SizeLimit] = []
    soft, _ = resource.getrlimit(resource.RLIMIT_FSIZE)
    if soft != resource.RLIM_INFINITY:
        limits.append(SizeLimit(int(soft), f"process file-size limit (ulimit -f) of {soft} B"))
    try:
        with open(mounts_path, encoding="utf-8", errors="replace") as f:
            text = f.read()
    except OSError:
        text = ""
    found = fs_type_of(Path(os.path.realpath(folder)), text) if text else None
    if found is not None and found[0] in FAT_TYPES:
        limits.append(SizeLimit(FAT_MAX_FILE_BYTES, f"{found[0]} filesystem at {found[1]}"))
    return min(limits, key=lambda s: s.max_bytes) if limits else None


def rotation_margin_bytes(chunk_size_bytes: int) -> int:
    """Room kept below a limit: the rotation check runs before each item, so the file can
    still grow by the chunk being built (a large batch overshoots ``chunk_size_bytes``),
    the next one, and the summary section (chunk indexes, ~100 B per chunk)."""
    return 4 * chunk_size_bytes + 16 * 2**20


def effective_rotate_bytes(rotate_bytes: int, chunk_size_bytes: int,
                           limit: SizeLimit | None) -> int:
    """``recorder.rotate_bytes`` (0 = off), lowered so every file ends below ``limit``."""
    if limit is None:
        return rotate_bytes
    below = max(limit.max_bytes - rotation_margin_bytes(chunk_size_bytes), limit.max_bytes // 2)
    return below if rotate_bytes == 0 else min(rotate_bytes, below)
