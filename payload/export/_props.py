"""Per-feature properties shared by the export formats (a private helper of ``payload.export``)."""

from __future__ import annotations

import math
import statistics
from datetime import UTC, datetime
from typing import Any

from payload.alerts import Alert
from payload.export._collect import PathPoint, TrackPath

COORD_DECIMALS = 7  # 1e-7 deg is ~1 cm: below any fix's accuracy, and it keeps files small


def utc_iso(utc_ns: int) -> str:
    """ISO 8601 UTC with milliseconds, ``Z`` suffix (what KML's TimeSpan and GIS tools read)."""
    dt = datetime.fromtimestamp(utc_ns / 1e9, tz=UTC)
    return dt.strftime("%Y-%m-%dT%H:%M:%S.") + f"{dt.microsecond // 1000:03d}Z"


def _r(v: float, nd: int = 3) -> float | None:
    return round(v, nd) if math.isfinite(v) else None


def track_properties(tp: TrackPath) -> dict[str, Any]:
    """What an analyst reads off one track: when it was seen, how well it was placed, how
    fast it moved (stream times in s; UTC from the host clock, see ``PathPoint``)."""
    pts = tp.points
    fixes = tp.fixes
    acc = [p.horizontal_accuracy_m for p in fixes if math.isfinite(p.horizontal_accuracy_m)]
    speeds = [math.hypot(p.velocity_east_mps, p.velocity_north_mps) for p in fixes
              if math.isfinite(p.velocity_east_mps) and math.isfinite(p.velocity_north_mps)]
    return {
        "kind": "track",
        "name": f"T{tp.track_id}",
        "track_id": tp.track_id,
        "first_seen_s": pts[0].t_us / 1e6,
        "last_seen_s": pts[-1].t_us / 1e6,
        "duration_s": round((pts[-1].t_us - pts[0].t_us) / 1e6, 6),
        "first_seen_utc": utc_iso(pts[0].utc_ns),
        "last_seen_utc": utc_iso(pts[-1].utc_ns),
        "points": len(fixes),
        "ended": tp.ended,
        "hits": max(p.hits for p in pts),
        "median_accuracy_m": _r(statistics.median(acc)) if acc else None,
        "max_accuracy_m": _r(max(acc)) if acc else None,
        "mean_speed_mps": _r(statistics.fmean(speeds)) if speeds else None,
    }


def alert_properties(alert: Alert, utc_ns: int) -> dict[str, Any]:
    return {
        "kind": "alert",
        "name": alert.text,
        "alert_id": alert.alert_id,
        "alert_kind": alert.kind.value,
        "severity": alert.severity.name,
        "track_id": alert.track_id,
        "t_s": alert.t_us / 1e6,
        "utc": utc_iso(utc_ns),
    }


def path_properties(kind: str, name: str, pts: list[PathPoint], **extra: Any) -> dict[str, Any]:
    return {"kind": kind, "name": name, **extra,
            "first_s": pts[0].t_us / 1e6, "last_s": pts[-1].t_us / 1e6,
            "first_utc": utc_iso(pts[0].utc_ns), "last_utc": utc_iso(pts[-1].utc_ns),
            "points": len(pts)}
