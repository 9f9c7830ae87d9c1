#!/usr/bin/env python3
"""Simulator benchmark: generated Mev/s (one core) and real-time factor per condition.

    .venv/bin/python scripts/bench_sim.py [--seconds 4] [--condition day_patrol ...] [--json]
"""

from __future__ import annotations

import argparse
import json
import sys

from payload.sources.sim.bench import CONDITIONS, bench_condition


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seconds", type=float, default=4.0, help="simulated seconds per condition")
    p.add_argument("--condition", action="append", choices=sorted(CONDITIONS),
                   help="run only these (repeatable); default all")
    p.add_argument("--json", action="store_true", help="print JSON rows instead of a table")
    return p.parse_args(argv)


def main(args: argparse.Namespace) -> int:
    rows = []
    for name in args.condition or list(CONDITIONS):
        secs = args.seconds / 5 if name.endswith("_hd") else args.seconds
        row = bench_condition(name, secs)
        rows.append(row)
        if not args.json:
            print(f"{name:16s} {row['resolution']:>9s}  stream {row['stream_Mev_per_s']:6.2f} Mev/s"
                  f"  generated {row['gen_Mev_per_s']:6.2f} Mev/s"
                  f" (CPU {row['gen_Mev_per_cpu_s']:5.2f}, {row['cpu_s_per_sim_s']:5.2f} CPU-s/s)"
                  f"  real-time x{row['realtime_factor']:5.2f}"
                  f"  {row['renders_per_s']:5.0f} renders/s"
                  f"  {row['ns_per_px_render']:5.1f} ns/px/render", flush=True)
    if args.json:
        print(json.dumps(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main(parse_args()))
