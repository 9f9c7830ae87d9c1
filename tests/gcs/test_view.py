"""The terminal view says loudly when a payload steers its vehicle (keep-in-view engaged)."""

from __future__ import annotations

import time
from typing import Any

from gcs_plugin.ground.state import FleetState
from gcs_plugin.ground.view import keep_in_view, render


def _snap(kiv: dict[str, Any] | None) -> dict[str, Any]:
    health = {"event_rate_hz": 2.5e6, "discard_fraction": 0.0, "recorder_state": "open",
              "camera_state": "ok", "extra": {} if kiv is None else {"keep_in_view": kiv}}
    return {"vehicles": {"uasA": {"health": health, "alive": True, "gaps": 0, "tracks": []}},
            "unacked": 0, "bad_messages": 0, "alerts": []}


def test_an_engaged_keep_in_view_is_a_line_of_its_own() -> None:
    kiv = {"engaged": True, "method": "reposition", "state": "centred"}
    assert "   KEEP-IN-VIEW ENGAGED: the payload steers the vehicle (reposition, centred)" in \
        render(_snap(kiv)).splitlines()


def test_not_engaged_or_not_allowed_says_nothing() -> None:
    assert keep_in_view(None) == ""
    assert "KEEP-IN-VIEW" not in render(_snap({"engaged": False, "method": "roi"}))
    assert "KEEP-IN-VIEW" not in render(_snap(None))


def test_nulls_from_the_payload_show_as_unknown_not_a_crash() -> None:
    # GIVEN a health report and a track whose NaNs the payload sent as JSON null
    health = {"event_rate_hz": None, "discard_fraction": None, "recorder_state": "open",
              "camera_state": "ok", "extra": None}
    trk = {"track_id": 3, "status": "confirmed", "state": [None, 20.0, None, None],
           "geo": {"lat_deg": None, "lon_deg": 8.5}, "age_us": None}
    snap = {"vehicles": {"uasA": {"health": health, "alive": True, "gaps": 0,
                                  "tracks": [trk]}},
            "unacked": 0, "bad_messages": 0, "alerts": []}
    # WHEN the view is drawn (before: TypeError, and gcs-ground --view on exited)
    lines = render(snap).splitlines()
    # THEN each unknown number is '-', the known ones are shown
    assert "-- uasA: ALIVE  - Mev/s, discard -, recorder open, camera ok  (gaps 0)" in lines
    (row,) = [ln for ln in lines if ln.strip().startswith("#3")]
    assert "x=     - y=  20.0 px" in row and "-,8.500000" in row and "age - s" in row


def test_a_vehicle_that_cannot_be_drawn_does_not_hide_the_others_or_the_alerts() -> None:
    good = _snap(None)["vehicles"]["uasA"]
    snap = {"vehicles": {"uasA": good, "uasB": {**good, "tracks": [42]}}, "unacked": 1,
            "bad_messages": 0,
            "alerts": [{"alert_id": 1, "rule": "intruder_new", "text": "uasA: #1",
                        "acked": False}]}
    lines = render(snap).splitlines()
    assert any(ln.startswith("-- uasA: ALIVE") for ln in lines)
    assert any(ln.startswith("-- uasB: cannot show (AttributeError") for ln in lines)
    assert "   [1] intruder_new: uasA: #1" in lines


def test_a_silent_payload_and_its_old_tracks_are_marked_stale_not_shown_as_live() -> None:
    # GIVEN a payload whose token is there but that sent nothing for 12 s (its pipeline
    # hung), and another that is gone, both with the last health report and tracks heard
    snap = _snap(None)
    v = snap["vehicles"]["uasA"]
    trk = {"track_id": 3, "status": "confirmed", "state": [10.0, 20.0, 0.0, 0.0],
           "geo": None, "age_us": 2_000_000}
    v.update(tracks=[trk], silent_s=12.2, health_stale=True, health_age_s=12.4,
             tracks_stale=True, tracks_age_s=12.3)
    snap["vehicles"]["uasB"] = {**v, "alive": False, "silent_s": None}
    # WHEN the view is drawn
    lines = render(snap).splitlines()
    # THEN neither looks healthy: the silence, the report's age and the tracks' age are said
    # (before: "ALIVE  2.50 Mev/s ... recorder open, camera ok", and the tracks as if live)
    assert ("-- uasA: ALIVE BUT SILENT FOR 12 s  STALE (report 12 s old): 2.50 Mev/s, "
            "discard 0%, recorder open, camera ok  (gaps 0)") in lines
    assert "   !! STALE TRACKS: list of 12 s ago, last known positions" in lines
    assert lines[lines.index("-- uasB: LOST  STALE (report 12 s old): 2.50 Mev/s, discard 0%, "
                             "recorder open, camera ok  (gaps 0)") + 1] == \
        "   !! STALE TRACKS: list of 12 s ago (payload lost), last known positions"
    # AND fresh data is shown as before
    fresh = render(_snap(None)).splitlines()
    assert ("-- uasA: ALIVE  2.50 Mev/s, discard 0%, recorder open, camera ok  (gaps 0)"
            in fresh) and not any("STALE" in ln for ln in fresh)


def test_the_fleet_snapshot_says_what_is_stale() -> None:
    st = FleetState(stale_after_s=0.2)
    st.set_presence("uasA", True)
    st.note_seq("uasA", "Health", 0)
    st.set_health("uasA", {"recorder_state": "open"})
    st.set_tracks("uasA", 0, 0, [])
    v = st.snapshot()["vehicles"]["uasA"]
    assert (v["silent_s"], v["health_stale"], v["tracks_stale"]) == (None, False, False)
    time.sleep(0.3)  # the payload sends nothing more, its token stays
    v = st.snapshot()["vehicles"]["uasA"]
    assert v["silent_s"] > 0.2 and v["health_stale"] and v["tracks_stale"]
    assert v["tracks_age_s"] > 0.2
    # a payload that is gone: its tracks are stale at once, its silence is "lost", not this
    st.set_tracks("uasA", 1, 0, [])
    st.set_presence("uasA", False)
    v = st.snapshot()["vehicles"]["uasA"]
    assert v["tracks_stale"] and v["silent_s"] is None and not v["alive"]
