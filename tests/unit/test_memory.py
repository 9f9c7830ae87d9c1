"""Resident memory readings and handing the set-up's freed heap back (payload._memory)."""

from __future__ import annotations

import subprocess
import sys
import textwrap

import numpy as np
import pytest

from payload._memory import rss_bytes, rss_mb, trim_heap

pytestmark = pytest.mark.skipif(rss_bytes() is None, reason="needs /proc")


def test_rss_follows_memory_touched_and_released() -> None:
    before = rss_bytes()
    assert before is not None and before > 10 * 2**20  # an interpreter with numpy
    block = np.ones(64 * 2**20, np.uint8)  # 64 MB, every page touched
    grown = rss_bytes()
    assert grown is not None and grown - before > 48 * 2**20
    del block
    after = rss_bytes()
    assert after is not None and grown - after > 48 * 2**20
    mb = rss_mb()
    assert mb is not None and abs(mb - after / 2**20) < 16


def test_trim_heap_returns_freed_heap_that_glibc_keeps() -> None:
    """glibc's mmap threshold rises to the size of a freed mmapped block (up to 32 MB): the
    next arrays of that size come from the heap and, once freed below a live one, stay
    resident. That is how set-up temporaries (the simulator texture's FFTs kept ~200 MB)
    outlive their use; the payload trims before it arms. In a fresh interpreter."""
    code = textwrap.dedent("""
        import numpy as np
        from payload._memory import rss_mb, trim_heap
        big = np.ones(24 * 2**20, np.uint8)
        del big  # mmapped and freed: the threshold rises to 24 MB
        arrs = [np.ones(16 * 2**20, np.uint8) for _ in range(10)]  # from the heap now
        keep = arrs[-1]  # the top of the heap stays in use
        del arrs[:-1]
        before = rss_mb()
        ok = trim_heap()
        print(before, rss_mb(), ok, int(keep[-1]))
    """)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.split()
    before, after, ok = float(out[0]), float(out[1]), out[2] == "True"
    if not ok:
        pytest.skip("not glibc: nothing to trim")
    assert out[3] == "1"  # the live array is intact
    assert before - after > 100, (before, after)  # 9 x 16 MB freed back


def test_trim_heap_keeps_live_data() -> None:
    a = np.arange(1_000_000, dtype=np.int64)
    assert isinstance(trim_heap(), bool)
    assert int(a.sum()) == 999_999 * 1_000_000 // 2


def test_another_process_is_read_by_pid_and_a_gone_one_is_none() -> None:
    import os

    from payload._memory import peak_rss_bytes

    me, by_pid = rss_bytes(), rss_bytes(os.getpid())
    assert me is not None and by_pid is not None and abs(me - by_pid) < 16 * 2**20
    peak = peak_rss_bytes(os.getpid())
    assert peak is not None and peak >= by_pid - 2**20
    child = subprocess.Popen([sys.executable, "-c", "pass"])
    child.wait()
    assert rss_bytes(child.pid) is None and peak_rss_bytes(child.pid) is None
