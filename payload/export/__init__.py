"""``payload export``: a flight log's intruder tracks, alerts and vehicle path for maps and
spreadsheets (GeoJSON, KML, CSV; see ``docs/export.md``).

>>> report = export_log("logs/flight.mcap", Path("flight.geojson"))   # doctest: +SKIP
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import Enum
from pathlib import Path

from payload._files import replaced_when_complete
from payload.errors import PayloadError
from payload.export._collect import FlightPaths, collect


class ExportFormat(str, Enum):
    GEOJSON = "geojson"
    KML = "kml"
    CSV = "csv"


_SUFFIXES = {".geojson": ExportFormat.GEOJSON, ".json": ExportFormat.GEOJSON,
             ".kml": ExportFormat.KML, ".csv": ExportFormat.CSV}


class ExportError(PayloadError):
    """The export cannot be written (unknown format, output in the way)."""


def format_for(out: Path) -> ExportFormat:
    """The format an output path asks for, by its extension."""
    fmt = _SUFFIXES.get(out.suffix.lower())
    if fmt is None:
        raise ExportError(f"{out}: unknown export format {out.suffix or '(no extension)'!r}; "
                          f"use one of {', '.join(sorted(_SUFFIXES))}")
    return fmt


@dataclass
class ExportReport:
    out: str
    format: ExportFormat
    tracks: int  # reported tracks in the output
    geolocated_tracks: int
    image_only_tracks: int  # no ground fix: only in a CSV
    track_points: int  # points written (after thinning)
    alerts: int
    vehicle_points: int
    truth_targets: int
    tentative_tracks: int  # never reported: left out
    damage: str | None = None
    warnings: list[str] = field(default_factory=list)


def _report(fp: FlightPaths, out: Path, fmt: ExportFormat) -> ExportReport:
    csv = fmt is ExportFormat.CSV
    geo = fp.geolocated_tracks
    written = list(fp.tracks.values()) if csv else geo
    warnings = list(fp.warnings)
    if not csv and not geo and not fp.vehicle and not fp.alerts and not fp.truth:
        warnings.append("nothing in the log has a ground position (no telemetry, no "
                        "geolocated track): the map is empty")
    if not csv and fp.image_only_tracks:
        warnings.append(f"{len(fp.image_only_tracks)} track(s) have no ground position (no "
                        "telemetry in the log): not on the map; a .csv export lists them "
                        "with image positions")
    return ExportReport(
        out=str(out), format=fmt, tracks=len(written), geolocated_tracks=len(geo),
        image_only_tracks=len(fp.image_only_tracks),
        track_points=sum(len(tp.points if csv else tp.fixes) for tp in written),
        alerts=0 if csv else len(fp.alerts), vehicle_points=0 if csv else len(fp.vehicle),
        truth_targets=0 if csv else len(fp.truth), tentative_tracks=fp.tentative_tracks,
        damage=fp.damage, warnings=warnings)


def export_log(log: str | Path, out: Path, min_interval_s: float = 0.2, truth: bool = False,
               force: bool = False) -> ExportReport:
    """Write ``log``'s paths to ``out`` in the format its extension names.

    The file is written beside ``out`` and renamed over it when complete: a failed export
    leaves no partial file. ``out`` must not be the log, nor (without ``force``) exist.
    """
    fmt = format_for(out)  # before reading a long log
    if out.exists():
        if out.resolve() == Path(log).resolve():
            raise ExportError(f"{out}: is the log itself; write the export to another file")
        if not force:
            raise ExportError(f"{out}: exists; give --force to replace it")
    fp = collect(log, min_interval_s, truth)
    from payload.export.csv_table import write_csv
    from payload.export.geojson import write_geojson
    from payload.export.kml import write_kml

    writer = {ExportFormat.GEOJSON: write_geojson, ExportFormat.KML: write_kml,
              ExportFormat.CSV: write_csv}[fmt]
    out.parent.mkdir(parents=True, exist_ok=True)
    with replaced_when_complete(out, "exporting", inputs=(log,)) as part:
        writer(fp, part)
    return _report(fp, out, fmt)


__all__ = ["ExportError", "ExportFormat", "ExportReport", "FlightPaths", "collect",
           "export_log", "format_for"]
