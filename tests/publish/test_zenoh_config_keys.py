"""Session settings and names the zenoh publisher cannot use are refused at start, naming the
config key; the status reply's counters are current and the queryable never holds the lock
the processing loop takes while it does slow work."""

from __future__ import annotations

import dataclasses
import threading
import time

import pytest
import zenoh

from payload.config import load_config
from payload.config.schema import ZenohConfig
from payload.errors import ConfigError, PublishError
from payload.publish import messages as m
from payload.publish.zenoh_pub import ZenohPublisher, session_config
from tests.publish._procs import fake_frame, free_port


@pytest.mark.parametrize(("kw", "key", "bad"), [
    # a peer accepted these, started, and retried the connect for ever without a word
    ({"listen": (), "connect": ("tcp/127.0.0.1",)}, "zenoh.connect", "tcp/127.0.0.1"),
    ({"listen": (), "connect": ("tcp/127.0.0.1:70000",)}, "zenoh.connect", "70000"),
    ({"listen": (), "connect": ("tcp/127.0.0.1:0",)}, "zenoh.connect", "port 1..65535"),
    ({"listen": (), "connect": ("tcp/:7447",)}, "zenoh.connect", "tcp/:7447"),
    # refused before, but by zenoh's "invalid socket address", naming no key nor endpoint
    ({"listen": ("tcp/127.0.0.1:7447", "udp/127.0.0.1")}, "zenoh.listen", "udp/127.0.0.1"),
    ({"listen": ("tcp/127.0.0.1:99999",)}, "zenoh.listen", "99999"),
])
def test_a_malformed_endpoint_is_a_config_error_naming_the_key_at_start(kw, key, bad):
    # at load time: the config is refused before the run starts anything
    with pytest.raises(ConfigError, match=bad) as exc:
        ZenohConfig(**kw)
    assert exc.value.key == key
    # and the same from --set on the command line
    with pytest.raises(ConfigError, match=bad):
        load_config(None, [f"{key}={list(kw[key.split('.')[1]])!r}".replace("'", '"'),
                           "zenoh.listen=[]" if key == "zenoh.connect" else "run.vehicle=te"])


def test_the_publisher_refuses_a_malformed_endpoint_of_a_config_built_without_checks():
    # GIVEN a config that skipped __post_init__ (built field by field, as a caller might)
    cfg = object.__new__(ZenohConfig)
    for f in dataclasses.fields(ZenohConfig):
        object.__setattr__(cfg, f.name, f.default)
    object.__setattr__(cfg, "connect", ("tcp/127.0.0.1",))
    object.__setattr__(cfg, "listen", ())
    # THEN the publisher refuses it too, naming the key, as a PublishError its callers catch
    with pytest.raises(ConfigError, match="tcp/127.0.0.1") as exc:
        ZenohPublisher(cfg, "te", handle_sigterm=False)
    assert exc.value.key == "zenoh.connect" and isinstance(exc.value, PublishError)


def test_well_formed_endpoints_still_open():
    port = free_port()
    for cfg in (ZenohConfig(listen=(f"tcp/127.0.0.1:{port}",)),
                ZenohConfig(listen=("tcp/127.0.0.1:0",), connect=(f"tcp/[::1]:{port}",)),
                ZenohConfig(listen=(), connect=(f"tcp/localhost:{port}#iface=lo",))):
        with ZenohPublisher(cfg, "te", handle_sigterm=False) as pub:
            assert pub.publish_tracks(0, [])


def test_a_vehicle_name_a_ground_following_every_vehicle_cannot_hear_is_refused():
    # GIVEN a vehicle named "@1": in zenoh a chunk starting with "@" is verbatim, and the
    # ground's uas/*/payload/** (every vehicle) does not match it
    assert not zenoh.KeyExpr("uas/*/payload/**").intersects(
        zenoh.KeyExpr("uas/@1/payload/tracks"))
    # WHEN the publisher starts under that name THEN it refuses, naming the key (before: it
    # published to no one for the whole flight)
    with pytest.raises(ConfigError, match="'@'") as exc:
        ZenohPublisher(ZenohConfig(listen=(f"tcp/127.0.0.1:{free_port()}",)), "@1",
                       handle_sigterm=False)
    assert exc.value.key == "run.vehicle"
    # and the config refuses it at load, the key prefix too
    with pytest.raises(ConfigError, match="'@'") as exc:
        load_config(None, ["run.vehicle=@1"])
    assert exc.value.key == "run.vehicle"
    with pytest.raises(ConfigError, match="'@'") as exc:
        ZenohConfig(key_prefix="@uas")
    assert exc.value.key == "zenoh.key_prefix"
    # AND a name with a space or an inner "@" is a valid, matchable key
    with ZenohPublisher(ZenohConfig(listen=(f"tcp/127.0.0.1:{free_port()}",)), "uas 1@b",
                        handle_sigterm=False) as pub:
        assert zenoh.KeyExpr("uas/*/payload/**").intersects(
            zenoh.KeyExpr(pub.keys[m.Kind.TRACKS]))


@pytest.mark.timeout(30)
def test_the_status_reply_counts_the_drops_made_since_the_last_stats_read():
    port = free_port()
    cfg = ZenohConfig(listen=(f"tcp/127.0.0.1:{port}",), frame_max_hz=1000.0, queue_frames=1)
    sub_cfg = session_config(ZenohConfig(listen=(), connect=(f"tcp/127.0.0.1:{port}",)))
    with ZenohPublisher(cfg, "ts", handle_sigterm=False) as pub, zenoh.open(sub_cfg) as s:
        time.sleep(0.3)

        def burst() -> None:
            with pub._lock:  # the sender waits for it after each send: a stalled link
                for i in range(5):
                    pub.publish_frame(fake_frame(i))
                    time.sleep(0.0015)  # under frame_max_hz

        # GIVEN frames dropped, then the 1 Hz stats read (the log), then more drops
        burst()
        first = pub.stats.dropped["queue_full_frames"]
        burst()
        time.sleep(0.2)
        now = pub._queue.drops()["queue_full_frames"]
        assert now > first
        # WHEN the ground asks for the status
        (r,) = list(s.get("uas/ts/payload/status", timeout=3.0))
        assert r.ok is not None
        dropped = m.decode(r.ok.payload.to_bytes(), m.Kind.STATUS).body["publisher"]["dropped"]
    # THEN it counts every drop (before: the copy the last stats read made won, `first`)
    assert dropped["queue_full_frames"] == now


@pytest.mark.timeout(30)
def test_a_slow_first_status_query_does_not_hold_the_lock_the_loop_takes(monkeypatch):
    import payload.publish._queryables as qmod

    # GIVEN the software record's first build (git subprocesses) taking 0.8 s, as on an SD card
    def slow_software() -> dict[str, str]:
        time.sleep(0.8)
        return {"version": "x"}

    monkeypatch.setattr(qmod, "software", slow_software)
    port = free_port()
    cfg = ZenohConfig(listen=(f"tcp/127.0.0.1:{port}",))
    sub_cfg = session_config(ZenohConfig(listen=(), connect=(f"tcp/127.0.0.1:{port}",)))
    with ZenohPublisher(cfg, "tw", handle_sigterm=False) as pub, zenoh.open(sub_cfg) as s:
        time.sleep(0.3)
        replies: list[object] = []
        th = threading.Thread(target=lambda: replies.extend(
            s.get("uas/tw/payload/status", timeout=5.0)))
        th.start()
        time.sleep(0.2)  # the query is being answered
        # WHEN the processing loop reads the publisher's stats (1 Hz) meanwhile
        t0 = time.perf_counter()
        _ = pub.stats
        waited = time.perf_counter() - t0
        th.join(6.0)
    # THEN it did not wait for the reply (before: ~0.6 s, the lock held around software())
    assert waited < 0.2, f"the loop waited {waited:.2f} s"
    assert len(replies) == 1
