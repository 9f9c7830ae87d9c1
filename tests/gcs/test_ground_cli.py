"""``gcs-ground`` start-up failures: one line saying what is wrong, exit status 2."""

from __future__ import annotations

import json
import socket

import pytest
import zenoh

from gcs_plugin.ground.cli import main
from tests.gcs._procs import free_port


def test_a_taken_http_port_is_a_clear_error(tmp_path, capsys: pytest.CaptureFixture[str]):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        rc = main(["--connect", f"tcp/127.0.0.1:{free_port()}", "--http-port", str(port),
                   "--view", "off", "--journal", str(tmp_path / "j.jsonl"),
                   "--duration-s", "0.1"])
    assert rc == 2
    err = capsys.readouterr().err
    assert f"cannot serve the operator view on 127.0.0.1:{port}" in err and "--http-port 0" in err


def test_a_taken_zenoh_listen_port_is_a_clear_error(tmp_path,
                                                    capsys: pytest.CaptureFixture[str]):
    port = free_port()
    other = zenoh.Config()
    other.insert_json5("listen/endpoints", json.dumps([f"tcp/127.0.0.1:{port}"]))
    other.insert_json5("scouting/multicast/enabled", "false")
    with zenoh.open(other):
        rc = main(["--connect", f"tcp/127.0.0.1:{free_port()}", "--listen",
                   f"tcp/127.0.0.1:{port}", "--no-http", "--view", "off",
                   "--journal", str(tmp_path / "j.jsonl"), "--duration-s", "0.1"])
    assert rc == 2
    assert "gcs-ground: cannot start" in capsys.readouterr().err


@pytest.mark.skipif(not __import__("os").path.exists("/dev/full"), reason="needs /dev/full")
def test_a_full_disk_under_the_journal_still_shows_every_alert(tmp_path):
    from gcs_plugin.ground.app import GroundApp
    from gcs_plugin.ground.rules import Fired, RulesConfig
    from gcs_plugin.ground.view import render

    # GIVEN the ground app journaling to a full disk (/dev/full: every write is ENOSPC)
    seen: list[dict] = []
    app = GroundApp([f"tcp/127.0.0.1:{free_port()}"], RulesConfig(), "/dev/full",
                    on_event=seen.append)
    try:
        # WHEN two alerts fire together, one with an unknown (NaN) position
        app._raise([Fired("intruder_new", "v1", "1", "new intruder #1", 1,
                          {"lat_deg": float("nan")}),
                    Fired("intruder_new", "v1", "2", "new intruder #2", 1)])
        acked = app.ack(None, by="test")
        snap = app.state.snapshot()
    finally:
        app.close()
    # THEN both reach the operator and the hook (before: the first write raised and both
    # were lost), the acknowledgement is kept, and the view says the journal is not written
    assert [a["text"] for a in snap["alerts"]] == ["new intruder #1", "new intruder #2"]
    assert [e["event"] for e in seen].count("alert") == 2 and len(acked) == 2
    assert "No space left" in (snap["journal_error"] or "")
    assert "ALERT JOURNAL NOT WRITTEN" in render(snap)
    assert app.journal.errors == 4 and app.journal.records == 0


def test_a_nan_from_a_publisher_does_not_stop_the_operator_page(tmp_path):
    import urllib.request

    from gcs_plugin.ground.app import GroundApp
    from gcs_plugin.ground.rules import RulesConfig
    from gcs_plugin.ground.web import WebView

    app = GroundApp([f"tcp/127.0.0.1:{free_port()}"], RulesConfig(), tmp_path / "j.jsonl")
    web = WebView(app)
    try:
        # GIVEN a health report that arrived with a NaN (json.loads takes the bare token)
        app.state.set_health("v1", json.loads('{"event_rate_hz": NaN, "discard_fraction": 0}'))
        # WHEN the page polls the state (before: every poll failed while it was there)
        with urllib.request.urlopen(web.url + "api/state", timeout=5) as r:
            body = r.read()
    finally:
        web.close()
        app.close()
    # THEN it gets strict JSON with the unknown as null
    state = json.loads(body, parse_constant=lambda c: pytest.fail(f"bare {c} in /api/state"))
    assert state["vehicles"]["v1"]["health"]["event_rate_hz"] is None


@pytest.mark.timeout(60)
def test_nans_from_the_payload_do_not_stop_the_terminal_view(tmp_path):
    import math
    import time

    from payload.config.schema import ZenohConfig
    from payload.publish.messages import Health
    from payload.publish.zenoh_pub import ZenohPublisher
    from payload.track import GeoFix
    from tests.gcs._procs import start_py, stop, wait_line
    from tests.publish.mavlink_helpers import track

    port = free_port()
    pub = ZenohPublisher(ZenohConfig(listen=(f"tcp/127.0.0.1:{port}",)), "uas1",
                         handle_sigterm=False)
    g = None
    try:
        # GIVEN gcs-ground with its terminal view on
        g, out = start_py("-m gcs_plugin.ground.cli", "--connect", f"tcp/127.0.0.1:{port}",
                          "--no-http", "--view", "on", "--view-period-s", "0.2",
                          "--duration-s", "4", "--journal", str(tmp_path / "j.jsonl"))
        # WHEN the payload's event rate and a track's latitude are NaN (null on the wire)
        seen: list[str] = []
        nan_track = track(4, 50.0, 30.0, geo=GeoFix(math.nan, 8.0, 0.0, 2.0))
        deadline = time.monotonic() + 3
        while time.monotonic() < deadline and not any("#4" in ln for ln in seen):
            pub.publish_health(Health(0, event_rate_hz=math.nan))
            pub.publish_tracks(1_000_000, [nan_track])
            wait_line(out, r"#4 ", 0.3, seen)
        # THEN the view shows them as unknown and the app runs its full time (before: a
        # TypeError ended it, exit status 1, on the first screen after the health report)
        assert any("- Mev/s" in ln for ln in seen), seen[-20:]
        (row,) = {ln for ln in seen if "#4 " in ln}
        assert "x=  50.0 y=  30.0 px  -,8.000000" in row
        assert g.wait(15) == 0
        assert wait_line(out, "Traceback", 1, seen) is None, seen[-20:]
    finally:
        if g is not None:
            stop(g)
        pub.close()


def test_a_view_that_cannot_be_drawn_is_said_and_the_app_goes_on(
        tmp_path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]):
    import io
    import sys

    from gcs_plugin.ground import view

    def broken(snap: dict) -> str:
        raise KeyError("vehicles")

    monkeypatch.setattr(view, "render", broken)
    monkeypatch.setattr(sys, "stdin", io.StringIO(""))  # no operator commands
    rc = main(["--connect", f"tcp/127.0.0.1:{free_port()}", "--no-http", "--view", "on",
               "--view-period-s", "0.1", "--duration-s", "1.0",
               "--journal", str(tmp_path / "j.jsonl")])
    assert rc == 0
    screens = [s for s in capsys.readouterr().out.split("\x1b[2J\x1b[H") if s]
    assert len(screens) >= 3
    assert all("cannot draw this screen (KeyError: 'vehicles')" in s for s in screens)
