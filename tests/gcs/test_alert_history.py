"""Alerts the link lost reach the operator late, once: the ground app asks the payload's alert
history when the payload's token appears (ground started late, link back after a dropout).

Real zenoh sessions over loopback TCP; the radio dropout is a TCP relay between the ground and
the payload whose connections are cut and later let through again."""

from __future__ import annotations

import contextlib
import socket
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from gcs_plugin.ground._history import AlertGaps
from gcs_plugin.ground.app import GroundApp
from gcs_plugin.ground.rules import RulesConfig
from payload.alerts import Alert, AlertKind, Severity
from payload.config.schema import ZenohConfig
from payload.publish.messages import Health
from payload.publish.zenoh_pub import ZenohPublisher
from tests.gcs._procs import free_port
from tests.publish.mavlink_helpers import wait_for


class Relay:
    """A TCP relay ``127.0.0.1:port -> 127.0.0.1:target``: ``cut()`` drops every connection
    and refuses new ones (a radio out of range), ``restore()`` lets them through again."""

    def __init__(self, target: int) -> None:
        self.target = target
        self.port = free_port()
        self._open = threading.Event()
        self._open.set()
        self._socks: list[socket.socket] = []
        self._lock = threading.Lock()
        self._srv = socket.create_server(("127.0.0.1", self.port))
        self._srv.settimeout(0.1)
        self._stop = threading.Event()
        threading.Thread(target=self._accept, daemon=True).start()

    def _accept(self) -> None:
        while not self._stop.is_set():
            try:
                c, _ = self._srv.accept()
            except TimeoutError:
                continue
            except OSError:  # closed
                return
            if not self._open.is_set():
                c.close()
                continue
            try:
                u = socket.create_connection(("127.0.0.1", self.target))
            except OSError:
                c.close()
                continue
            with self._lock:
                self._socks += [c, u]
            for a, b in ((c, u), (u, c)):
                threading.Thread(target=self._pipe, args=(a, b), daemon=True).start()

    def _pipe(self, a: socket.socket, b: socket.socket) -> None:
        try:
            while data := a.recv(65536):
                b.sendall(data)
        except OSError:
            pass
        for s in (a, b):
            try:
                s.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass

    def cut(self) -> None:
        self._open.clear()
        with self._lock:
            socks, self._socks = self._socks, []
        for s in socks:
            try:
                s.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass
            s.close()

    def restore(self) -> None:
        self._open.set()

    def close(self) -> None:
        self._stop.set()
        self.cut()
        time.sleep(0.2)  # the accept loop sees the stop within its 0.1 s timeout
        self._srv.close()


def _alert(i: int) -> Alert:
    return Alert(i, i * 1_000_000, AlertKind.INTRUDER_NEW, Severity.ALERT,
                 f"Intruder #{i} confirmed", track_id=i)


def _texts(app: GroundApp) -> list[str]:
    """The payload's alerts the ground raised (not its own rules': this stand-in sends no
    health reports, so "no health report" fires too)."""
    return [a.text for a in app.state.alerts if "Intruder #" in a.text]


def _publisher(port: int) -> ZenohPublisher:
    return ZenohPublisher(ZenohConfig(listen=(f"tcp/127.0.0.1:{port}",)), "uas1",
                          handle_sigterm=False)


def _sent_alerts(pub: ZenohPublisher) -> int:
    return int(pub.stats.gauges.get("sent_alerts", 0))


class _Link:
    """A payload publisher and a ground app talking through a :class:`Relay`."""

    def __init__(self, tmp_path: Path) -> None:
        self.port = free_port()
        self.pub = _publisher(self.port)
        self.relay = Relay(self.port)
        self.app = GroundApp([f"tcp/127.0.0.1:{self.relay.port}"], RulesConfig(),
                             tmp_path / "j.jsonl")

    def wait_heard(self) -> None:
        """The link is up both ways once a live message arrives (the token comes first,
        before the payload knows the ground's subscription)."""
        def heard() -> bool:
            self.pub.publish_health(Health(0))
            v = self.app.state.vehicles.get("uas1")
            return v is not None and v.alive and bool(v.health)
        assert wait_for(heard, 10)

    def alive(self) -> bool:
        return self.app.state.vehicles["uas1"].alive

    def restart_payload(self) -> None:
        self.pub.close()
        self.pub = _publisher(self.port)

    def close(self) -> None:
        self.app.close()
        self.relay.close()
        self.pub.close()


@contextlib.contextmanager
def _relayed_link(tmp_path: Path) -> Iterator[_Link]:
    link = _Link(tmp_path)
    try:
        link.wait_heard()
        yield link
    finally:
        link.close()


@pytest.mark.timeout(60)
def test_a_ground_started_after_the_alerts_still_gets_them_once(tmp_path: Path) -> None:
    port = free_port()
    pub = _publisher(port)
    app = None
    try:
        # GIVEN three alerts published before any ground station listened
        for i in (1, 2, 3):
            pub.publish_alert(_alert(i))
        assert wait_for(lambda: _sent_alerts(pub) == 3, 5)
        # WHEN the ground app starts
        app = GroundApp([f"tcp/127.0.0.1:{port}"], RulesConfig(), tmp_path / "j.jsonl")
        # THEN it has them, marked late, and a new one comes live, each once
        assert wait_for(lambda: len(_texts(app)) == 3, 10), _texts(app)
        assert all("delivered late" in t for t in _texts(app))
        pub.publish_alert(_alert(4))
        assert wait_for(lambda: len(_texts(app)) == 4, 10), _texts(app)
        time.sleep(0.5)
        texts = _texts(app)
        assert len(texts) == 4 and sorted(texts) == sorted(set(texts))
        assert "Intruder #4 confirmed" in texts[-1] and "late" not in texts[-1]
        assert app.late_alerts == 3
    finally:
        if app is not None:
            app.close()
        pub.close()


@pytest.mark.timeout(90)
def test_alerts_sent_during_a_radio_dropout_arrive_when_the_link_is_back(
        tmp_path: Path) -> None:
    with _relayed_link(tmp_path) as link:
        pub, app = link.pub, link.app
        pub.publish_alert(_alert(1))
        assert wait_for(lambda: len(_texts(app)) == 1, 10), _texts(app)
        # WHEN the link drops (the ground sees the payload go) and two alerts are sent
        link.relay.cut()
        assert wait_for(lambda: not link.alive(), 15)
        lost_at = len(_texts(app))
        pub.publish_alert(_alert(2))
        pub.publish_alert(_alert(3))
        assert wait_for(lambda: _sent_alerts(pub) == 3, 5)
        time.sleep(0.5)
        assert len(_texts(app)) == lost_at == 1  # nobody heard them
        # WHEN the link is back
        link.relay.restore()
        assert wait_for(link.alive, 15)
        # THEN both arrive, late, once; the next one is live; no payload restart is seen
        assert wait_for(lambda: sum("delivered late" in t for t in _texts(app)) == 2, 10), \
            _texts(app)
        pub.publish_alert(_alert(4))
        assert wait_for(lambda: any("Intruder #4" in t for t in _texts(app)), 10)
        time.sleep(0.5)
        payload_alerts = _texts(app)
        assert [t.split(":", 1)[1].split(" (")[0].strip() for t in payload_alerts] == [
            f"Intruder #{i} confirmed" for i in (1, 2, 3, 4)]
        assert [("late" in t) for t in payload_alerts] == [False, True, True, False]
        assert app.engine.restarts == {}


@pytest.mark.timeout(90)
def test_alerts_of_a_payload_restarted_while_unheard_are_not_taken_for_old_ones(
        tmp_path: Path) -> None:
    """systemd restarts the payload during a dropout; the new run's first alerts (seqs from
    0, track ids from 1 again) are published before the ground hears it. The ground asks
    from the old run's last seq; the payload answers all of its own; the ground sees the
    restart and shows them, not taking "Intruder #1" for the old run's."""
    with _relayed_link(tmp_path) as link:
        app = link.app
        for i in (1, 2, 3):
            link.pub.publish_alert(_alert(i))
        assert wait_for(lambda: len(_texts(app)) == 3, 10), _texts(app)
        link.relay.cut()
        assert wait_for(lambda: not link.alive(), 15)
        link.restart_payload()
        link.pub.publish_alert(_alert(1))
        link.pub.publish_alert(_alert(2))
        assert wait_for(lambda: _sent_alerts(link.pub) == 2, 5)
        link.relay.restore()
        assert wait_for(lambda: len(_texts(app)) == 5, 15), _texts(app)
        time.sleep(0.5)
        texts = _texts(app)
        assert len(texts) == 5
        assert ["late" in t for t in texts] == [False, False, False, True, True]
        assert "Intruder #1 confirmed" in texts[3] and "Intruder #2 confirmed" in texts[4]
        assert app.engine.restarts == {"uas1": 1}


def test_gap_tracker_asks_from_the_last_seen_and_delivers_each_alert_once() -> None:
    g = AlertGaps()
    assert g.since_for_presence("v") == -1  # never heard: everything kept
    assert g.live("v", 0, 100) == (True, None)
    assert g.live("v", 1, 101) == (True, None)
    assert g.live("v", 4, 104) == (True, 1)  # 2 and 3 never came: ask from 1
    assert g.recovered("v", 2, 102) and g.recovered("v", 3, 103)
    assert not g.recovered("v", 4, 104)  # already delivered live
    assert g.live("v", 3, 103) == (False, None)  # a live copy of a recovered one
    assert g.since_for_presence("v") == 4
    # the token comes back: the history answers from 4; one alert is new
    assert not g.recovered("v", 4, 104) and g.recovered("v", 5, 105)
    assert g.live("v", 5, 105) == (False, None)  # its live copy, behind the reply
    # a payload restart: seqs from 0 again, with other wall times; delivered afresh
    assert g.live("v", 0, 900) == (True, None)
    assert g.live("v", 1, 901) == (True, None)
    assert g.since_for_presence("v") == 1
    assert g.live("v", 3, 903) == (True, 1)
    # a history that answers from its start after a restart the live path has not seen
    assert not g.restarted("v", 5)  # ours is older than its newest: nothing to forget
    assert g.restarted("v", 1) and g.since_for_presence("v") == -1


@pytest.mark.timeout(30)
def test_history_query_answers_above_since_and_refuses_a_bad_since() -> None:
    import zenoh

    from gcs_plugin.ground.app import ground_config
    from payload.publish import messages as m

    port = free_port()
    pub = _publisher(port)
    sess = zenoh.open(ground_config([f"tcp/127.0.0.1:{port}"]))
    try:
        for i in (1, 2, 3):
            pub.publish_alert(_alert(i))
        assert wait_for(lambda: _sent_alerts(pub) == 3, 5)
        key = pub.key_alert_history

        def ask(selector: str) -> list[zenoh.Reply]:
            for _ in range(50):  # the session may still be connecting
                got = list(sess.get(selector, timeout=2.0,
                                    consolidation=zenoh.ConsolidationMode.NONE))
                if got:
                    return got
                time.sleep(0.1)
            return []

        seqs = [m.decode(r.ok.payload.to_bytes()).seq for r in ask(f"{key}?since=0")
                if r.ok is not None]
        assert seqs == [1, 2]  # above since, oldest first, as published
        assert len([r for r in ask(key) if r.ok is not None]) == 3  # no since: all
        (bad,) = ask(f"{key}?since=abc")
        assert bad.ok is None and bad.err is not None
        assert b"since must be an integer" in bad.err.payload.to_bytes()
    finally:
        sess.close()
        pub.close()
