"""Simulator throughput per condition: generated Mev/s on one core and real-time factor.

Setup (ground texture, numba load, pre-roll) is excluded: the clock starts after the first
batch. Figures are printed by ``payload bench`` and ``scripts/bench_sim.py``, never asserted.
"""

from __future__ import annotations

import dataclasses
import time
from typing import Any

from payload.config.schema import SimConfig
from payload.records import Lighting, MotionLevel
from payload.sources.sim.source import SimSource

CONDITIONS: dict[str, dict[str, Any]] = {
    "day_hover": dict(lighting=Lighting.DAY, motion=MotionLevel.HOVER),
    "day_patrol": dict(lighting=Lighting.DAY, motion=MotionLevel.PATROL),
    "day_aggressive": dict(lighting=Lighting.DAY, motion=MotionLevel.AGGRESSIVE,
                           vibration_amp_deg=0.2),
    "night_hover": dict(lighting=Lighting.NIGHT, motion=MotionLevel.HOVER),
    "dynamic_hover": dict(lighting=Lighting.DYNAMIC, motion=MotionLevel.HOVER),
    "day_patrol_hd": dict(lighting=Lighting.DAY, motion=MotionLevel.PATROL, width_px=1280,
                          height_px=720, focal_px=1200.0),
}


def bench_condition(name: str, seconds: float, base: SimConfig | None = None) -> dict[str, Any]:
    """Run ``seconds`` of simulated flight for one named condition; return its figures."""
    cfg = dataclasses.replace(base or SimConfig(), duration_s=seconds, **CONDITIONS[name])
    src = SimSource(cfg)
    it = iter(src)
    t_setup = time.perf_counter()
    first = next(it)
    t0 = time.perf_counter()
    c0 = time.process_time()  # CPU time too: on a shared machine wall time varies 1.5-2x
    n = 0
    for batch in it:
        n += len(batch)
    wall = time.perf_counter() - t0
    cpu = max(time.process_time() - c0, 1e-9)
    sim_s = cfg.duration_s - first.t_end_us * 1e-6
    frames = max(src.frames - 1, 1)  # whole-frame renders (coarse steps)
    return {
        "condition": name,
        "resolution": f"{cfg.width_px}x{cfg.height_px}",
        "events": n,
        "stream_Mev_per_s": n / sim_s / 1e6,
        "gen_Mev_per_s": n / wall / 1e6,
        "gen_Mev_per_cpu_s": n / cpu / 1e6,
        "cpu_s_per_sim_s": cpu / sim_s,
        "realtime_factor": sim_s / wall,
        "renders_per_s": frames / sim_s,
        "batches_per_s": max(src.steps - 1, 1) / sim_s,
        "ns_per_px_render": wall / frames / (cfg.width_px * cfg.height_px) * 1e9,
        "setup_s": t0 - t_setup,
    }


def bench_simulator(seconds: float) -> list[dict[str, Any]]:
    """Every condition of :data:`CONDITIONS` (HD for a fifth of ``seconds``)."""
    rows = []
    for name in CONDITIONS:
        dur = seconds / 5 if name.endswith("_hd") else seconds
        rows.append(bench_condition(name, max(dur, 0.05)))
    return rows
