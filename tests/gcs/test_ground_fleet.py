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


@pytest.mark.timeout(60)
def test_two_payloads_under_one_vehicle_name_are_said_once_not_taken_for_restarts(tmp_path):
    from gcs_plugin.ground.app import GroundApp
    from gcs_plugin.ground.rules import RulesConfig
    from payload.config.schema import ZenohConfig
    from payload.publish.zenoh_pub import ZenohPublisher
    from tests.publish.mavlink_helpers import track, wait_for

    def pub(port):
        return ZenohPublisher(ZenohConfig(listen=(f"tcp/127.0.0.1:{port}",), lists_max_hz=0.0),
                              "uas1", handle_sigterm=False)

    # GIVEN two drones whose payloads were both left at run.vehicle = "uas1", and the ground
    pa, pb = free_port(), free_port()
    a, b = pub(pa), pub(pb)
    events: list[dict] = []
    app = GroundApp([f"tcp/127.0.0.1:{pa}", f"tcp/127.0.0.1:{pb}"],
                    RulesConfig(payload_degraded=False, health_timeout_s=1.0),
                    tmp_path / "j.jsonl", on_event=events.append)
    try:
        def shown_x():
            v = app.state.snapshot()["vehicles"].get("uas1", {})
            return [t["state"][0] for t in v.get("tracks", [])]

        def shown_after(p, x):
            p.publish_tracks(0, [track(1, x, x)])
            time.sleep(0.05)
            return shown_x() == [x]

        assert wait_for(lambda: shown_after(a, 10.0), 10)
        assert wait_for(lambda: shown_after(b, 50.0), 10)
        # WHEN both publish their intruder #1 at 10 Hz for 2 s
        for k in range(20):
            a.publish_tracks(k * 100_000, [track(1, 10.0, 10.0)])
            b.publish_tracks(k * 100_000, [track(1, 50.0, 50.0)])
            time.sleep(0.1)
        time.sleep(0.5)
        # THEN the operator is told once that two payloads share the name; each intruder #1
        # is announced once (before: every message "restarted" the vehicle, 40 restarts and an
        # intruder alert per list), and the dropped messages are counted and named
        alerts = [e for e in events if e.get("event") == "alert"]
        rules = [e["rule"] for e in alerts]
        assert rules.count("vehicle_clash") == 1, rules
        assert rules.count("intruder_new") == 2, rules
        assert app.engine.restarts == {"uas1": 1}
        assert shown_x() == [50.0]  # the run heard last, not a flicker between the two
        snap = app.state.snapshot()
        assert snap["bad_messages"] >= 20 and "another payload" in app.state.last_bad
        # AND when the second drone stops, the first is shown again after its silence
        b.close()
        assert wait_for(lambda: shown_after(a, 10.0), 10)
    finally:
        app.close()
        a.close()
        b.close()
