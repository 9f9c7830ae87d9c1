"""ns/event of the clusterer on synthetic post-APM streams (figures printed, never asserted).

``python -m payload.clustering.bench [--quick]`` prints one line per case; ``bench_clusterer``
returns the same figures as a dict for ``payload bench``.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from payload.clustering.clusterer import CornerTracks, EventClusterer
from payload.config.schema import ClusterConfig
from payload.events import EventArray, EventBatch, Sensor, make_events


def synthetic_stream(n: int, sensor: Sensor, n_targets: int, noise_fraction: float,
                     rate_hz: float, seed: int = 0) -> EventArray:
    """``n`` events at ``rate_hz``: ``n_targets`` walking 10 px blobs plus uniform noise."""
    rng = np.random.default_rng(seed)
    span_us = int(n / rate_hz * 1e6)
    t = np.sort(rng.integers(0, span_us, n))
    is_noise = rng.random(n) < noise_fraction
    who = rng.integers(0, max(1, n_targets), n)
    x0 = rng.uniform(20, sensor.width_px - 20, max(1, n_targets))
    y0 = rng.uniform(20, sensor.height_px - 20, max(1, n_targets))
    v = rng.normal(0, 25e-6, (max(1, n_targets), 2))  # ~25 px/s walkers
    x = x0[who] + v[who, 0] * t + rng.normal(0, 3, n)
    y = y0[who] + v[who, 1] * t + rng.normal(0, 3, n)
    if n_targets == 0:
        is_noise[:] = True
    x = np.where(is_noise, rng.integers(0, sensor.width_px, n), x)
    y = np.where(is_noise, rng.integers(0, sensor.height_px, n), y)
    x = np.clip(np.round(x), 0, sensor.width_px - 1)
    y = np.clip(np.round(y), 0, sensor.height_px - 1)
    return make_events(t, x, y, np.ones(n))


def _run(cfg: ClusterConfig, sensor: Sensor, ev: EventArray, batch_us: int) -> dict[str, Any]:
    clu = EventClusterer(cfg, sensor)
    warm = EventClusterer(cfg, sensor)  # compile outside the timing
    warm.process(EventBatch(ev[:1000], sensor, 0, int(ev["t"][999]) + 1))
    t_end = int(ev["t"][-1]) + 1
    tracks = CornerTracks.empty()
    edges = np.searchsorted(ev["t"], np.arange(0, t_end + batch_us, batch_us))
    n_det = 0
    wall0 = time.perf_counter_ns()
    for k in range(len(edges) - 1):
        a = k * batch_us
        n_det += len(clu.process(EventBatch(ev[edges[k]:edges[k + 1]], sensor, a, a + batch_us),
                                 tracks))
    wall = time.perf_counter_ns() - wall0
    return {"ns_per_event": clu.stats.ns_per_event, "wall_ns_per_event": wall / len(ev),
            "mev_s": len(ev) / wall * 1e3, "active_clusters_end": clu.n_active,
            **clu.counters}


def bench_clusterer(n_events: int = 2_000_000, quick: bool = False) -> list[dict[str, Any]]:
    """Cases: targets + 20 % noise, pure noise (worst case), at 346x260 and 1280x720."""
    n = 200_000 if quick else n_events
    cfg = ClusterConfig(min_corner_tracks=0)
    out = []
    for sensor in (Sensor(346, 260, "davis346"), Sensor(1280, 720, "hd")):
        for name, n_t, noise, rate in (("3 targets + 20% noise, 1 Mev/s", 3, 0.2, 1e6),
                                       ("pure noise, 1 Mev/s", 0, 1.0, 1e6),
                                       ("pure noise, 100 kev/s", 0, 1.0, 1e5)):
            ev = synthetic_stream(n, sensor, n_t, noise, rate)
            r = _run(cfg, sensor, ev, 10_000)
            out.append({"sensor": f"{sensor.width_px}x{sensor.height_px}", "case": name, **r})
    return out


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m payload.clustering.bench")
    p.add_argument("--quick", action="store_true")
    p.add_argument("--events", type=int, default=2_000_000)
    args = p.parse_args(argv)
    for r in bench_clusterer(args.events, args.quick):
        print(f"{r['sensor']:>9}  {r['case']:<32} {r['ns_per_event']:7.1f} ns/ev  "
              f"{r['mev_s']:6.2f} Mev/s  clusters {r['active_clusters_end']:4d}  "
              f"created {r['created']:7d} merged {r['merged']:6d} capacity {r['capacity']}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
