#!/usr/bin/env python3
"""Simulator event-stream statistics per condition (a before/after check for speed work).

    .venv/bin/python scripts/sim_stats.py [--seconds 1.0] [--seeds 1 2] [--json OUT]

Per condition of ``payload.sources.sim.bench.CONDITIONS`` plus target-free still hovers:
events per second, ON share, label shares (noise / background / targets / distractors),
noise Hz per pixel, mean batch span. Rates, not identities: two implementations of the same
model agree to within seed-to-seed spread.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from typing import Any

import numpy as np

from payload.config.schema import SimConfig
from payload.records import Lighting
from payload.sources.sim.bench import CONDITIONS
from payload.sources.sim.source import SimSource

EXTRA: dict[str, dict[str, Any]] = {
    f"{light.value}_still_empty": dict(lighting=light, n_people=0, n_vehicles=0,
                                       n_distractors=0, vibration_amp_deg=0.01,
                                       hover_drift_m=0.05)
    for light in (Lighting.DAY, Lighting.NIGHT, Lighting.DYNAMIC)
}


def stats(name: str, overrides: dict[str, Any], seconds: float, seed: int) -> dict[str, Any]:
    cfg = dataclasses.replace(SimConfig(), duration_s=seconds, seed=seed, **overrides)
    n = on = 0
    counts = dict(noise=0, background=0, target=0, distractor=0)
    spans = []
    for batch, lab in SimSource(cfg).iter_labelled():
        n += len(lab)
        on += int(batch.events["p"].sum())
        counts["noise"] += int((lab == -1).sum())
        counts["background"] += int((lab == 0).sum())
        counts["target"] += int((lab > 0).sum())
        counts["distractor"] += int((lab <= -1000).sum())
        spans.append(batch.span_us)
    n_pix = cfg.width_px * cfg.height_px
    row: dict[str, Any] = {"condition": name, "seed": seed, "kev_per_s": n / seconds / 1e3,
                           "on_share": on / max(n, 1),
                           "noise_hz_per_px": counts["noise"] / seconds / n_pix,
                           "mean_span_us": float(np.mean(spans))}
    for k, v in counts.items():
        row[f"{k}_kev_per_s"] = v / seconds / 1e3
    return row


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seconds", type=float, default=1.0)
    p.add_argument("--seeds", type=int, nargs="+", default=[1, 2])
    p.add_argument("--condition", action="append", help="only these (repeatable)")
    p.add_argument("--json", help="also write the rows to this file")
    args = p.parse_args()
    table = {**CONDITIONS, **EXTRA}
    rows = []
    for name in args.condition or list(table):
        for seed in args.seeds:
            secs = args.seconds / 5 if name.endswith("_hd") else args.seconds
            r = stats(name, table[name], secs, seed)
            rows.append(r)
            print(f"{name:20s} seed {seed}  {r['kev_per_s']:8.1f} kev/s  ON {r['on_share']:.3f}"
                  f"  noise {r['noise_kev_per_s']:7.1f}  bg {r['background_kev_per_s']:7.1f}"
                  f"  tgt {r['target_kev_per_s']:7.1f}  dis {r['distractor_kev_per_s']:7.1f}"
                  f"  noise {r['noise_hz_per_px']:5.2f} Hz/px  span {r['mean_span_us']:6.0f} us",
                  flush=True)
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
