#!/usr/bin/env python3
"""Simulator CPU-time breakdown per kernel and per Python block (exclusive thread time).

    .venv/bin/python scripts/profile_sim.py [--seconds 2] [--condition dynamic_hover ...]

Wraps the kernels (module attributes of ``_kernels`` that ``source.py`` calls through ``K.``)
and the Python methods of the step loop with ``time.thread_time`` accounting; nested calls
are subtracted from their caller, so each row is exclusive. ``loop (rest)`` is what the step
loop itself costs outside every wrapped call (noise draws, event packing, batch cutting).
The wrappers cost ~1 µs per call, charged to the caller: figures, not asserts.
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import sys
import time
from collections import defaultdict
from collections.abc import Callable
from typing import Any

from payload.config.schema import SimConfig
from payload.sources.sim import _kernels as K
from payload.sources.sim import source as S
from payload.sources.sim.bench import CONDITIONS

_excl: dict[str, float] = defaultdict(float)
_calls: dict[str, int] = defaultdict(int)
_stack: list[float] = []  # child time accumulated per open frame


def _timed(name: str, fn: Callable[..., Any]) -> Callable[..., Any]:
    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        _stack.append(0.0)
        t0 = time.thread_time()
        try:
            return fn(*args, **kwargs)
        finally:
            dt = time.thread_time() - t0
            child = _stack.pop()
            _excl[name] += dt - child
            _calls[name] += 1
            if _stack:
                _stack[-1] += dt
    return wrapper


def _patch_module(mod: Any, names: list[str], prefix: str) -> None:
    for n in names:
        if hasattr(mod, n):
            setattr(mod, n, _timed(prefix + n, getattr(mod, n)))


def _patch_class(cls: type, names: list[str]) -> None:
    for n in names:
        if n in cls.__dict__:
            setattr(cls, n, _timed(f"{cls.__name__}.{n}", cls.__dict__[n]))


def install() -> None:
    """Wrap every kernel and step-loop method the simulator has (missing names skipped)."""
    _patch_module(K, ["render_parts", "render_albedo_spans", "shade_spans", "rect_spans",
                      "dvs_spans", "noise_events", "outline_bounds", "counting_sort",
                      "part_boxes"], "K.")
    _patch_module(S, ["light_rects"], "py.")
    from payload.sources.sim.camera import PinholeCamera
    from payload.sources.sim.planner import StepPlanner
    from payload.sources.sim.scene import Scene
    from payload.sources.sim.texwin import GroundWindow
    _patch_class(S.SimSource, ["_frame", "_part_table", "_draw", "truth_at", "telemetry_at",
                               "_pose", "_camera_at", "_camera_t", "_noise", "_pack",
                               "_step_frames"])
    _patch_class(StepPlanner, ["plan"])
    _patch_class(Scene, ["lights", "parts"])
    _patch_class(GroundWindow, ["get"])
    _patch_class(PinholeCamera, ["ray_map", "rot_world_cam"])


def run(name: str, seconds: float) -> None:
    _excl.clear()
    _calls.clear()
    cfg = dataclasses.replace(SimConfig(), duration_s=seconds, **CONDITIONS[name])
    src = S.SimSource(cfg)
    it = iter(src)
    next(it)  # setup (texture, compile, pre-roll) excluded
    _excl.clear()
    _calls.clear()
    t0 = time.thread_time()
    n = 0
    for b in it:
        n += len(b)
    total = time.thread_time() - t0
    sim_s = seconds
    rest = total - sum(_excl.values())
    frames = max(src.frames, 1)
    print(f"\n{name}: {n / sim_s / 1e6:.2f} Mev/s stream, {total / sim_s:.2f} CPU-s per sim s, "
          f"{n / total / 1e6:.2f} Mev/CPU-s, {frames / sim_s:.0f} coarse steps/s, "
          f"{src.steps / sim_s:.0f} sub-steps/s")
    rows = [*sorted(_excl.items(), key=lambda kv: -kv[1]), ("loop (rest)", rest)]
    for k, v in rows:
        print(f"  {k:28s} {v / sim_s * 1e3:8.1f} ms/sim-s  {100 * v / total:5.1f} %"
              f"  {v / frames * 1e6:8.1f} us/coarse step  calls {_calls.get(k, 0)}")


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seconds", type=float, default=2.0)
    p.add_argument("--condition", action="append", choices=sorted(CONDITIONS))
    args = p.parse_args()
    install()
    for name in args.condition or list(CONDITIONS):
        run(name, args.seconds / 5 if name.endswith("_hd") else args.seconds)
    return 0


if __name__ == "__main__":
    sys.exit(main())
