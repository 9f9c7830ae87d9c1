"""The operator view in a real headless browser: Debian chromium driven by playwright-core
(``tests/gcs/browser/``) against the ground app fed by a running payload-side publisher.
Screenshots land in ``artifacts/gcs/`` (git-ignored)."""

from __future__ import annotations

import json
import shutil
import subprocess

import pytest

from gcs_plugin.ground.journal import read_journal
from tests.gcs import fleet_pub_process as fleet
from tests.gcs._procs import REPO, free_port, start_py, stop, wait_json

BROWSER_DIR = REPO / "tests" / "gcs" / "browser"
ARTIFACTS = REPO / "artifacts" / "gcs"


def _chromium() -> str:
    exe = shutil.which("chromium") or shutil.which("chromium-browser")
    if exe is None:
        pytest.skip("chromium is not installed (.ci/run installs it with apt-get install -y "
                    "chromium); cannot run the browser test")
    if shutil.which("node") is None or shutil.which("npm") is None:
        pytest.skip("node/npm not installed: the playwright-core harness needs them")
    return exe


def _npm_ci() -> None:
    """``npm ci`` once per package-lock (a stamp in node_modules caches it)."""
    lock = BROWSER_DIR / "package-lock.json"
    stamp = BROWSER_DIR / "node_modules" / ".ci-stamp"
    if stamp.exists() and stamp.read_text() == lock.read_text():
        return
    r = subprocess.run(["npm", "ci", "--no-audit", "--no-fund"], cwd=BROWSER_DIR,
                       capture_output=True, text=True, timeout=180)
    if r.returncode != 0:
        pytest.fail(f"npm ci failed in {BROWSER_DIR}: {r.stderr[-2000:]}")
    stamp.write_text(lock.read_text())


@pytest.mark.timeout(120)
def test_browser_shows_track_frame_and_alert_and_acknowledges(tmp_path):
    exe = _chromium()
    _npm_ci()
    # GIVEN a payload publishing and the ground app serving its view on localhost
    port = free_port()
    pub, pub_out = start_py("fleet_pub_process.py", "--port", str(port), "--vehicle", "uasA",
                            "--enter-at", "20")
    journal = tmp_path / "journal.jsonl"
    rules = tmp_path / "rules.toml"
    rules.write_text(f'[[geofence.fence]]\nname = "east field"\npolygon = {fleet.FENCE}\n')
    g = None
    try:
        assert wait_json(pub_out, lambda d: d.get("event") == "ready", 20)
        g, g_out = start_py("-m gcs_plugin.ground.cli", "--connect", f"tcp/127.0.0.1:{port}",
                            "--journal", str(journal), "--rules", str(rules), "--http-port", "0", "--view", "off",
                            "--events")
        ready = wait_json(g_out, lambda d: d.get("event") == "ready", 20)
        assert ready is not None and ready["url"].startswith("http://127.0.0.1:")
        # WHEN chromium opens it, reads it and clicks an alert's Ack button
        r = subprocess.run(["node", "view_test.mjs", ready["url"], str(ARTIFACTS), exe],
                           cwd=BROWSER_DIR, capture_output=True, text=True, timeout=90)
        lines = [ln for ln in r.stdout.splitlines() if ln.startswith("{")]
        assert lines, f"harness printed nothing: {r.stdout[-1000:]} {r.stderr[-2000:]}"
        res = json.loads(lines[-1])
        assert res["ok"], f"browser check failed: {res.get('error')}"
        # THEN it showed the track box, the frame, the alert and the health of uasA
        assert 1 in res["track_ids"] and 2 in res["track_ids"]
        assert res["presence"] == "ALIVE" and res["frame_width"] > 0
        assert any("intruder #1" in t.lower() for t in res["alert_texts"])
        assert "Mev/s" in res["health"]
        assert res["keep_in_view"].startswith("KEEP-IN-VIEW ENGAGED: the payload steers")
        # and the acknowledgement reached the ground app and its journal
        ack = wait_json(g_out, lambda d: d.get("event") == "ack", 10)
        assert ack == {"event": "ack", "alert_id": res["acked_id"], "by": "browser"}
        assert (ARTIFACTS / "view.png").stat().st_size > 10_000
        assert (ARTIFACTS / "after_ack.png").exists()
    finally:
        stop(pub, *([g] if g is not None else []))
    recs = read_journal(journal)
    assert {"record": "ack", "alert_id": res["acked_id"], "by": "browser"}.items() <= \
        next(r for r in recs if r["record"] == "ack").items()


@pytest.mark.timeout(120)
def test_nulls_from_the_payload_do_not_freeze_the_page(tmp_path):
    import math

    from payload.publish.messages import Health
    from payload.track import GeoFix
    from tests.gcs._ground import publisher_and_ground
    from tests.publish.mavlink_helpers import track, wait_for

    exe = _chromium()
    _npm_ci()
    with publisher_and_ground(tmp_path) as (pub, app, web):
        # GIVEN a payload whose event rate, uptime and a track's latitude are NaN: null in
        # its JSON
        def heard() -> bool:
            pub.publish_health(Health(0, event_rate_hz=math.nan, uptime_s=math.nan))
            pub.publish_tracks(1_000_000, [track(4, 50.0, 30.0,
                                                 geo=GeoFix(math.nan, 8.0, 0.0, 2.0))])
            v = app.state.snapshot()["vehicles"].get("uas1")
            return v is not None and bool(v["tracks"]) and v["health"] is not None
        assert wait_for(heard, 15)
        assert app.state.snapshot()["vehicles"]["uas1"]["health"]["uptime_s"] is None
        # WHEN chromium shows the operator page
        r = subprocess.run(["node", "view_nulls.mjs", web.url, exe], cwd=BROWSER_DIR,
                           capture_output=True, text=True, timeout=90)
    lines = [ln for ln in r.stdout.splitlines() if ln.startswith("{")]
    assert lines, f"harness printed nothing: {r.stdout[-1000:]} {r.stderr[-2000:]}"
    res = json.loads(lines[-1])
    # THEN the unknowns read '-', nothing threw, and the page went on polling (before:
    # `null.toFixed` threw in every poll, the track table never filled and the header said
    # "ground app unreachable")
    assert res["ok"], f"page check failed: {res.get('error')} (summary {res.get('summary')})"
    assert res["page_errors"] == []
    # (the browser asks for /favicon.ico: a 404, not the page's doing)
    assert [e for e in res["console_errors"] if "Failed to load resource" not in e] == []
    assert "x 50 y 30 px" in res["row"] and "-, 8.000000" in res["row"]
    assert "events - Mev/s" in res["health"] and "up - s" in res["health"]
    assert res["summary"].startswith("1/1 payloads alive") and "NOT SHOWN" not in res["summary"]
    assert res["alerts"] >= 1


@pytest.mark.timeout(120)
def test_a_payload_that_stopped_publishing_does_not_look_healthy_in_the_page(tmp_path):
    from gcs_plugin.ground.app import GroundApp
    from gcs_plugin.ground.rules import RulesConfig
    from gcs_plugin.ground.web import WebView
    from payload.config.schema import ZenohConfig
    from payload.publish.messages import Health
    from payload.publish.zenoh_pub import ZenohPublisher
    from payload.track import GeoFix
    from tests.publish.mavlink_helpers import track, wait_for

    exe = _chromium()
    _npm_ci()
    port = free_port()
    pub = ZenohPublisher(ZenohConfig(listen=(f"tcp/127.0.0.1:{port}",)), "uas1",
                         handle_sigterm=False)
    app = GroundApp([f"tcp/127.0.0.1:{port}"], RulesConfig(health_timeout_s=0.5),
                    tmp_path / "j.jsonl")
    web = WebView(app)
    try:
        # GIVEN a payload that reported a healthy state and a geolocated intruder
        def heard() -> bool:
            pub.publish_health(Health(0, recorder_state="open", camera_state="ok"))
            pub.publish_tracks(1_000_000, [track(4, 50.0, 30.0,
                                                 geo=GeoFix(47.4, 8.5, 0.0, 2.0))])
            v = app.state.snapshot()["vehicles"].get("uas1")
            return v is not None and v["alive"] and bool(v["tracks"]) and bool(v["health"])
        assert wait_for(heard, 15)
        # WHEN it stops publishing (its pipeline hung; its zenoh session, and so its token,
        # lives on) for longer than the health timeout
        assert wait_for(
            lambda: app.state.snapshot()["vehicles"]["uas1"]["last_msg_age_s"] > 0.8, 5)
        r = subprocess.run(["node", "view_stale.mjs", web.url, exe], cwd=BROWSER_DIR,
                           capture_output=True, text=True, timeout=90)
    finally:
        web.close()
        app.close()
        pub.close()
    lines = [ln for ln in r.stdout.splitlines() if ln.startswith("{")]
    assert lines, f"harness printed nothing: {r.stdout[-1000:]} {r.stderr[-2000:]}"
    res = json.loads(lines[-1])
    assert res["ok"], f"page check failed: {res.get('error')}"
    # THEN the page says so: silent, an old report, old tracks (before: a green ALIVE, the
    # last report as it was, and the intruder's box and plan dot as if live)
    assert res["presence"].startswith("ALIVE BUT SILENT FOR ") and "lost" in res["presence_class"]
    assert res["health"].startswith("STALE (report ")
    assert res["tracks_stale"].startswith("STALE TRACKS: list of ")
    assert "stale" in res["box_class"].split() and "stale" in res["dot_class"].split()
    assert res["page_errors"] == []
