"""Per-stage CPU cost of ``Pipeline.process_package``: fixed µs per package and ns per event.

Usage::

    .venv/bin/python scripts/profile_package.py            # the table
    .venv/bin/python scripts/profile_package.py --dump F   # also write every package's
                                                           # detections and tracks to F (JSON)

Streams: the publish bench's 2 Mev/s stream (day patrol at 346x260, time-compressed,
re-sliced at 1 ms and packaged at a fixed 3 ms so package contents do not depend on the
machine's load), and simulated day/night/dynamic hover at 346x260 (these carry telemetry, so
the gate and the tracks use the ground frame and geolocation). CPU time is
``time.thread_time_ns`` around each stage call (the machine is shared). Per stage, a least-
squares fit ``cpu_ns = fixed + per_event * n_in`` over the packages gives the fixed µs per
package and the ns per input event (noisy on a shared machine: a neighbour's burst lands on a
few packages); ``mean`` and ``median`` are µs per package (the median resists those bursts).
``rest`` is the package time outside the stages (the detections' JSON, feedback, glue).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from payload import bench_pipeline as bp
from payload.config.schema import PackagingMode, PayloadConfig
from payload.events import EventBatch, concat_events
from payload.pipeline import Pipeline, build_pipeline
from payload.records import Lighting, MotionLevel

PKG_US = 3_000


def _config() -> PayloadConfig:
    c = bp._config()
    return dataclasses.replace(c, packaging=dataclasses.replace(
        c.packaging, mode=PackagingMode.FIXED, fixed_span_us=PKG_US))


def _reslice(stream: bp.Stream, slice_us: int) -> bp.Stream:
    ev = concat_events([b.events for b in stream.batches])
    t0, t1 = stream.batches[0].t_begin_us, stream.batches[-1].t_end_us
    edges = np.arange(t0, t1 + slice_us, slice_us)
    idx = np.searchsorted(ev["t"], edges)
    batches = [EventBatch(ev[idx[i]:idx[i + 1]], stream.sensor, int(edges[i]), int(edges[i + 1]))
               for i in range(len(edges) - 1)]
    return bp.Stream(stream.name, stream.sensor, batches, stream.note)


def _wrap(obj: Any, attr: str, key: str, acc: dict[str, list[tuple[int, int]]],
          n_in: Callable[..., int]) -> None:
    inner = getattr(obj, attr)
    rows = acc.setdefault(key, [])

    def timed(*args: Any, **kwargs: Any) -> Any:
        t0 = time.thread_time_ns()
        out = inner(*args, **kwargs)
        rows.append((time.thread_time_ns() - t0, n_in(*args, **kwargs)))
        return out

    setattr(obj, attr, timed)


def _len0(item: Any, *args: Any, **kwargs: Any) -> int:
    return len(item)


def instrument(pipe: Pipeline) -> dict[str, list[tuple[int, int]]]:
    acc: dict[str, list[tuple[int, int]]] = {}
    for name in ("noise_filter", "apm", "modes", "corners", "corner_tracks", "clustering"):
        _wrap(getattr(pipe, name), "process", name, acc, _len0)
    _wrap(pipe.gate, "process", "gate", acc, _len0)
    _wrap(pipe.tracking, "feed_package_telemetry", "telemetry", acc, _len0)
    _wrap(pipe.tracking, "process", "tracking", acc, lambda pkg, sal, dets: len(sal))
    _wrap(pipe.tracking.tracker, "process", "  tracker", acc, _len0)
    _wrap(pipe.tracking.checker, "process", "  checker", acc, _len0)
    _wrap(pipe, "process_package", "package", acc, _len0)
    return acc


def _fit(rows: list[tuple[int, int]]) -> tuple[float, float, float, float]:
    """(fixed µs/package, ns/input event) of a least-squares line, mean and median µs."""
    ns = np.array([r[0] for r in rows], dtype=np.float64)
    n = np.array([r[1] for r in rows], dtype=np.float64)
    if np.ptp(n) > 0:
        slope, icpt = np.polyfit(n, ns, 1)
    else:
        slope, icpt = 0.0, float(ns.mean())
    return float(icpt) / 1e3, float(slope), float(ns.mean()) / 1e3, float(np.median(ns)) / 1e3


def _track_json(t: Any) -> dict[str, Any]:
    d = dataclasses.asdict(t)
    d["status"] = t.status.value
    return d


def run(stream: bp.Stream, dump: list[Any] | None
        ) -> dict[str, tuple[float, float, float, float]]:
    pipe = build_pipeline(_config(), stream.sensor)
    acc = instrument(pipe)
    for b in stream.batches:
        for r in pipe.feed(b):
            if dump is not None:
                dump.append([r.package.t_end_us, [d.to_json() for d in r.detections],
                             [_track_json(t) for t in r.tracks]])
    pipe.flush()
    pkg_ns = sum(r[0] for r in acc["package"])
    stages = sum(sum(r[0] for r in acc[k]) for k in
                 ("noise_filter", "apm", "modes", "corners", "corner_tracks", "clustering",
                  "gate", "telemetry", "tracking"))
    n_pkg = len(acc["package"])
    out = {k: _fit(v) for k, v in acc.items()}
    rest = (pkg_ns - stages) / n_pkg / 1e3
    out["rest (json, glue)"] = (rest, 0.0, rest, rest)
    return out


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--dump", help="write detections and tracks per package (JSON)")
    ap.add_argument("--seconds", type=float, default=3.0)
    args = ap.parse_args()
    base = bp.sim_stream(Lighting.DAY, MotionLevel.PATROL, 346, 260, 1.0)
    bp.warm_up(base.sensor)
    streams = [_reslice(bp.dense_stream(base, 2.0, args.seconds), 1_000)]
    streams += [bp.sim_stream(li, MotionLevel.HOVER, 346, 260, 2.0)
                for li in (Lighting.DAY, Lighting.NIGHT, Lighting.DYNAMIC)]
    dumps: dict[str, list[Any]] = {}
    for s in streams:
        dump: list[Any] | None = [] if args.dump else None
        res = run(s, dump)
        if dump is not None:
            dumps[s.name] = dump
        print(f"\n{s.name} 346x260 {s.rate_mev_s:.2f} Mev/s, {PKG_US / 1e3:.0f} ms packages")
        print(f"{'stage':20s} {'fixed us/pkg':>12s} {'ns/event':>9s} {'mean us/pkg':>12s} "
              f"{'median us/pkg':>13s}")
        for k, (fixed, per, mean, med) in res.items():
            print(f"{k:20s} {fixed:12.1f} {per:9.1f} {mean:12.1f} {med:13.1f}")
    if args.dump:
        with open(args.dump, "w") as f:
            json.dump(dumps, f)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
