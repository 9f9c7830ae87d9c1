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


def test_trim_heap_returns_what_the_simulator_texture_left_resident() -> None:
    """The ground texture's FFT temporaries stay in glibc's heap once freed (~200 MB at the
    default 2048^2 tile); the payload trims before it arms. In a fresh interpreter, where
    the heap holds nothing else."""
    code = textwrap.dedent("""
        from payload._memory import rss_mb, trim_heap
        from payload.sources.sim.texture import make_ground
        levels = make_ground(3, 2048, 0.04, ((0.0, 0.0, 0.3),))
        before = rss_mb()
        ok = trim_heap()
        print(before, rss_mb(), ok)
    """)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.split()
    before, after, ok = float(out[0]), float(out[1]), out[2] == "True"
    if not ok:
        pytest.skip("not glibc: nothing to trim")
    assert before - after > 100, (before, after)


def test_trim_heap_keeps_live_data() -> None:
    a = np.arange(1_000_000, dtype=np.int64)
    assert isinstance(trim_heap(), bool)
    assert int(a.sum()) == 999_999 * 1_000_000 // 2
