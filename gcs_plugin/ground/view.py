"""The live terminal view: presence, health, tracks and alerts of every vehicle as text."""

from __future__ import annotations

from typing import Any


def keep_in_view(health: dict[str, Any] | None) -> str:
    """The payload steering the vehicle (keep-in-view engaged), said loudly; else ''."""
    k = (health or {}).get("extra", {}).get("keep_in_view")
    if not k or not k.get("engaged"):
        return ""
    return (f"KEEP-IN-VIEW ENGAGED: the payload steers the vehicle ({k.get('method')}, "
            f"{k.get('state')})")


def render(snap: dict[str, Any], max_alerts: int = 8) -> str:
    """One screen of text from ``FleetState.snapshot()``."""
    lines = [f"== UAS payload ground view: {len(snap['vehicles'])} vehicle(s), "
             f"{snap['unacked']} unacknowledged alert(s), {snap['bad_messages']} bad message(s)"]
    if snap.get("journal_error"):
        lines.append(f"!! ALERT JOURNAL NOT WRITTEN: {snap['journal_error']}")
    for name, v in sorted(snap["vehicles"].items()):
        h = v["health"]
        health = ("no health report" if h is None else
                  f"{h['event_rate_hz'] / 1e6:.2f} Mev/s, discard {h['discard_fraction']:.0%}, "
                  f"recorder {h['recorder_state']}, camera {h['camera_state']}")
        lines.append(f"-- {name}: {'ALIVE' if v['alive'] else 'LOST'}  {health}  "
                     f"(gaps {v['gaps']})")
        kiv = keep_in_view(h)
        if kiv:
            lines.append(f"   {kiv}")
        for t in v["tracks"]:
            geo = t.get("geo")
            pos = (f"{geo['lat_deg']:.6f},{geo['lon_deg']:.6f}" if geo else "no fix")
            lines.append(f"   #{t['track_id']:<5} {t['status']:<9} x={t['state'][0]:6.1f} "
                         f"y={t['state'][1]:6.1f} px  {pos}  age {t['age_us'] / 1e6:.1f} s")
    pending = [a for a in snap["alerts"] if not a["acked"]][-max_alerts:]
    lines.append("-- alerts (ack <id>|all):" if pending else "-- no unacknowledged alerts")
    for a in pending:
        lines.append(f"   [{a['alert_id']}] {a['rule']}: {a['text']}")
    return "\n".join(lines)
