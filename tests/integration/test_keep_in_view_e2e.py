"""Keep-in-view through the whole run loop: ``payload run`` on the simulator with the MAVLink
camera on a router-like hub, the autopilot stand-in and a pymavlink GCS that starts
keep-in-view; the simulator's real confirmed, geolocated tracks become DO_REPOSITION
commands the stand-in receives, and the log holds them with the engage notice."""

from __future__ import annotations

import threading
import time
from pathlib import Path

import pytest

from payload.config import load_config
from payload.publish.mavlink._guidance import KEEP_IN_VIEW_CMD
from payload.publish.mavlink._mav import mavlink as mav
from payload.publish.mavlink._mav import mavutil
from payload.publish.mavlink.autopilot import AutopilotStandIn
from payload.recording.reader import LogReader
from payload.runner import run
from payload.sources.sim import SimSource
from tests.publish.mavlink_helpers import UdpHub, free_udp_port

pytestmark = pytest.mark.slow
CONFIG = Path(__file__).resolve().parents[2] / "configs" / "sim_day.toml"


def _operator(hub_port: int, stop: threading.Event, acks: list[int]) -> None:
    """Sends the start every 0.3 s until the camera accepts it (it is silent until it has
    heard the autopilot, and rejects it for now until a position has arrived too), then
    only heartbeats."""
    gcs = mavutil.mavlink_connection(f"udpout:127.0.0.1:{hub_port}", source_system=255,
                                     source_component=190)
    try:
        while not stop.is_set():
            gcs.mav.heartbeat_send(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 4)
            if mav.MAV_RESULT_ACCEPTED not in acks:
                gcs.mav.command_long_send(1, 100, KEEP_IN_VIEW_CMD, 0, 1, 0, 0, 0, 0, 0, 0)
            t_end = time.monotonic() + 0.3
            while time.monotonic() < t_end:
                m = gcs.recv_match(type="COMMAND_ACK", blocking=True, timeout=0.05)
                if m is not None and m.command == KEEP_IN_VIEW_CMD:
                    acks.append(int(m.result))
    finally:
        gcs.close()


def test_a_run_with_keep_in_view_engaged_sends_repositions_to_real_tracks(tmp_path: Path
                                                                          ) -> None:
    cam_port = free_udp_port()
    hub = UdpHub(endpoints=(("127.0.0.1", cam_port),))
    cfg = load_config(CONFIG, [
        "run.duration_s=4.0", "zenoh.enabled=false", "frames.enabled=false",
        "mavlink.system_id=0", f"mavlink.connection=udpin:127.0.0.1:{cam_port}",
        "keep_in_view.enabled=true", "keep_in_view.dead_band=0.0",
        "keep_in_view.command_period_s=0.2"])
    pose = SimSource(cfg.sim).telemetry_at(0)
    ap = AutopilotStandIn(f"udpout:127.0.0.1:{hub.port}", [pose], position_hz=20,
                          attitude_hz=25)
    stop, acks = threading.Event(), []
    gcs = threading.Thread(target=_operator, args=(hub.port, stop, acks), daemon=True)
    ap.start()
    gcs.start()
    try:
        summary = run(cfg, tmp_path / "kiv.mcap")
    finally:
        stop.set()
        gcs.join(2.0)
        ap.close()
        hub.close()
    assert acks[-1] == mav.MAV_RESULT_ACCEPTED, acks
    assert set(acks) <= {mav.MAV_RESULT_ACCEPTED, mav.MAV_RESULT_TEMPORARILY_REJECTED}
    assert summary.geolocated_tracks, summary.to_text()
    assert ap.commands["DO_REPOSITION"] >= 2, ap.commands
    log = LogReader(tmp_path / "kiv.mcap")
    out = [d for _, d in log.iter_json("/mavlink/out")]
    repos = [d for d in out if d.get("mavpackettype") == "COMMAND_INT"
             and d["command"] == mav.MAV_CMD_DO_REPOSITION]
    # the stand-in got them all (the last may still have been on its way when it stopped)
    assert len(repos) - 1 <= ap.commands["DO_REPOSITION"] <= len(repos)
    # and the run's summary tells the operator what it did
    kv = summary.publish["keep_view"]
    assert kv.startswith(f"reposition, engaged 1 time(s); commands {{'reposition': "
                         f"{len(repos)}}}"), kv
    assert kv.endswith("disengaged {'payload stopping': 1}"), kv  # let go at the end
    assert all(d["frame"] == mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT and d["param2"] == 0
               for d in repos)  # never a mode change
    assert any(d.get("mavpackettype") == "STATUSTEXT" and "Keep-in-view engaged" in d["text"]
               for d in out)
    # health (log and zenoh) says the payload is steering, for the ground's views
    kiv = [h["extra"].get("keep_in_view") for _, h in log.iter_json("/health")]
    assert kiv and kiv[-1]["engaged"] and kiv[-1]["method"] == "reposition"
    acked = [d for _, d in log.iter_json("/mavlink/in") if d.get("mavpackettype") ==
             "COMMAND_ACK" and d["command"] == mav.MAV_CMD_DO_REPOSITION]
    assert acked and all(d["result"] == mav.MAV_RESULT_ACCEPTED for d in acked)
