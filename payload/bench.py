"""``payload bench``: throughput and latency figures of every part, printed (never asserted).

Each section is a function returning rows (dicts); ``main`` prints them as tables or JSON.
Figures are for one core: numba kernels are single-threaded, the recorder's writer thread
mostly waits on compression, which releases the GIL.
"""

from __future__ import annotations

import json
import platform
from collections.abc import Callable
from typing import Any

from payload.errors import PayloadError

Rows = list[dict[str, Any]]


def _sections(quick: bool) -> list[tuple[str, Callable[[], Rows]]]:
    def sim() -> Rows:
        from payload.sources.sim.bench import bench_simulator

        return bench_simulator(1.0 if quick else 4.0)

    def recorder() -> Rows:
        from payload.recording.bench import bench_recorder

        r = bench_recorder(n_events=500_000 if quick else 5_000_000)
        if isinstance(r, list):
            return r
        n = r.get("n_events")
        return [{"compression": k, "n_events": n, **v} for k, v in r.items()
                if isinstance(v, dict)]

    def readers() -> Rows:
        from payload.sources.formats.bench import bench_readers

        rows = bench_readers()
        if not quick:
            from payload.sources.formats.bench_text import bench_readers as bench_other

            rows += bench_other()
        return rows

    def cores() -> Rows:
        from payload.bench_cores import bench_cores

        return bench_cores(quick)

    pipe_cache: dict[str, Rows] = {}

    def pipeline() -> Rows:
        from payload.bench_pipeline import bench_pipeline

        pipe_cache.update(bench_pipeline(quick))
        return pipe_cache["pipeline"]

    def pipeline_stages() -> Rows:  # filled by pipeline(); run it when asked alone
        if not pipe_cache:
            pipeline()
        return pipe_cache["pipeline_stages"]

    pub_cache: dict[str, Rows] = {}

    def publish_latency() -> Rows:
        from payload.bench_publish import bench_publish

        pub_cache.update(bench_publish(quick))
        return pub_cache["publish_latency"]

    def publish_cost() -> Rows:  # filled by publish_latency(); run it when asked alone
        if not pub_cache:
            publish_latency()
        return pub_cache["publish_cost"]

    def publish_writer() -> Rows:  # filled by publish_latency(); run it when asked alone
        if not pub_cache:
            publish_latency()
        return pub_cache["publish_writer"]

    return [("simulator", sim), ("recorder", recorder), ("readers", readers),
            ("pipeline", pipeline), ("pipeline_stages", pipeline_stages),
            ("publish_latency", publish_latency), ("publish_cost", publish_cost),
            ("publish_writer", publish_writer), ("cores", cores)]


def _table(rows: Rows) -> str:
    if not rows:
        return "  (no rows)"
    keys: list[str] = []
    for r in rows:
        keys.extend(k for k in r if k not in keys)

    def fmt(v: Any) -> str:
        if isinstance(v, float):
            return f"{v:.3g}" if abs(v) < 1000 else f"{v:,.0f}"
        return str(v)

    cells = [[fmt(r.get(k, "")) for k in keys] for r in rows]
    widths = [max(len(k), *(len(c[i]) for c in cells)) for i, k in enumerate(keys)]
    out = ["  " + "  ".join(k.ljust(w) for k, w in zip(keys, widths, strict=True))]
    out += ["  " + "  ".join(c.ljust(w) for c, w in zip(row, widths, strict=True)) for row in cells]
    return "\n".join(out)


def main(json_out: bool = False, quick: bool = False, only: list[str] | None = None) -> int:
    """``only``: section names to run (``pipeline`` also selects ``pipeline_stages``,
    ``publish`` ``publish_latency``, ``publish_cost`` and ``publish_writer``). A section
    whose rows come from another's run (``pipeline_stages``, ``publish_cost``,
    ``publish_writer``) runs that one unprinted when asked for alone."""
    sections = _sections(quick)
    names = [n for n, _ in sections]
    unknown = [o for o in only or () if not any(n == o or n.startswith(o + "_") for n in names)]
    if unknown:  # a typo ran nothing and said nothing
        raise PayloadError(f"unknown bench section(s) {unknown}; sections: {', '.join(names)}"
                           " (a prefix such as 'publish' selects publish_*)")
    results: dict[str, Any] = {"machine": {"python": platform.python_version(),
                                           "cpu": platform.processor() or platform.machine()}}
    for name, fn in sections:
        if only and not any(name == o or name.startswith(o + "_") for o in only):
            continue
        try:
            results[name] = fn()
        except ImportError as exc:  # a part not built yet is reported, not hidden
            results[name] = [{"error": f"unavailable: {exc}"}]
        if not json_out:
            print(f"== {name}")
            print(_table(results[name]), flush=True)
    if json_out:
        print(json.dumps(results, default=str))
    return 0
