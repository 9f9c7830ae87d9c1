"""The zenoh ground app against a fleet of two payload-side publisher processes on loopback:
presence, de-duplicated intruder alerts, the geofence rule firing exactly at entry,
payload lost when one is killed, the journal and acknowledgement."""

from __future__ import annotations

import json
import signal
import time

import pytest

from gcs_plugin.ground.journal import read_journal
from tests.gcs import fleet_pub_process as fleet
from tests.gcs._procs import free_port, send, start_py, stop, wait_json

ENTER_AT = 35


def _rules(tmp_path):
    fence = json.dumps(fleet.FENCE)
    p = tmp_path / "rules.toml"
    p.write_text(f"""
[intruder_new]
enabled = true
[geofence]
enabled = true
[[geofence.fence]]
name = "east field"
polygon = {fence}
[payload_lost]
enabled = true
[payload_degraded]
max_discard_fraction = 0.5
[dedup]
cooldown_s = 60
""")
    return p


@pytest.mark.timeout(90)
def test_fleet_of_two_presence_geofence_entry_loss_journal_and_ack(tmp_path):
    # GIVEN two payloads publishing at once, and the ground app connected to both
    pa, pb = free_port(), free_port()
    a, a_out = start_py("fleet_pub_process.py", "--port", str(pa), "--vehicle", "uasA",
                        "--enter-at", str(ENTER_AT))
    b, b_out = start_py("fleet_pub_process.py", "--port", str(pb), "--vehicle", "uasB",
                        "--enter-at", "100000", "--degraded-after-s", "2")
    journal = tmp_path / "journal.jsonl"
    g = None
    try:
        for out in (a_out, b_out):
            assert wait_json(out, lambda d: d.get("event") == "ready", 20), "publisher died"
        g, g_out = start_py("-m gcs_plugin.ground.cli", "--connect", f"tcp/127.0.0.1:{pa}",
                            "--connect", f"tcp/127.0.0.1:{pb}", "--rules",
                            str(_rules(tmp_path)), "--journal", str(journal), "--no-http",
                            "--view", "off", "--events", stdin=True)
        events: list[dict] = []

        def until(pred, timeout_s):
            got = wait_json(g_out, lambda d: (events.append(d), pred(d))[1], timeout_s)
            return got

        def alerts(rule, vehicle=None):
            return [e for e in events if e.get("event") == "alert" and e["rule"] == rule
                    and (vehicle is None or e["vehicle"] == vehicle)]

        # THEN both are present, and the geofence alert of uasA comes with list ENTER_AT
        fence_alert = until(lambda d: d.get("event") == "alert" and d["rule"] == "geofence",
                            30)
        assert fence_alert is not None, f"no geofence alert; events: {events[-10:]}"
        present = {e["vehicle"] for e in events if e.get("event") == "presence" and e["alive"]}
        assert present == {"uasA", "uasB"}
        det = fence_alert["detail"]
        assert fence_alert["vehicle"] == "uasA" and det["track_id"] == 1
        assert det["seq"] == ENTER_AT, "fired on another list than the first one inside"
        assert det["lon_deg"] == pytest.approx(fleet.lon_at(ENTER_AT, ENTER_AT))
        assert fleet.lon_at(ENTER_AT - 1, ENTER_AT) < fleet.FENCE_WEST < det["lon_deg"]
        # one intruder_new alert per (vehicle, track), although the payload's own alert and
        # the track list both announce it
        new = {(e["vehicle"], e["detail"]["track_id"]) for e in alerts("intruder_new")}
        assert new == {("uasA", 1), ("uasA", 2), ("uasB", 1), ("uasB", 2)}
        assert len(alerts("intruder_new")) == 4
        assert alerts("payload_degraded", "uasB"), "80 % discard on uasB did not alert"
        assert not alerts("payload_degraded", "uasA")

        # WHEN uasB is killed without cleanup
        t_kill = time.monotonic()
        b.send_signal(signal.SIGKILL)
        lost = until(lambda d: d.get("event") == "alert" and d["rule"] == "payload_lost", 20)
        # THEN its presence goes and exactly it is reported lost
        assert lost is not None and lost["vehicle"] == "uasB"
        print(f"uasB lost {time.monotonic() - t_kill:.2f} s after SIGKILL")
        assert {"event": "presence", "vehicle": "uasB", "alive": False}.items() <= \
            next(e for e in events if e.get("event") == "presence" and not e["alive"]).items()
        time.sleep(1.0)
        # the track keeps walking inside the fence: no second geofence alert (de-duplicated)
        send(g, "ack all")
        acks = []
        while (e := until(lambda d: d.get("event") == "ack", 5)) is not None:
            acks.append(e["alert_id"])
            if len(acks) == sum(1 for x in events if x.get("event") == "alert"):
                break
        assert len(alerts("geofence")) == 1
        assert not alerts("payload_lost", "uasA")
        send(g, "quit")
        assert g.wait(10) == 0
        # THEN the journal holds every alert shown and every acknowledgement
        recs = read_journal(journal)
        shown = sorted(e["alert_id"] for e in events if e.get("event") == "alert")
        assert sorted(r["alert_id"] for r in recs if r["record"] == "alert") == shown
        assert sorted(r["alert_id"] for r in recs if r["record"] == "ack") == sorted(acks)
        assert sorted(acks) == shown
    finally:
        stop(a, b, *([g] if g is not None else []))
