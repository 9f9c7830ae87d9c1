"""Rotation below a file-size limit: FAT32 cards (4 GiB) and ``ulimit -f``.

Without it the write at the limit fails with EFBIG: logging stops for the rest of the flight
and the last file is left without its summary."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from pathlib import Path

from payload.recording._fs_limits import (
    FAT_MAX_FILE_BYTES,
    SizeLimit,
    effective_rotate_bytes,
    file_size_limit,
    fs_type_of,
    rotation_margin_bytes,
)

MOUNTS = """\
/dev/mmcblk0p2 / ext4 rw,noatime 0 0
tmpfs /tmp tmpfs rw,nosuid,nodev 0 0
/dev/sda1 /media/sd vfat rw,relatime,fmask=0022,dmask=0022 0 0
/dev/sdb1 /media/my\\040card msdos rw 0 0
/dev/sdc1 /media/sd/inner ext4 rw 0 0
"""


def test_mount_of_a_path_is_the_longest_mount_point_containing_it() -> None:
    assert fs_type_of(Path("/media/sd/logs/f.mcap"), MOUNTS) == ("vfat", "/media/sd")
    assert fs_type_of(Path("/media/sd"), MOUNTS) == ("vfat", "/media/sd")
    assert fs_type_of(Path("/media/sdcard/logs"), MOUNTS) == ("ext4", "/")  # not a child
    assert fs_type_of(Path("/media/sd/inner/logs"), MOUNTS) == ("ext4", "/media/sd/inner")
    assert fs_type_of(Path("/media/my card/logs"), MOUNTS) == ("msdos", "/media/my card")
    assert fs_type_of(Path("/tmp/x"), MOUNTS) == ("tmpfs", "/tmp")


def test_fat_folder_has_the_4_gib_limit_and_64_bit_ones_none(tmp_path: Path) -> None:
    fake = tmp_path / "mounts"
    fake.write_text(MOUNTS.replace("/media/sd ", f"{tmp_path} ", 1))
    lim = file_size_limit(tmp_path / "logs", str(fake))
    assert lim is not None and lim.max_bytes == FAT_MAX_FILE_BYTES == 2**32 - 1
    assert "vfat" in lim.reason and str(tmp_path) in lim.reason
    fake.write_text(MOUNTS)
    assert file_size_limit(Path("/media/sd/inner"), str(fake)) is None  # ext4, no ulimit
    assert file_size_limit(tmp_path, str(tmp_path / "missing")) is None  # no mount table


def test_effective_rotation_stays_below_the_limit_with_room_for_a_chunk() -> None:
    chunk = 4 * 2**20
    fat = SizeLimit(FAT_MAX_FILE_BYTES, "vfat")
    assert effective_rotate_bytes(0, chunk, None) == 0  # off stays off
    assert effective_rotate_bytes(10**9, chunk, None) == 10**9
    auto = effective_rotate_bytes(0, chunk, fat)
    assert auto == FAT_MAX_FILE_BYTES - rotation_margin_bytes(chunk)
    assert 3.9 * 2**30 < auto < 4 * 2**30
    assert effective_rotate_bytes(2**30, chunk, fat) == 2**30  # a smaller setting wins
    assert effective_rotate_bytes(0, chunk, SizeLimit(10_000_000, "ulimit")) == 5_000_000


def test_recorder_under_ulimit_rotates_instead_of_failing_and_loses_nothing(
        tmp_path: Path) -> None:
    """A real process limit (RLIMIT_FSIZE): the recorder writes 3x the limit. Before the
    rotation existed, the write at the limit failed (EFBIG): state failed, events lost."""
    out = tmp_path / "flight.mcap"
    code = textwrap.dedent(f"""
        import json, resource
        resource.setrlimit(resource.RLIMIT_FSIZE, (12_000_000, resource.RLIM_INFINITY))
        from payload.config.schema import RecorderConfig
        from payload.recording import McapRecorder
        from tests.recording._helpers import INFO, SENSOR, make_batches
        cfg = RecorderConfig(chunk_size_bytes=256 * 1024)
        batches = make_batches(300, 15000, seed=2)
        with McapRecorder({str(out)!r}, cfg, SENSOR, INFO, block_when_full=True) as rec:
            for b in batches:
                rec.write_batch(b)
        print(json.dumps({{"state": rec.state.value, "error": rec.error,
                           "paths": [str(p) for p in rec.paths],
                           "rotate_bytes": rec.rotate_bytes,
                           "reason": rec.size_limit.reason if rec.size_limit else None,
                           "events": sum(len(b) for b in batches)}}))
    """)
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         cwd=Path(__file__).resolve().parents[2], timeout=300)
    assert res.returncode == 0, res.stderr[-2000:]
    got = json.loads(res.stdout.strip().splitlines()[-1])
    assert got["state"] == "closed" and got["error"] is None, got
    assert "ulimit" in got["reason"] and got["rotate_bytes"] == 6_000_000
    assert len(got["paths"]) >= 3
    from payload.recording import LogReader
    for p in got["paths"]:
        assert Path(p).stat().st_size < 12_000_000
        assert LogReader(p, follow_segments=False).summary().complete
    events = sum(len(b) for b in LogReader(out).iter_batches())
    assert events == got["events"]
