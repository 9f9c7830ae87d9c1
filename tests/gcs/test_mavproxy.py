"""A real MAVProxy (headless, ``module load uaspayload``) against a running payload-side
process (``MavlinkCamera`` with synthetic tracks) on loopback UDP."""

from __future__ import annotations

import pytest

from tests.gcs._procs import free_port, send, start_mavproxy, start_py, stop, wait_json, wait_line

pytest.importorskip("MAVProxy")


@pytest.mark.timeout(90)
def test_mavproxy_module_shows_alerts_tracks_selects_a_track_and_warns_on_silence():
    # GIVEN MAVProxy with the module listening, and the payload sending to it
    port = free_port()
    mp, mp_out = start_mavproxy(port)
    assert wait_line(mp_out, r"Loaded module uaspayload", 20), "module did not load"
    pl, pl_out = start_py("mav_payload_process.py", "--port", str(port), "--max-s", "60",
                          "--alerts", "2", "--alert-delay-s", "1.5")
    seen: list[str] = []
    try:
        assert wait_json(pl_out, lambda d: d.get("event") == "ready", 20)
        # THEN the payload's alerts are shown by the module, the long one reassembled whole
        m1 = wait_line(mp_out, r"PAYLOAD ALERT \[1\] ALERT \(sys 1 comp 100\): (.*)$", 15, seen)
        assert m1, f"no alert shown; MAVProxy said: {seen[-20:]}"
        assert m1.group(1).endswith("near the east fence"), m1.group(1)
        assert wait_line(mp_out, r"PAYLOAD ALERT \[2\] .*Intruder #2 new", 10, seen)

        # WHEN the operator lists the tracks
        send(mp, "payload tracks")
        # THEN all three arrive with position and age; 5 has its fix
        rows: dict[str, str] = {}
        while len(rows) < 3:
            m = wait_line(mp_out, r"^([* ])#(\d+)\s+confirmed (.*)$", 5, seen)
            assert m, f"track rows missing: {seen[-10:]}"
            rows[m.group(2)] = m.group(1) + m.group(3)
        assert set(rows) == {"3", "5", "8"}
        assert rows["3"].startswith("*")  # oldest = automatic primary
        assert "lat=47.397700 lon=8.545600" in rows["5"] and "no fix" in rows["8"]
        assert "x=0.867 y=0.846" in rows["8"] and "age=" in rows["8"]

        # WHEN the operator selects track 8
        send(mp, "payload track 8")
        # THEN the command reaches the payload, which makes 8 primary and acknowledges
        cmd = wait_json(pl_out, lambda d: d.get("event") == "command", 10)
        assert cmd is not None and cmd["command"] == 2004
        assert cmd["params"][0] == pytest.approx(300 / 346, abs=1e-3)
        assert wait_json(pl_out, lambda d: d.get("event") == "primary", 5) == \
            {"event": "primary", "track_id": 8}
        assert wait_line(mp_out, r"payload: TRACK_POINT ACCEPTED", 5, seen), seen[-10:]

        # WHEN the operator releases it, and acknowledges the alerts
        send(mp, "payload track stop")
        assert wait_line(mp_out, r"payload: STOP_TRACKING ACCEPTED", 5, seen), seen[-10:]
        assert wait_json(pl_out, lambda d: d.get("event") == "primary", 5)["track_id"] == 3
        # WHEN the operator asks for keep-in-view, which this payload's config does not allow
        send(mp, "payload keep on")
        # THEN the payload refuses it (test_keep_in_view_link flies it where allowed)
        assert wait_line(mp_out, r"payload: KEEP_IN_VIEW DENIED", 5, seen), seen[-10:]
        send(mp, "payload ack 1")
        assert wait_line(mp_out, r"payload: alert 1 acknowledged", 5, seen)
        send(mp, "payload alerts")
        assert wait_line(mp_out, r"payload: 1 unacknowledged alert", 5, seen)

        # WHEN the payload dies, THEN the module warns after its heartbeat timeout
        send(mp, "payload set timeout 1.5")
        stop(pl)
        assert wait_line(mp_out, r"PAYLOAD WARNING: no heartbeat from component 100", 8, seen)
    finally:
        stop(pl, mp)
