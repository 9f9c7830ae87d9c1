"""``payload export LOG OUT``: the arguments and the printed report."""

from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import asdict
from pathlib import Path

from payload.export import ExportReport, export_log


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("log", type=Path, help="payload MCAP log (the first file of a rotated "
                        "log brings its parts)")
    parser.add_argument("out", type=Path,
                        help="output: .geojson / .json (GeoJSON), .kml (KML 2.2) or .csv")
    parser.add_argument("--min-interval-s", type=float, default=0.2, metavar="S",
                        help="at most one point per S seconds of each path (first and last "
                             "kept); 0 keeps every logged point")
    parser.add_argument("--truth", action="store_true",
                        help="add the simulator's ground-truth target paths")
    parser.add_argument("--force", action="store_true", help="replace OUT if it exists")
    parser.add_argument("--json", action="store_true", help="print the report as JSON")


def report_text(r: ExportReport) -> str:
    lines = [f"wrote       {r.out} ({r.format.value})",
             f"tracks      {r.tracks} ({r.geolocated_tracks} geolocated, {r.image_only_tracks} "
             f"image only), {r.track_points:,} points; {r.tentative_tracks} tentative "
             "track(s) never reported, left out"]
    if r.format.value != "csv":
        lines.append(f"alerts      {r.alerts} with a position")
        lines.append(f"vehicle     {r.vehicle_points:,} points")
        if r.truth_targets:
            lines.append(f"truth       {r.truth_targets} target path(s)")
    lines += [f"warning     {w}" for w in r.warnings]
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    if not math.isfinite(args.min_interval_s) or args.min_interval_s < 0:
        print(f"payload export: error: --min-interval-s must be >= 0, got {args.min_interval_s}",
              file=sys.stderr)
        return 2
    r = export_log(args.log, args.out, args.min_interval_s, args.truth, args.force)
    if args.json:
        d = asdict(r)
        d["format"] = r.format.value
        print(json.dumps(d, indent=2))
    else:
        print(report_text(r))
    return 0
