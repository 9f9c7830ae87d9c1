"""What the ground app does with odd input from a payload (nulls where the payload had a NaN,
messages it cannot read, a bad reply among the alert history's) and with the payload's own
degraded alerts. Real zenoh sessions on loopback (explicit endpoints, no multicast
scouting)."""

from __future__ import annotations

import json
import math
import time
import urllib.request
from pathlib import Path
from typing import Any

import pytest
import zenoh

from gcs_plugin.ground.app import GroundApp, ground_config
from gcs_plugin.ground.rules import LATE_SUFFIX, RulesConfig
from gcs_plugin.ground.view import render
from gcs_plugin.ground.web import WebView
from payload.alerts import Alert, AlertKind, Severity
from payload.publish import messages as m
from payload.publish.messages import Health
from tests.gcs._ground import publisher_and_ground
from tests.gcs._procs import free_port
from tests.publish.mavlink_helpers import wait_for


@pytest.mark.timeout(60)
def test_a_null_discard_fraction_does_not_hide_a_failed_recorder(tmp_path: Path) -> None:
    with publisher_and_ground(tmp_path) as (pub, app, _web):
        # GIVEN a payload whose recorder failed, and whose discard fraction is NaN (rate
        # control had no events to count): it arrives as null
        def degraded() -> list[str]:
            pub.publish_health(Health(0, discard_fraction=math.nan, recorder_state="failed"))
            return [a.text for a in app.state.alerts if a.rule == "payload_degraded"]
        # THEN the failed recorder is raised (before: float(None) raised in the rule, every
        # health report was a bad message, and the operator never heard of the recorder)
        assert wait_for(lambda: bool(degraded()), 10), app.state.last_bad
        assert degraded() == ["uas1: payload degraded: recorder failed"]
        assert app.state.bad_messages == 0, app.state.last_bad


class _RawPayload:
    """A plain zenoh session standing in for a payload whose messages are written by hand:
    listens on a loopback port, holds the ``alive`` token, and answers the alert history
    with ``history`` (raw envelopes)."""

    def __init__(self, history: list[bytes] | None = None) -> None:
        self.port = free_port()
        self.session = zenoh.open(ground_config([], [f"tcp/127.0.0.1:{self.port}"]))
        self.history = history or []
        self._token = self.session.liveliness().declare_token("uas/uas1/payload/alive")
        self._q = self.session.declare_queryable("uas/uas1/payload/alerts/history",
                                                 self._answer)

    def _answer(self, query: zenoh.Query) -> None:
        for raw in self.history:
            query.reply("uas/uas1/payload/alerts/history", raw)

    def put(self, suffix: str, obj: dict[str, Any]) -> None:
        self.session.put(f"uas/uas1/payload/{suffix}", json.dumps(obj).encode())

    def close(self) -> None:
        self._q.undeclare()
        self._token.undeclare()
        self.session.close()


def _alert_env(seq: int, track_id: int, version: int = 1) -> dict[str, Any]:
    env = m.envelope(m.Kind.ALERT, "uas1", 0, m.alert_body(Alert(
        seq + 1, 0, AlertKind.INTRUDER_NEW, Severity.ALERT, f"Intruder #{track_id} confirmed",
        track_id)), seq=seq, wall_time_ns=1_000 + seq, run_id="0123456789abcdef")
    env["version"] = version
    return env


@pytest.mark.timeout(60)
def test_what_was_dropped_is_said_in_the_terminal_and_the_browser_view(tmp_path: Path) -> None:
    raw = _RawPayload()
    app = GroundApp([f"tcp/127.0.0.1:{raw.port}"], RulesConfig(payload_degraded=False),
                    tmp_path / "j.jsonl")
    web = WebView(app)
    try:
        assert wait_for(lambda: "uas1" in app.state.vehicles, 10)
        # WHEN a newer payload sends track lists of a schema version this ground cannot read
        env = m.envelope(m.Kind.TRACKS, "uas1", 0, {"count": 0, "tracks": []}, seq=0)
        env["version"] = 2

        def dropped() -> bool:
            raw.put("tracks", env)
            return app.state.bad_messages > 0
        assert wait_for(dropped, 10)
        with urllib.request.urlopen(web.url + "api/state", timeout=5) as r:
            state = json.loads(r.read())
    finally:
        web.close()
        app.close()
        raw.close()
    # THEN both views say what was dropped and why (before: only a count in the terminal,
    # nothing in the browser, and the log line was wiped by the next screen)
    assert "version 2 is newer than 1" in state["last_bad"]
    assert "dropped: uas/uas1/payload/tracks: uas_payload.TrackList: version 2 is newer" \
        in render(state)


@pytest.mark.timeout(60)
def test_one_unreadable_alert_in_the_history_does_not_lose_the_others(tmp_path: Path) -> None:
    # GIVEN a payload whose alert history holds #1, an alert of a newer schema, and #3
    raw = _RawPayload([json.dumps(e).encode() for e in
                       (_alert_env(0, 1), _alert_env(1, 2, version=2), _alert_env(2, 3))])
    # WHEN a ground starts after them (its token appears: everything kept is asked for)
    app = GroundApp([f"tcp/127.0.0.1:{raw.port}"], RulesConfig(payload_degraded=False),
                    tmp_path / "j.jsonl")
    try:
        assert wait_for(lambda: len(app.state.alerts) >= 2, 10), app.state.last_bad
        time.sleep(0.5)
        texts = [a.text for a in app.state.alerts]
    finally:
        app.close()
        raw.close()
    # THEN #1 and #3 are raised late, and the one it cannot read is counted and named
    # (before: the bad reply aborted the fetch and lost #1 and #3 with it)
    assert texts == [f"uas1: Intruder #{i} confirmed{LATE_SUFFIX}" for i in (1, 3)]
    assert app.state.bad_messages == 1 and "version 2 is newer" in app.state.last_bad


@pytest.mark.timeout(60)
def test_the_payloads_own_degraded_alert_is_not_hidden_by_the_grounds(tmp_path: Path) -> None:
    with publisher_and_ground(tmp_path) as (pub, app, _web):
        def degraded() -> list[str]:
            return [a.text for a in app.state.alerts if a.rule == "payload_degraded"]
        # GIVEN the ground's own rule raised the payload's 80 % discard
        def ground_raised() -> bool:
            pub.publish_health(Health(0, discard_fraction=0.8))
            return bool(degraded())
        assert wait_for(ground_raised, 10)
        # WHEN the payload announces that its MAVLink sends fail (a condition only it checks)
        pub.publish_alert(Alert(7, 0, AlertKind.PAYLOAD_DEGRADED, Severity.WARNING,
                                "Payload degraded: MAVLink sends fail: [Errno 101]"))
        # THEN the operator is told (before: it shared the ground rule's key, still active,
        # and was suppressed)
        assert wait_for(lambda: len(degraded()) == 2, 10), degraded()
        assert degraded() == ["uas1: payload degraded: discarding 80% of events",
                              "uas1: Payload degraded: MAVLink sends fail: [Errno 101]"]
