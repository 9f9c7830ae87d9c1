"""Cost of the tracker, the tracking checker and geolocation (figures printed, never asserted).

``python -m payload.tracking.bench [--quick]`` prints one line per case; ``bench_tracking``
returns the same figures as a dict.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from payload.config.schema import GeolocationConfig, TrackCheckConfig, TrackingConfig
from payload.detection import Detection
from payload.events import EventBatch, Sensor, make_events
from payload.geolocation import Geolocator, TelemetryHistory
from payload.records import CameraModel, TelemetrySample
from payload.track import TrackStatus
from payload.tracking.checker import TrackingChecker
from payload.tracking.tracker import MultiTargetTracker

SENSOR = Sensor(346, 260, "bench")
STEP_US = 10_000


def _dets(rng: np.random.Generator, t_us: int, n_targets: int, n_clutter: int) -> list[Detection]:
    out = []
    for k in range(n_targets):  # targets on parallel lines at 60 px/s
        x = 20 + (60 * t_us * 1e-6 + 37 * k) % 300
        y = 20 + 220 * (k + 0.5) / max(n_targets, 1)
        out.append((x + rng.normal(0, 0.7), y + rng.normal(0, 0.7)))
    out += [tuple(v) for v in rng.uniform((5, 5), (341, 255), (n_clutter, 2))]
    return [Detection(t_us, (x - 5, y - 5, x + 5, y + 5), (x, y), 50, 3, 1.0) for x, y in out]


def bench_tracking(quick: bool = False) -> dict[str, Any]:
    rng = np.random.default_rng(0)
    n_up = 300 if quick else 2000
    res: dict[str, Any] = {}
    for n_t, n_c in ((1, 0), (5, 5), (20, 10)):
        tr = MultiTargetTracker(TrackingConfig(), SENSOR)
        dets = [_dets(rng, k * STEP_US, n_t, n_c) for k in range(n_up)]
        t0 = time.perf_counter_ns()
        for k, d in enumerate(dets):
            tracks = tr.process(d, k * STEP_US)
        ns = (time.perf_counter_ns() - t0) / n_up
        res[f"tracker_{n_t}t_{n_c}c_us_per_update"] = ns / 1e3
        res[f"tracker_{n_t}t_{n_c}c_live_tracks"] = len(tracks)
    # checker: 10 confirmed tracks, 100k events per package
    chk = TrackingChecker(TrackCheckConfig(), SENSOR)
    I4 = tuple(tuple(float(i == j) for j in range(4)) for i in range(4))
    from payload.track import Track
    tracks = [Track(k + 1, 0, (30.0 + 30 * k, 130.0, 0.0, 0.0), I4,  # type: ignore[arg-type]
                    (25.0 + 30 * k, 125.0, 35.0 + 30 * k, 135.0), TrackStatus.CONFIRMED, 9, 0)
              for k in range(10)]
    n_ev = 100_000
    ev = make_events(np.sort(rng.integers(0, STEP_US, n_ev)), rng.integers(0, 346, n_ev),
                     rng.integers(0, 260, n_ev), np.zeros(n_ev))
    batch = EventBatch(ev, SENSOR, 0, STEP_US)
    chk.process(batch, tracks)  # compile
    reps = 5 if quick else 30
    t0 = time.perf_counter_ns()
    for _ in range(reps):
        chk.process(batch, tracks)
    res["checker_10_tracks_ns_per_event"] = (time.perf_counter_ns() - t0) / (reps * n_ev)
    # geolocation
    cam = CameraModel(346, 260, 324.0, 324.0, 173.0, 130.0)
    geo = Geolocator(GeolocationConfig(), cam, (37.4109, -6.0016))
    hist = TelemetryHistory(TelemetrySample(t, 37.4109, -6.0016, 30.0, (0.0, 0.0, 30.0),
                                            (0.0, 0.0, 0.0), 0.01, -0.02, 0.5)
                            for t in range(0, 2_000_001, 20_000))
    n_fix = 200 if quick else 2000
    t0 = time.perf_counter_ns()
    for k in range(n_fix):
        geo.locate(Track(1, 1_000_000 + k * 100, (100.0 + k % 100, 120.0, 5.0, 2.0), I4,  # type: ignore[arg-type]
                         (95.0, 115.0, 105.0, 125.0), TrackStatus.CONFIRMED, 9, 0), hist)
    res["geolocate_us_per_fix"] = (time.perf_counter_ns() - t0) / n_fix / 1e3
    return res


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--quick", action="store_true", help="fewer repetitions")
    args = ap.parse_args(argv)
    for k, v in bench_tracking(args.quick).items():
        print(f"{k:40s} {v:10.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
