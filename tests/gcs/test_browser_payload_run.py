"""The operator view in a real headless browser (Debian chromium via playwright-core,
``tests/gcs/browser/view_live.mjs``) against the ground app fed by a real ``payload run``
on the simulator over zenoh (loopback): a track box, the event frame, a plan-view dot and
the payload's intruder alert are shown, and the Ack button acknowledges it in the ground app
and its journal. Screenshots: ``artifacts/gcs/live_view.png``, ``live_after_ack.png``.

The stand-in test (``test_browser.py``) stays: it checks known track ids and the geofence."""

from __future__ import annotations

import json
import re
import subprocess
import time
from pathlib import Path

import pytest

from gcs_plugin.ground.journal import read_journal
from gcs_plugin.ground.rules import LATE_SUFFIX
from tests.gcs._payload import start_payload_run, terminate, wait_armed
from tests.gcs._procs import LineReader, free_port, start_py, stop, wait_json
from tests.gcs.test_browser import ARTIFACTS, BROWSER_DIR, _chromium, _npm_ci

pytestmark = pytest.mark.slow
VEHICLE = "uasLive"


@pytest.mark.timeout(180)
def test_browser_shows_track_and_alert_from_payload_run_and_acknowledges(
        tmp_path: Path) -> None:
    exe = _chromium()
    _npm_ci()
    # GIVEN `payload run` publishing over zenoh and the ground app serving its view
    zport = free_port()
    journal = tmp_path / "journal.jsonl"
    pl, pl_out = start_payload_run(VEHICLE, 45.0, tmp_path / "run.mcap", zenoh_port=zport,
                                   mavlink_port=None)
    pl_lines: list[str] = []
    g = None
    try:
        assert wait_armed(pl_out, pl_lines), pl_lines[-20:]
        g, g_out = start_py("-m gcs_plugin.ground.cli", "--connect", f"tcp/127.0.0.1:{zport}",
                            "--journal", str(journal), "--http-port", "0", "--view", "off",
                            "--events")
        ready = wait_json(g_out, lambda d: d.get("event") == "ready", 20)
        assert ready is not None and ready["url"].startswith("http://127.0.0.1:")
        # WHEN chromium opens it, reads it and clicks the Ack button of the payload's own
        # intruder alert ("Intruder #N confirmed at lat,lon"; the ground's track rule words
        # its own "new confirmed intruder #N")
        r = subprocess.run(["node", "view_live.mjs", ready["url"], str(ARTIFACTS), VEHICLE,
                            "confirmed at", exe], cwd=BROWSER_DIR, capture_output=True,
                           text=True, timeout=120)
        lines = [ln for ln in r.stdout.splitlines() if ln.startswith("{")]
        assert lines, f"harness printed nothing: {r.stdout[-1000:]} {r.stderr[-2000:]}"
        res = json.loads(lines[-1])
        assert res["ok"], f"browser check failed: {res.get('error')}"
        # THEN it showed a real track (box and plan dot), the frame, the alert and health
        assert res["track_ids"] and all(t >= 1 for t in res["track_ids"])
        assert res["plan_ids"] and res["presence"] == "ALIVE" and res["frame_width"] == 346
        assert "Mev/s" in res["health"]
        assert res["uav_markers"] == 1  # the drone itself on the plan view
        texts = [t for t in res["alert_texts"] if re.search(r"(?i)intruder #\d+", t)]
        assert texts, res["alert_texts"]
        # and the acknowledgement reached the ground app
        ack = wait_json(g_out, lambda d: d.get("event") == "ack", 10)
        assert ack == {"event": "ack", "alert_id": res["acked_id"], "by": "browser"}
        assert (ARTIFACTS / "live_view.png").stat().st_size > 10_000
        assert (ARTIFACTS / "live_after_ack.png").exists()
    finally:
        terminate(pl)
        if g is not None:
            stop(g)
    pl_lines += drain(pl_out)
    # THEN the acked alert is one the payload raised (its console echo), journaled with the ack
    recs = read_journal(journal)
    alerts = {r["alert_id"]: r for r in recs if r["record"] == "alert"}
    acked = next(r for r in recs if r["record"] == "ack")
    assert acked["alert_id"] == res["acked_id"] and acked["by"] == "browser"
    got = alerts[res["acked_id"]]
    assert got["vehicle"] == VEHICLE and got["rule"] == "intruder_new"
    assert got["detail"]["source"] == "payload", got
    # (the ground may have fetched it from the payload's alert history when the live one
    # came before its subscription: the same alert, marked late)
    assert got["detail"]["late"] == got["text"].endswith(LATE_SUFFIX)
    text = got["text"].split(": ", 1)[1].removesuffix(LATE_SUFFIX)
    assert f"ALERT [intruder_new] {text}" in [ln.rstrip() for ln in pl_lines], pl_lines[-20:]


def drain(reader: LineReader) -> list[str]:
    out = []
    while (line := reader.next(time.monotonic() + 1.0)) is not None:
        out.append(line)
    return out
