"""What track mode saves: detect-only vs detect + track modes on the same simulated streams.

``python -m payload.tracking.bench_modes [--seconds 4] [--seeds 1 2] [--json]``

Each stream (simulator, hovering and patrol, day / night / dynamic, 346x260) is generated into
memory once and run through the whole pipeline twice, as fast as possible (``payload bench``'s
``run_fast`` settings): ``modes.enabled=false`` and ``=true``. Per run: busy ns per *stream*
event of the stages track mode thins (corners, corner tracks, clustering) and of the mode
selector itself, the whole pipeline's Mev/s, the share of packages in track mode and of
full-sensor passes, and the share of APM-kept events skipped (``outside_roi``). Figures are
printed, never asserted.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from collections.abc import Sequence
from typing import Any

from payload.bench_pipeline import Stream, _config, sim_stream, warm_up
from payload.pipeline import build_pipeline
from payload.records import Lighting, MotionLevel

EXPENSIVE = ("corners", "corner_tracks", "clustering")


def run(stream: Stream, enabled: bool) -> dict[str, Any]:
    cfg = _config()
    cfg = dataclasses.replace(cfg, modes=dataclasses.replace(cfg.modes, enabled=enabled))
    pipe = build_pipeline(cfg, stream.sensor)
    n = stream.n_events
    track_pkgs = full_pkgs = pkgs = 0
    t0 = time.perf_counter_ns()
    for b in stream.batches:
        for _ in pipe.feed(b):
            pkgs += 1
            track_pkgs += int(pipe.modes.stats.gauges.get("mode", 0.0))
            full_pkgs += int(pipe.modes.stats.gauges.get("full_pass", 1.0))
    pkgs += len(pipe.flush())
    wall_ns = time.perf_counter_ns() - t0
    st = {s.name: s for s in pipe.stats()}
    row: dict[str, Any] = {"stream": stream.name, "modes": "on" if enabled else "off",
                           "Mev_s": round(n / wall_ns * 1e3, 2)}
    for name in EXPENSIVE:
        row[f"{name}_ns"] = round(st[name].busy_ns / n, 2)
    row["expensive_ns"] = round(sum(st[k].busy_ns for k in EXPENSIVE) / n, 2)
    row["modes_ns"] = round(st["modes"].busy_ns / n, 2)
    row["pipeline_ns"] = round(wall_ns / n, 1)
    row["track_pkg_frac"] = round(track_pkgs / max(pkgs, 1), 3)
    row["full_pkg_frac"] = round(full_pkgs / max(pkgs, 1), 3)
    kept = st["apm"].events_out
    row["skipped_frac"] = round(st["modes"].dropped.get("outside_roi", 0) / max(kept, 1), 3)
    row["apm_kept_frac"] = round(kept / max(n, 1), 3)
    return row


def bench_modes(seconds: float, seeds: Sequence[int],
                motions: Sequence[MotionLevel] = (MotionLevel.HOVER, MotionLevel.PATROL),
                lightings: Sequence[Lighting] = (Lighting.DAY, Lighting.NIGHT,
                                                 Lighting.DYNAMIC)) -> list[dict[str, Any]]:
    warm = sim_stream(Lighting.DAY, MotionLevel.HOVER, 346, 260, 1.0)
    warm_up(warm.sensor)
    run(warm, True)  # compiles the ROI kernel too (track mode needs ~0.1 s to start)
    rows = []
    for motion in motions:
        for lighting in lightings:
            for seed in seeds:
                s = sim_stream(lighting, motion, 346, 260, seconds, seed)
                s.name = f"{s.name}_s{seed}"
                for enabled in (False, True):
                    rows.append(run(s, enabled))
    return rows


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=4.0)
    ap.add_argument("--seeds", nargs="+", type=int, default=[1])
    ap.add_argument("--motion", nargs="+", default=["hover", "patrol"])
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    rows = bench_modes(a.seconds, a.seeds, [MotionLevel(m) for m in a.motion])
    if a.json:
        print(json.dumps(rows, indent=1))
        return 0
    keys = list(rows[0])
    print("  ".join(f"{k:>14}" if k != "stream" else f"{k:<22}" for k in keys))
    for r in rows:
        print("  ".join(f"{r[k]!s:>14}" if k != "stream" else f"{r[k]:<22}" for k in keys))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
