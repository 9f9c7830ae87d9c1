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
