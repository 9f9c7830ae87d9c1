"""The terminal view says loudly when a payload steers its vehicle (keep-in-view engaged)."""

from __future__ import annotations

from typing import Any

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
