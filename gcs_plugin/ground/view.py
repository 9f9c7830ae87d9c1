"""The live terminal view: presence, health, tracks and alerts of every vehicle as text.

Values come from the payload's JSON, where a NaN is written as null (and an older or newer
payload may leave a field out): each number is shown as ``-`` then, never taken for zero.
What the snapshot calls stale (a payload alive but silent, an old health report or track
list, the tracks of a payload gone) is said on its line: shown as it was, a payload that
stopped publishing looked healthy, its intruders where they were last."""

from __future__ import annotations

import logging
import math
from typing import Any

log = logging.getLogger(__name__)
_logged: set[str] = set()  # errors already logged: the view is drawn once a second

UNKNOWN = "-"


def num(v: Any, spec: str, scale: float = 1.0) -> str:
    """``v * scale`` formatted with ``spec``; :data:`UNKNOWN` for null, NaN or a non-number."""
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        return UNKNOWN
    return format(v * scale, spec)


def _at(seq: Any, i: int) -> Any:
    return seq[i] if isinstance(seq, list | tuple) and len(seq) > i else None


def keep_in_view(health: dict[str, Any] | None) -> str:
    """The payload steering the vehicle (keep-in-view engaged), said loudly; else ''."""
    extra = (health or {}).get("extra")
    k = extra.get("keep_in_view") if isinstance(extra, dict) else None
    if not isinstance(k, dict) or not k.get("engaged"):
        return ""
    return (f"KEEP-IN-VIEW ENGAGED: the payload steers the vehicle ({k.get('method')}, "
            f"{k.get('state')})")


def _vehicle(name: str, v: dict[str, Any]) -> list[str]:
    h = v["health"]
    health = ("no health report" if h is None else
              f"{num(h.get('event_rate_hz'), '.2f', 1e-6)} Mev/s, "
              f"discard {num(h.get('discard_fraction'), '.0%')}, "
              f"recorder {h.get('recorder_state')}, camera {h.get('camera_state')}")
    if h is not None and v.get("health_stale"):
        health = f"STALE (report {num(v.get('health_age_s'), '.0f')} s old): {health}"
    presence = "ALIVE" if v["alive"] else "LOST"
    if v["alive"] and v.get("silent_s") is not None:
        presence += f" BUT SILENT FOR {num(v['silent_s'], '.0f')} s"
    lines = [f"-- {name}: {presence}  {health}  (gaps {v['gaps']})"]
    kiv = keep_in_view(h)
    if kiv:
        lines.append(f"   {kiv}")
    if v["tracks"] and v.get("tracks_stale"):
        lines.append(f"   !! STALE TRACKS: list of {num(v.get('tracks_age_s'), '.0f')} s ago"
                     f"{'' if v['alive'] else ' (payload lost)'}, last known positions")
    for t in v["tracks"]:
        geo = t.get("geo")
        pos = (f"{num(geo.get('lat_deg'), '.6f')},{num(geo.get('lon_deg'), '.6f')}"
               if isinstance(geo, dict) else "no fix")
        state = t.get("state")
        lines.append(f"   #{t.get('track_id')!s:<5} {t.get('status')!s:<9} "
                     f"x={num(_at(state, 0), '6.1f'):>6} y={num(_at(state, 1), '6.1f'):>6} px"
                     f"  {pos}  age {num(t.get('age_us'), '.1f', 1e-6)} s")
    return lines


def render(snap: dict[str, Any], max_alerts: int = 8) -> str:
    """One screen of text from ``FleetState.snapshot()``. A vehicle whose picture cannot be
    drawn gets a line saying why (and a log record); the others and the alerts still show."""
    lines = [f"== UAS payload ground view: {len(snap['vehicles'])} vehicle(s), "
             f"{snap['unacked']} unacknowledged alert(s), {snap['bad_messages']} bad message(s)"]
    if snap["bad_messages"] and snap.get("last_bad"):
        # the count alone did not say what was dropped (a newer payload's every message),
        # and the log line saying it was wiped by the next screen
        lines.append(f"!! last message dropped: {snap['last_bad']}")
    if snap.get("journal_error"):
        lines.append(f"!! ALERT JOURNAL NOT WRITTEN: {snap['journal_error']}")
    for name, v in sorted(snap["vehicles"].items()):
        try:
            lines += _vehicle(name, v)
        except Exception as exc:  # one odd message must not hide the fleet and the alerts
            why = f"{type(exc).__name__}: {exc}"
            if why not in _logged and len(_logged) < 100:
                _logged.add(why)
                log.warning("terminal view: vehicle %s not drawn: %s", name, why)
            lines.append(f"-- {name}: cannot show ({why})")
    pending = [a for a in snap["alerts"] if not a["acked"]][-max_alerts:]
    lines.append("-- alerts (ack <id>|all):" if pending else "-- no unacknowledged alerts")
    for a in pending:
        lines.append(f"   [{a['alert_id']}] {a['rule']}: {a['text']}")
    return "\n".join(lines)
