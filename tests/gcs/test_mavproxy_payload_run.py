"""A real MAVProxy (``module load uaspayload``) against a real ``payload run`` on the
simulator, loopback UDP: the payload's own intruder alert and its TUNNEL track list reach
the module; ``payload track <id>`` reaches the payload (its log's ``/mavlink/in`` holds the
CAMERA_TRACK_POINT), is ACCEPTED, and the payload's tracking status switches to that track.

The stand-in test (``test_mavproxy.py``) stays for what a real run cannot give exactly:
the reassembly of a long chunked text, known track positions, heartbeat loss."""

from __future__ import annotations

import re
import time
from pathlib import Path

import pytest

from tests.gcs._payload import read_log, start_payload_run, terminate, wait_armed
from tests.gcs._procs import free_port, send, start_mavproxy, stop, wait_line
from tests.publish.mavlink_helpers import free_udp_port

pytest.importorskip("MAVProxy")
pytestmark = pytest.mark.slow

_ROW = r"(?:^|MAV> )([* ])#(\d+)\s+(confirmed|coasting)\s+x=([0-9.]+) y=([0-9.]+)"
CAMERA_TRACK_POINT = 2004


def _track_rows(mp, mp_out, seen: list[str], timeout_s: float, min_seq: int = 0
                ) -> tuple[dict[int, tuple[bool, float, float]], int]:
    """``payload tracks`` until a list numbered ``min_seq`` or later with a confirmed track
    is shown: (id -> (primary, x, y) of its confirmed tracks, the list's number)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        send(mp, "payload tracks")
        head = wait_line(mp_out, r"payload tracks \(sys 1 comp 100, list (\d+), .*\): (\d+)",
                         3, seen)
        rows: dict[int, tuple[bool, float, float]] = {}
        for _ in range(int(head.group(2)) if head else 0):
            row = wait_line(mp_out, _ROW, 2, seen)
            if row and row.group(3) == "confirmed":
                rows[int(row.group(2))] = (row.group(1) == "*", float(row.group(4)),
                                           float(row.group(5)))
        if rows and head and int(head.group(1)) >= min_seq:
            return rows, int(head.group(1))
        time.sleep(0.7)  # the list comes at 1 Hz
    return {}, -1


@pytest.mark.timeout(150)
def test_mavproxy_gets_alert_and_tracks_from_payload_run_and_selects_a_track(
        tmp_path: Path) -> None:
    # GIVEN MAVProxy with the module listening, and `payload run` (simulator) sending to it
    mport = free_udp_port()
    log = tmp_path / "run.mcap"
    mp, mp_out = start_mavproxy(mport)
    pl = None
    seen: list[str] = []
    pl_lines: list[str] = []
    try:
        assert wait_line(mp_out, r"Loaded module uaspayload", 20, seen), seen[-10:]
        # 60 s of flight: on a loaded machine the steps below can take tens of seconds, and
        # once the flight is over no track is left to select
        pl, pl_out = start_payload_run("mp", 60.0, log, zenoh_port=free_port(),
                                       mavlink_port=mport)
        assert wait_armed(pl_out, pl_lines), pl_lines[-20:]
        # THEN the payload's own intruder alert is shown whole by the module
        alert = wait_line(mp_out, r"PAYLOAD ALERT \[1\] ALERT \(sys 1 comp 100\): "
                          r"(Intruder #(\d+) confirmed at (-?\d+\.\d+),(-?\d+\.\d+))$", 40, seen)
        assert alert, f"no alert shown; MAVProxy said: {seen[-20:]}"
        # and it is the text the payload raised (its console echo)
        assert wait_line(pl_out, re.escape(f"ALERT [intruder_new] {alert.group(1)}"), 5,
                         pl_lines), pl_lines[-10:]

        # WHEN the operator lists the tracks, THEN the real confirmed tracks are there
        rows, _seq = _track_rows(mp, mp_out, seen, 20.0)
        assert rows, f"no confirmed track listed: {seen[-20:]}"
        assert all(0.0 <= x <= 1.0 and 0.0 <= y <= 1.0 for _p, x, y in rows.values())
        assert sum(p for p, _x, _y in rows.values()) <= 1  # at most one primary

        # WHEN the operator selects a track (a non-primary one when there is a choice)
        acked = None
        min_seq = 0
        for _attempt in range(4):  # a track can end between the list and the command
            # (after a miss, a newer list: the list comes at 1 Hz and an attempt takes a few
            # ms, so without this all four ran against the one list whose track had ended)
            rows, seq = _track_rows(mp, mp_out, seen, 10.0, min_seq)
            min_seq = seq + 1
            tid = next((t for t, (p, _x, _y) in rows.items() if not p), next(iter(rows), None))
            assert tid is not None, seen[-20:]
            send(mp, f"payload track {tid}")
            sent = wait_line(mp_out, r"payload: sent TRACK_POINT to 1/100 \[([-0-9.e]+), "
                             r"([-0-9.e]+)", 3, seen)
            assert sent, seen[-10:]
            ack = wait_line(mp_out, r"payload: TRACK_POINT (\w+)", 5, seen)
            if ack and ack.group(1) == "ACCEPTED":
                acked = (tid, (float(sent.group(1)), float(sent.group(2))))
                break
        # THEN the payload acknowledges it
        if acked is None:  # what both sides said, for a failure that is rare and load-bound
            send(mp, "payload status")
            wait_line(mp_out, r"(?!)", 2, seen)
            wait_line(pl_out, r"(?!)", 1, pl_lines)
        assert acked is not None, (f"TRACK_POINT never ACCEPTED: MAVProxy {seen[-30:]}; "
                                   f"payload {pl_lines[-15:]}")
        # and, a moment later, the module lists it as primary
        time.sleep(1.5)
        rows, _seq = _track_rows(mp, mp_out, seen, 6.0)
        if acked[0] in rows:  # (the track may have ended since)
            assert rows[acked[0]][0], (acked, rows)
        time.sleep(1.0)
    finally:
        rc = terminate(pl) if pl is not None else None
        stop(mp)
    assert rc == 0, pl_lines[-20:]

    # THEN the payload's log shows the command came in and was answered ACCEPTED
    recs = read_log(log, ["/mavlink/in", "/mavlink/out"])
    _tid, (x, y) = acked
    cmds = [d for topic, _t, d in recs if topic == "/mavlink/in"
            and d.get("mavpackettype") == "COMMAND_LONG" and d["command"] == CAMERA_TRACK_POINT]
    assert any(abs(d["param1"] - x) < 1e-3 and abs(d["param2"] - y) < 1e-3 for d in cmds), \
        (x, y, cmds)
    out = [d for topic, _t, d in recs if topic == "/mavlink/out"]
    i_ack = next((i for i, d in enumerate(out) if d.get("mavpackettype") == "COMMAND_ACK"
                  and d["command"] == CAMERA_TRACK_POINT and d["result"] == 0), None)
    assert i_ack is not None, [d for d in out if d.get("mavpackettype") == "COMMAND_ACK"]
    # and its CAMERA_TRACKING_IMAGE_STATUS right after points at the selected spot
    status = [d for d in out[i_ack:] if d.get("mavpackettype") == "CAMERA_TRACKING_IMAGE_STATUS"
              and d["tracking_status"] == 1][:20]
    assert status, "no active tracking status after the selection"
    # (the click is at the track's place in a list up to ~1 s old: a walker moves up to ~0.07
    # of the image in that time, so "at the selected spot" is within 0.1)
    assert any(abs(d["point_x"] - x) < 0.1 and abs(d["point_y"] - y) < 0.1 for d in status), \
        (x, y, status)
