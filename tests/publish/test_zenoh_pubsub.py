"""Cross-process zenoh: a payload stand-in publishes, a plain zenoh listener (its own
process and session, connecting to the stand-in's tcp/127.0.0.1 endpoint) checks every
message kind, the status/config queryables and the liveliness token."""

from __future__ import annotations

import signal
import subprocess
import time

import pytest

from payload import __version__
from payload.publish import messages as m
from tests.publish._procs import free_port, start_listener, start_publisher

KINDS = {"tracks": m.Kind.TRACKS, "detections": m.Kind.DETECTIONS, "alerts": m.Kind.ALERT,
         "health": m.Kind.HEALTH, "frames": m.Kind.FRAME}


def _stop(*procs: subprocess.Popen[str]) -> None:
    for p in procs:
        if p.poll() is None:
            p.kill()
        p.wait(5)


@pytest.mark.timeout(60)
def test_listener_in_another_process_gets_every_kind_and_sees_token_vanish_on_kill():
    # GIVEN a publishing process and a listener process connected over loopback TCP
    port = free_port()
    pub = start_publisher(port, "tv")
    lst, reader = start_listener(port, "tv", gets=("status", "config"))
    try:
        seen: dict[str, m.Message] = {}
        replies: dict[str, m.Message] = {}
        alive: list[str] = []
        frame_att: list[tuple[int, str]] = []

        def done(d):
            if d["event"] == "sample":
                kind = d["key"].rsplit("/", 1)[1]
                seen[kind] = m.decode_obj(d["message"], KINDS[kind])
                if kind == "frames":
                    frame_att.append((d["attachment_len"], d["attachment_head"]))
            elif d["event"] == "reply":
                msg = m.decode_obj(d["message"])
                replies[msg.kind.value] = msg
            elif d["event"] == "alive":
                alive.append(d["kind"])
            return len(seen) == 5 and len(replies) == 2 and alive

        # WHEN it listens for a while
        reader.json_until(done, timeout_s=20)
        # THEN every kind arrived with a valid envelope, and the queries were answered
        assert set(seen) == set(KINDS)
        assert all(msg.vehicle == "tv" for msg in seen.values())
        assert seen["tracks"].body["tracks"][0]["track_id"] == 7
        assert seen["tracks"].body["tracks"][0]["schema"] == "uas_payload.Track"
        assert seen["alerts"].body["alert"]["kind"] == "intruder_new"
        assert seen["health"].body["recorder_state"] == "open"
        img = seen["frames"].body["image"]
        n, head = frame_att[-1]
        assert img["bytes"] == n and head.startswith("ffd8")  # the whole JPEG came along
        assert replies["Status"].body["status"] == {"state": "running", "source": "test"}
        assert replies["Status"].body["publisher"]["sent"]["tracks"] > 0
        assert replies["Status"].body["software"]["version"] == __version__
        assert replies["ResolvedConfig"].body["config"]["run"]["vehicle"] == "tv"
        assert alive == ["put"]

        # WHEN the publisher is killed without a chance to clean up
        t_kill = time.monotonic()
        pub.send_signal(signal.SIGKILL)
        pub.wait(5)
        gone = reader.json_until(lambda d: d["event"] == "alive" and d["kind"] == "delete",
                                 timeout_s=15)
        # THEN the token vanishes (the kernel closes the TCP link; else the 10 s lease ends it)
        assert gone and gone[-1]["kind"] == "delete", "liveliness token never vanished"
        print(f"token vanished {time.monotonic() - t_kill:.2f} s after SIGKILL")
    finally:
        _stop(pub, lst)


@pytest.mark.timeout(60)
def test_sigterm_closes_cleanly_and_undeclares_the_token():
    # GIVEN a publisher with a listener that saw its token
    port = free_port()
    pub = start_publisher(port, "tw")
    lst, reader = start_listener(port, "tw")
    try:
        got = reader.json_until(lambda d: d["event"] == "alive", timeout_s=15)
        assert got and got[-1]["kind"] == "put"
        # WHEN it gets SIGTERM
        pub.send_signal(signal.SIGTERM)
        # THEN it exits promptly (no hang on an open session) with the SIGTERM status ...
        assert pub.wait(10) == 128 + signal.SIGTERM
        # ... and the token is withdrawn
        gone = reader.json_until(lambda d: d["event"] == "alive", timeout_s=10)
        assert gone and gone[-1]["kind"] == "delete"
    finally:
        _stop(pub, lst)


@pytest.mark.timeout(60)
def test_listener_gets_every_kept_alert_from_the_history():
    from payload.alerts import Alert, AlertKind, Severity
    from payload.config.schema import ZenohConfig
    from payload.publish.zenoh_pub import ZenohPublisher

    # GIVEN a payload that sent 4 alerts (kept in its alert history)
    port = free_port()
    cfg = ZenohConfig(listen=(f"tcp/127.0.0.1:{port}",))
    with ZenohPublisher(cfg, "th", handle_sigterm=False) as pub:
        for i in range(4):
            pub.publish_alert(Alert(i + 1, i, AlertKind.INTRUDER_NEW, Severity.ALERT, "x"))
        deadline = time.monotonic() + 5
        while len(pub._alert_history) < 4 and time.monotonic() < deadline:
            time.sleep(0.01)
        # WHEN an operator asks for it with the plain listener
        lst, reader = start_listener(port, "th", gets=("alerts/history", "alerts/history?since=1"),
                                     duration_s=0.5)
        try:
            lines = reader.json_until(lambda d: d["event"] == "end", timeout_s=30)
        finally:
            _stop(lst)
    # THEN it prints one reply per kept alert (before: zenoh's default consolidation kept
    # one of the replies, all on the same key)
    seqs = [m.decode_obj(d["message"], m.Kind.ALERT).seq for d in lines if d["event"] == "reply"]
    assert seqs == [0, 1, 2, 3, 2, 3]
