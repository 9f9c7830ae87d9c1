"""``payload bench`` section ``cores``: how much work on another core slows this one.

The sinks (recorder, frames, MAVLink, zenoh) run on their own threads so that, with a free
core, the processing loop pays only its hand-offs. On a machine whose cores share execution
units (SMT siblings, or vCPUs that are hyperthreads of one host core) that is not so: a
busy sibling slows the loop's kernels themselves, and the cost of logging and publishing
(``publish_cost``) is then set by how much CPU the sinks use, not by the loop's calls into
them. This section measures it on the machine at hand, with the pipeline's own noise
filter over the 12 Mev/s benchmark stream, pinned to one core:

- ``alone``: the other cores idle (as far as this process can tell);
- ``alu_sibling``: a process on another core runs an integer loop in registers (no
  memory traffic): any slowdown is shared execution units;
- ``l2_sibling``: that process sums a 1 MB array over and over (its L2, if the cores have
  their own): slowdown is shared cache or units;
- ``dram_sibling``: it streams a 512 MB array (memory bandwidth).

The 2-vCPU VM of 2026-12-24 changed between the two within the day: at 13:40 a kernel of
the same kind (a 3x3 neighbourhood test per event, ``/tmp`` probe) ran +47 % slower beside an
ALU-bound sibling and +108 % beside an L2-bound one, ~0 % beside a memory-bound one (the
vCPUs behaved like SMT siblings of one host core), and the pipeline's loop used 44 % more
CPU per event with the sinks busy (37.5 -> 54.1 ns); at 14:40 this section measured 0-1 %
in every case and the loop 20.3 -> 24.1 ns. Read ``publish_cost`` next to this section.
Linux only (CPU affinity); elsewhere the section reports that it cannot pin.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from typing import Any

import numpy as np

Rows = list[dict[str, Any]]

_SIBLINGS = {
    "alu_sibling": (
        "import numba\n"
        "@numba.njit(cache=False)\n"
        "def spin(n):\n"
        "    a = 1\n"
        "    for i in range(n):\n"
        "        a = (a * 1103515245 + 12345) & 0xffffffff\n"
        "    return a\n"
        "spin(10)\n"
        "print('ready', flush=True)\n"
        "spin(10**12)\n"),
    "l2_sibling": ("import numpy as np\na = np.ones(2**17)\nprint('ready', flush=True)\n"
                   "while True:\n    a.sum()\n"),
    "dram_sibling": ("import numpy as np\na = np.ones(2**26)\nprint('ready', flush=True)\n"
                     "while True:\n    a.sum()\n"),
}


def _kernel_ns_per_event(ev: np.ndarray, repeats: int) -> float:
    from payload.noisefilter import _kernels

    t, x, y = ev["t"], ev["x"], ev["y"]
    keep = np.empty(len(ev), np.bool_)
    last = np.full((262, 348), -(2**62), np.int64)
    _kernels.ba_filter(t[:1000], x[:1000], y[:1000], last, 10_000, 1, keep)  # compiled
    best = float("inf")
    for _ in range(repeats):
        last.fill(-(2**62))
        c0 = time.thread_time()
        _kernels.ba_filter(t, x, y, last, 10_000, 1, keep)
        best = min(best, time.thread_time() - c0)
    return best / len(ev) * 1e9


def bench_cores(quick: bool = False) -> Rows:
    if not hasattr(os, "sched_setaffinity") or len(os.sched_getaffinity(0)) < 2:
        return [{"error": "needs Linux CPU affinity and at least 2 cores"}]
    from payload.bench_pipeline import PEAK_MEV_S, dense_stream, sim_stream
    from payload.records import Lighting, MotionLevel

    base = sim_stream(Lighting.DAY, MotionLevel.PATROL, 346, 260, 0.3 if quick else 1.0)
    stream = dense_stream(base, PEAK_MEV_S, 0.3 if quick else 1.0)
    ev = np.concatenate([b.events for b in stream.batches])
    cpus = sorted(os.sched_getaffinity(0))
    mine, other = cpus[0], cpus[1]
    saved = os.sched_getaffinity(0)
    repeats = 3 if quick else 7
    rows: Rows = []
    try:
        os.sched_setaffinity(0, {mine})
        alone = _kernel_ns_per_event(ev, repeats)
        rows.append({"case": "alone", "noise_filter_ns_per_event": round(alone, 2),
                     "slowdown_pct": 0.0, "events": len(ev)})
        for case, code in _SIBLINGS.items():
            pin = f"import os\nos.sched_setaffinity(0, {{{other}}})\n"
            proc = subprocess.Popen([sys.executable, "-c", pin + code], stdout=subprocess.PIPE,
                                    stderr=subprocess.DEVNULL, text=True)
            try:
                assert proc.stdout is not None
                proc.stdout.readline()  # "ready": compiled / allocated, now busy
                time.sleep(0.3)
                ns = _kernel_ns_per_event(ev, repeats)
            finally:
                proc.kill()
                proc.wait()
            rows.append({"case": case, "noise_filter_ns_per_event": round(ns, 2),
                         "slowdown_pct": round(100 * (ns / alone - 1), 1), "events": len(ev)})
    finally:
        os.sched_setaffinity(0, saved)
    return rows
