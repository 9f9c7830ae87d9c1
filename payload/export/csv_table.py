"""Tracks as a CSV table: one row per reported track point, for spreadsheets and pandas.

Unlike the map formats it keeps tracks without a ground fix (no telemetry in the log):
their rows have image positions and empty geographic columns. Times are stream time
(``t_s``, the log's clock) and the logged UTC (``utc``, the host clock).
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

from payload.export._collect import FlightPaths
from payload.export._props import COORD_DECIMALS, utc_iso

COLUMNS = ("track_id", "t_s", "utc", "status", "lat_deg", "lon_deg", "alt_m",
           "horizontal_accuracy_m", "velocity_east_mps", "velocity_north_mps", "x_px", "y_px",
           "hits", "score")


def _f(v: float, nd: int) -> str:
    return f"{v:.{nd}f}" if math.isfinite(v) else ""


def write_csv(fp: FlightPaths, out: Path) -> None:
    with out.open("w", encoding="utf-8", newline="") as f:
        w = csv.writer(f)
        w.writerow(COLUMNS)
        rows = [(p.t_us, tid, p) for tid, tp in fp.tracks.items() for p in tp.points]
        for _, tid, p in sorted(rows, key=lambda r: (r[0], r[1])):
            w.writerow((tid, f"{p.t_us / 1e6:.6f}", utc_iso(p.utc_ns), p.status,
                        _f(p.lat_deg, COORD_DECIMALS), _f(p.lon_deg, COORD_DECIMALS),
                        _f(p.alt_m, 2), _f(p.horizontal_accuracy_m, 2),
                        _f(p.velocity_east_mps, 3), _f(p.velocity_north_mps, 3),
                        _f(p.x_px, 2), _f(p.y_px, 2), p.hits, _f(p.score, 3)))
