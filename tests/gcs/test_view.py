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
