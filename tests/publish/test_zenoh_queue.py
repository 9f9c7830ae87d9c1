"""The publisher never blocks: full queues drop (oldest first, counted), frames first."""

from __future__ import annotations

import threading
import time

import pytest
import zenoh

from payload.alerts import Alert, AlertKind, Severity
from payload.config import load_config
from payload.config.schema import ZenohConfig, ZenohMode
from payload.errors import ConfigError, PublishError
from payload.publish import messages as m
from payload.publish._queue import KindQueue
from payload.publish.zenoh_pub import ZenohPublisher, session_config
from payload.track import Track, TrackStatus
from tests.publish._procs import fake_frame, free_port


def test_kind_queue_serves_by_priority_and_drops_oldest_per_kind():
    q = KindQueue([("alerts", 3), ("tracks", 2), ("frames", 1)])
    for i in range(3):
        q.put("frames", f"f{i}")
        q.put("tracks", f"t{i}")
    q.put("alerts", "a0")
    assert q.drops() == {"queue_full_frames": 2, "queue_full_tracks": 1}
    got = [q.get(0)[1] for _ in range(4)]  # type: ignore[index]
    assert got == ["a0", "t1", "t2", "f2"]  # newest kept, served alerts > tracks > frames
    assert q.get(0.01) is None
    q.put("tracks", "t9")
    q.close()
    assert not q.put("tracks", "late") and q.drops()["closed_tracks"] == 1
    assert q.get(0)[1] == "t9" and q.get(0) is None  # type: ignore[index]


class _Clock:
    def __init__(self) -> None:
        self.now_s = 100.0

    def __call__(self) -> float:
        return self.now_s


def test_coalesced_kind_goes_out_once_per_interval_newest_first_merged_and_counted():
    clock = _Clock()
    q = KindQueue([("alerts", 4), ("tracks", 8)], min_interval_s={"tracks": 0.1},
                  merge={"tracks": lambda old, new: old + new}, clock=clock)
    # the first list goes out at once (its slot is open)
    q.put("tracks", ["a"])
    assert q.get(0) == ("tracks", ["a"])
    # lists handed over inside the interval wait and fold into one (merge keeps both)
    q.put("tracks", ["b"])
    q.put("tracks", ["c"])
    assert q.get(0) is None and q.coalesced_counts() == {"tracks": 1}
    # alerts are never held back by the interval
    q.put("alerts", "A")
    assert q.get(0) == ("alerts", "A")
    # once the interval has passed, the next put goes out at once, carrying what it replaced
    clock.now_s += 0.1
    q.put("tracks", ["d"])
    assert q.get(0) == ("tracks", ["b", "c", "d"])
    assert q.coalesced_counts() == {"tracks": 2} and q.put_count["tracks"] == 4
    # a list nothing replaces goes out by timer, one interval after its slot opened
    q.put("tracks", ["e"])
    clock.now_s += 0.1  # slot open, but no newer put yet: still held for a newer one
    assert q.get(0) is None
    clock.now_s += 0.1
    assert q.get(0) == ("tracks", ["e"])
    # close flushes a held list at once
    q.put("tracks", ["f"])
    q.close()
    assert q.get(0) == ("tracks", ["f"]) and q.get(0) is None
    assert q.drops() == {}


def test_list_held_back_while_the_sender_sleeps_goes_out_one_interval_later():
    # GIVEN a sender asleep on an empty queue (long timeout) just after serving a list
    q = KindQueue([("tracks", 8)], min_interval_s={"tracks": 0.05})
    q.put("tracks", "a")
    assert q.get(0) == ("tracks", "a")
    got: list[tuple[float, object]] = []

    def sender() -> None:
        item = q.get(timeout_s=5.0)
        got.append((time.monotonic(), item))

    th = threading.Thread(target=sender)
    th.start()
    time.sleep(0.01)
    # WHEN the last list of a burst comes inside the interval (nothing replaces it)
    t_put = time.monotonic()
    q.put("tracks", "b")
    th.join(6.0)
    # THEN it goes out by the slot's timer (~2 intervals), not at the sender's 5 s timeout
    assert got and got[0][1] == ("tracks", "b")
    assert got[0][0] - t_put < 1.0


def test_track_lists_are_sent_at_most_lists_max_hz_with_deletions_carried():
    # GIVEN a publisher at 5 lists/s and a subscriber
    port = free_port()
    cfg = ZenohConfig(listen=(f"tcp/127.0.0.1:{port}",), lists_max_hz=5.0)
    got: list[m.Message] = []
    sub_cfg = session_config(ZenohConfig(listen=(), connect=(f"tcp/127.0.0.1:{port}",)))
    cov = tuple(tuple(float(i == j) for j in range(4)) for i in range(4))

    def track(tid: int, t_us: int, status: TrackStatus) -> Track:
        return Track(tid, t_us, (1.0, 1.0, 0.0, 0.0), cov, (0.0, 0.0, 2.0, 2.0), status, 3, 0)

    with ZenohPublisher(cfg, "tl", handle_sigterm=False) as pub, zenoh.open(sub_cfg) as s:
        s.declare_subscriber("uas/tl/payload/tracks",
                             lambda smp: got.append(m.decode(smp.payload.to_bytes())))
        time.sleep(0.5)
        # WHEN 40 lists come within ~0.2 s; track 2 is reported deleted in list 3 only
        for i in range(40):
            tracks = [track(1, i, TrackStatus.CONFIRMED)]
            if i < 3:
                tracks.append(track(2, i, TrackStatus.CONFIRMED))
            elif i == 3:
                tracks.append(track(2, i, TrackStatus.DELETED))
            pub.publish_tracks(i, tracks)
            time.sleep(0.005)
        deadline = time.monotonic() + 5
        while sum(1 + msg.body["coalesced"] for msg in got) < 40 and time.monotonic() < deadline:
            time.sleep(0.02)
        # THEN few messages went out, the last carries the newest list, every list is
        # accounted for (sent or coalesced), seq has no gap and the deletion arrived
        assert 2 <= len(got) <= 6
        assert got[-1].t_us == 39
        assert [msg.seq for msg in got] == list(range(len(got)))
        assert sum(1 + msg.body["coalesced"] for msg in got) == 40
        statuses = {(tr["track_id"], tr["status"]) for msg in got for tr in msg.body["tracks"]}
        assert (2, "deleted") in statuses
        st = pub.stats.snapshot()
        assert st["gauges"]["coalesced_tracks"] == 40 - len(got)
        assert st["gauges"]["sent_tracks"] == len(got) and not st["dropped"]
        # AND every message carries the publisher's run id, which a second start changes
        assert {msg.run_id for msg in got} == {pub.run_id} and len(pub.run_id) == 16
    with ZenohPublisher(cfg, "tl", handle_sigterm=False) as again:
        assert again.run_id != pub.run_id


@pytest.mark.timeout(30)
def test_stalled_sender_drops_frames_first_and_counts_everything():
    # GIVEN a publisher and an in-process subscriber session on a loopback port
    port = free_port()
    cfg = ZenohConfig(listen=(f"tcp/127.0.0.1:{port}",), frame_max_hz=1000.0, queue_frames=2,
                      queue_tracks=8, lists_max_hz=0.0)  # every track list queued
    got: list[tuple[str, int]] = []
    sub_cfg = session_config(ZenohConfig(listen=(), connect=(f"tcp/127.0.0.1:{port}",)))
    with ZenohPublisher(cfg, "tq", handle_sigterm=False) as pub, zenoh.open(sub_cfg) as s:
        s.declare_subscriber("uas/tq/payload/**", lambda smp: got.append(
            (str(smp.key_expr).rsplit("/", 1)[1], m.decode(smp.payload.to_bytes()).seq)))
        time.sleep(0.5)
        # WHEN the sender thread is stalled (it takes the counters lock after each send,
        # so holding it freezes the sender: the same as a link that does not drain) ...
        with pub._lock:
            t0 = time.perf_counter()
            for i in range(10):
                pub.publish_frame(fake_frame(i))
                time.sleep(0.0015)  # under frame_max_hz
            for i in range(8):
                pub.publish_tracks(i, [])
            for i in range(3):
                pub.publish_alert(Alert(i + 1, i, AlertKind.INTRUDER_NEW, Severity.ALERT, "x"))
            enqueue_s = time.perf_counter() - t0
            drops = pub._queue.drops()
        # THEN enqueueing never waited, frames were dropped while no track or alert was
        assert enqueue_s < 1.0
        assert drops.get("queue_full_frames", 0) >= 7
        assert "queue_full_tracks" not in drops and "queue_full_alerts" not in drops
        # WHEN the link drains
        deadline = time.monotonic() + 5
        while len([k for k, _ in got if k != "frames"]) < 11 and time.monotonic() < deadline:
            time.sleep(0.02)
        # THEN alerts came before frames, every alert and track list arrived, the frame
        # sequence numbers show the gap, and the stats count what was dropped
        kinds = [k for k, _ in got]
        assert kinds.count("alerts") == 3 and kinds.count("tracks") == 8
        assert max(i for i, k in enumerate(kinds) if k == "alerts") < max(
            i for i, k in enumerate(kinds) if k == "frames")
        frame_seqs = [seq for k, seq in got if k == "frames"]
        assert frame_seqs[-1] == 9 and len(frame_seqs) <= 3
        st = pub.stats.snapshot()
        assert st["dropped"]["queue_full_frames"] == 10 - len(frame_seqs)
        assert st["events_in"] == 21 and st["events_out"] == 11 + len(frame_seqs)


def test_frames_are_rate_limited_and_counted():
    cfg = ZenohConfig(listen=(f"tcp/127.0.0.1:{free_port()}",), frame_max_hz=1.0)
    with ZenohPublisher(cfg, "tr", handle_sigterm=False) as pub:
        assert pub.publish_frame(fake_frame(0))
        assert not pub.publish_frame(fake_frame(1))
        assert pub.stats.dropped["rate_limited_frames"] == 1


def test_close_is_bounded_and_idempotent_and_queries_are_answered():
    port = free_port()
    cfg = ZenohConfig(listen=(f"tcp/127.0.0.1:{port}",))
    pub = ZenohPublisher(cfg, "tc", handle_sigterm=False)
    pub.set_status({"state": "armed"})
    pub.set_config_json({"zenoh": {"lease_ms": 10000}})
    sub_cfg = session_config(ZenohConfig(listen=(), connect=(f"tcp/127.0.0.1:{port}",)))
    with zenoh.open(sub_cfg) as s:
        time.sleep(0.3)
        (r,) = list(s.get("uas/tc/payload/status", timeout=3.0))
        assert m.decode(r.ok.payload.to_bytes(), m.Kind.STATUS).body["status"] == {
            "state": "armed"}
        (r,) = list(s.get("uas/tc/payload/config", timeout=3.0))
        assert m.decode(r.ok.payload.to_bytes()).body["config"]["zenoh"]["lease_ms"] == 10000
    t0 = time.monotonic()
    pub.close()
    pub.close()
    assert time.monotonic() - t0 < cfg.close_timeout_s + 2
    assert not pub.publish_tracks(0, [])  # after close: refused and counted
    assert pub.stats.dropped["closed_tracks"] == 1
    assert not any(t.name == "zenoh-sender" and t.is_alive() for t in threading.enumerate())


def test_session_errors_name_the_endpoint():
    # a client without a router endpoint is refused when the config loads, naming the key
    with pytest.raises(ConfigError, match="zenoh.connect"):
        ZenohConfig(mode=ZenohMode.CLIENT)
    with pytest.raises(ConfigError, match="zenoh.connect"):
        load_config(None, ["zenoh.mode=client"])
    with pytest.raises(PublishError, match="connect"):  # and by the session, if built anyway
        session_config(ZenohConfig(mode=ZenohMode.CLIENT, enabled=False))
    with pytest.raises(ConfigError, match="not-an-endpoint"):  # at load, naming it
        ZenohConfig(listen=("not-an-endpoint",))
    with pytest.raises(PublishError, match="not-an-endpoint"):  # and by the publisher
        ZenohPublisher(ZenohConfig(listen=("not-an-endpoint",), enabled=False), "tx",
                       handle_sigterm=False)


def test_a_client_without_its_router_fails_at_start_and_says_what_to_do():
    cfg = ZenohConfig(mode=ZenohMode.CLIENT, listen=(),
                      connect=(f"tcp/127.0.0.1:{free_port()}",))
    with pytest.raises(PublishError, match="a client needs its router up at start-up"):
        ZenohPublisher(cfg, "tn", handle_sigterm=False)


def test_a_taken_listen_port_fails_the_run_clearly_and_leaves_no_empty_log(
        tmp_path, capsys):
    import json

    from payload.cli import main

    # GIVEN another zenoh node (a second payload, a router) listening on the port
    port = free_port()
    other = zenoh.Config()
    other.insert_json5("listen/endpoints", json.dumps([f"tcp/127.0.0.1:{port}"]))
    other.insert_json5("scouting/multicast/enabled", "false")
    with zenoh.open(other):
        out = tmp_path / "run.mcap"
        # WHEN the payload starts listening there
        rc = main(["run", "--duration", "1", "--out", str(out), "--set", "mavlink.enabled=false",
                   "--set", f'zenoh.listen=["tcp/127.0.0.1:{port}"]'])
    # THEN it stops with status 2, says what to do, and leaves no log of a flight that never
    # started (before: a valid empty log per failed start, read back by payload score)
    assert rc == 2
    err = capsys.readouterr().err
    assert "Address already in use" in err and "another port" in err
    assert not out.exists()


def test_a_peer_starts_without_its_router_and_publishes_once_it_is_up():
    # GIVEN the payload as a peer that connects to a router not running yet
    port = free_port()
    cfg = ZenohConfig(listen=(), connect=(f"tcp/127.0.0.1:{port}",))
    with ZenohPublisher(cfg, "tp", handle_sigterm=False) as pub:
        got: list[int] = []
        router = zenoh.Config()
        router.insert_json5("mode", '"router"')
        router.insert_json5("listen/endpoints", f'["tcp/127.0.0.1:{port}"]')
        router.insert_json5("scouting/multicast/enabled", "false")
        pub.publish_tracks(0, [])
        time.sleep(0.5)
        # WHEN the router comes up later, with a subscriber on it
        with zenoh.open(router) as r:
            r.declare_subscriber("uas/tp/payload/tracks", lambda s: got.append(1))
            t_end = time.monotonic() + 15.0  # zenoh retries connects 1 s doubling to 4 s
            i = 1
            while not got and time.monotonic() < t_end:
                pub.publish_tracks(i * 100_000, [])
                i += 1
                time.sleep(0.2)
            # THEN the track lists reach it
            assert got


def test_a_restarted_router_gets_the_payload_back_within_about_a_second():
    # GIVEN the payload as a peer of a ground router, its track lists arriving
    port = free_port()
    cfg = ZenohConfig(listen=(), connect=(f"tcp/127.0.0.1:{port}",))

    def router_with(got: list[float]) -> zenoh.Session:
        conf = zenoh.Config()
        conf.insert_json5("mode", '"router"')
        conf.insert_json5("listen/endpoints", f'["tcp/127.0.0.1:{port}"]')
        conf.insert_json5("scouting/multicast/enabled", "false")
        r = zenoh.open(conf)
        r.declare_subscriber("uas/tr/payload/tracks", lambda s: got.append(time.monotonic()))
        return r

    def publish_until(pub: ZenohPublisher, done, limit_s: float) -> None:
        t_end = time.monotonic() + limit_s
        while not done() and time.monotonic() < t_end:
            pub.publish_tracks(int(time.monotonic() * 1e6), [])
            time.sleep(0.05)

    before: list[float] = []
    r = router_with(before)
    with ZenohPublisher(cfg, "tr", handle_sigterm=False) as pub:
        publish_until(pub, lambda: bool(before), 10.0)
        assert before
        # WHEN the router goes away for 3.5 s and comes back
        r.close()
        publish_until(pub, lambda: False, 3.5)
        after: list[float] = []
        r = router_with(after)
        t_up = time.monotonic()
        publish_until(pub, lambda: bool(after), 10.0)
        r.close()
    # THEN the lists arrive again within about a second (zenoh's default retry, 1 s doubling
    # to 4 s, tried again only 7 s after the loss here: 3.5 s after the router was back)
    assert after, "the payload never reconnected to the restarted router"
    assert after[0] - t_up < 2.5, f"reconnected {after[0] - t_up:.2f} s after the router"


def test_a_nan_in_health_reaches_the_ground_as_null_and_keeps_zenoh_up():
    # GIVEN a health report with a NaN gauge (a stage's 0/0, an unknown MAVLink field)
    port = free_port()
    cfg = ZenohConfig(listen=(f"tcp/127.0.0.1:{port}",))
    health = m.Health(t_us=5, event_rate_hz=float("nan"), discard_fraction=0.0,
                      recorder_state="open", camera_state="none",
                      stages=({"stage": "x", "gauges": {"g": float("inf")}},))
    with ZenohPublisher(cfg, "tq", handle_sigterm=False) as pub:
        got: list[m.Message] = []
        sub_cfg = session_config(ZenohConfig(listen=(), connect=(f"tcp/127.0.0.1:{port}",)))
        with zenoh.open(sub_cfg) as s:
            s.declare_subscriber("uas/tq/payload/health",
                                 lambda smp: got.append(m.decode(smp.payload.to_bytes())))
            time.sleep(0.3)
            # WHEN it is published and set as the status (before: set_status raised, which
            # disabled the zenoh sink for the rest of the flight; the message was refused)
            pub.set_status({"t_us": 5, **health.to_json()})
            t_end = time.monotonic() + 5
            while not got and time.monotonic() < t_end:
                pub.publish_health(health)
                time.sleep(0.1)
            (r,) = list(s.get("uas/tq/payload/status", timeout=3.0))
            status = m.decode(r.ok.payload.to_bytes(), m.Kind.STATUS).body["status"]
    # THEN the ground gets it, the unknowns as null
    assert got and got[0].body["event_rate_hz"] is None
    assert got[0].body["stages"][0]["gauges"]["g"] is None
    assert status["event_rate_hz"] is None
    assert pub.stats.gauges["json_nonfinite_nulled"] >= 2


def test_a_list_held_for_its_slot_at_close_is_sent_even_if_the_sender_times_out_first(
        monkeypatch):
    import payload.publish.zenoh_pub as zp

    # GIVEN a track list held for its slot (2 s at 0.5 lists/s) and a subscriber
    port = free_port()
    cfg = ZenohConfig(listen=(f"tcp/127.0.0.1:{port}",), lists_max_hz=0.5)
    sub_cfg = session_config(ZenohConfig(listen=(), connect=(f"tcp/127.0.0.1:{port}",)))
    got: list[int] = []
    with zenoh.open(sub_cfg) as s:
        pub = ZenohPublisher(cfg, "th", handle_sigterm=False)
        s.declare_subscriber("uas/th/payload/tracks",
                             lambda smp: got.append(m.decode(smp.payload.to_bytes()).t_us))
        time.sleep(0.5)
        pub.publish_tracks(0, [])
        time.sleep(0.05)
        pub.publish_tracks(1, [])
        # WHEN close() is descheduled after marking itself closed and before closing the
        # queue for longer than the sender's 0.5 s get() timeout (made wide here)
        real = zp.atexit.unregister
        monkeypatch.setattr(zp.atexit, "unregister", lambda f: (time.sleep(0.6), real(f)))
        pub.close()
        deadline = time.monotonic() + 3
        while len(got) < 2 and time.monotonic() < deadline:
            time.sleep(0.02)
    # THEN the held list still goes out (before: the sender took the timeout for the end and
    # left it queued, neither sent nor counted as unsent)
    st = pub.stats.snapshot()
    assert got == [0, 1]
    assert st["gauges"]["sent_tracks"] == 2 and st["gauges"]["queued_tracks"] == 0
