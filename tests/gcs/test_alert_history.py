"""Alerts the link lost reach the operator late, once: the ground app asks the payload's alert
history when the payload's token appears (ground started late, link back after a dropout).

Real zenoh sessions over loopback TCP; the radio dropout is a TCP relay between the ground and
the payload whose connections are cut and later let through again."""

from __future__ import annotations

import contextlib
import dataclasses
import json
import socket
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import pytest
import zenoh

from gcs_plugin.ground._history import AlertGaps
from gcs_plugin.ground.app import GroundApp
from gcs_plugin.ground.rules import RulesConfig
from payload.alerts import Alert, AlertKind, Severity
from payload.config.schema import ZenohConfig
from payload.publish import messages as m
from payload.publish.messages import Health
from payload.publish.zenoh_pub import ZenohPublisher
from payload.track import GeoFix
from tests.gcs._procs import free_port
from tests.publish.mavlink_helpers import track, wait_for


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


@pytest.mark.timeout(60)
def test_a_restarted_ground_does_not_raise_again_the_alerts_it_journaled(tmp_path: Path) -> None:
    port = free_port()
    pub = _publisher(port)
    journal = tmp_path / "j.jsonl"
    app = None
    try:
        # GIVEN a ground that raised and journaled the payload's alerts: #1 from the payload
        # alone, #2 from the track list first (the payload's own alert of it then suppressed)
        app = GroundApp([f"tcp/127.0.0.1:{port}"], RulesConfig(), journal)
        assert wait_for(lambda: app.state.vehicles.get("uas1") is not None
                        and app.state.vehicles["uas1"].alive, 10)
        pub.publish_alert(_alert(1))
        assert wait_for(lambda: len(_texts(app)) == 1, 10), _texts(app)

        def listed() -> bool:
            pub.publish_tracks(1_000_000, [track(2, 50.0, 30.0)])
            return any("intruder #2" in a.text for a in app.state.alerts)
        assert wait_for(listed, 10)
        pub.publish_alert(_alert(2))
        assert wait_for(lambda: app.engine.dedup.suppressed >= 1
                        and app.state.vehicles["uas1"].last_seq.get("AlertMessage") == 1, 10)
        app.close()
        # WHEN the ground app is restarted (a crash, the operator changing the rules) while
        # the payload flies on: it asks the payload's history for everything kept
        app = GroundApp([f"tcp/127.0.0.1:{port}"], RulesConfig(), journal)
        assert wait_for(lambda: getattr(app, "journaled_before", 0) + app.late_alerts >= 2, 10)
        pub.publish_alert(_alert(3))
        assert wait_for(lambda: len(_texts(app)) >= 1, 10), _texts(app)
        # THEN the alerts it had raised and journaled are not raised again, as "delivered
        # late: missed on the link" (before: every alert the payload kept came back, up to
        # 512), and the new one is raised live
        assert _texts(app) == ["uas1: Intruder #3 confirmed"], _texts(app)
        assert app.late_alerts == 0 and app.journaled_before == 2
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


@pytest.mark.timeout(90)
def test_a_payload_restarted_while_unheard_past_the_old_seq_has_its_first_alerts_shown(
        tmp_path: Path) -> None:
    """The new run, unheard, reaches the old run's last seq: asking from that seq (before)
    got nothing above it and no sign of the restart, so none of its alerts were shown."""
    with _relayed_link(tmp_path) as link:
        app = link.app
        for i in (1, 2, 3):  # seqs 0..2
            link.pub.publish_alert(_alert(i))
        assert wait_for(lambda: len(_texts(app)) == 3, 10), _texts(app)
        link.relay.cut()
        assert wait_for(lambda: not link.alive(), 15)
        link.restart_payload()
        for i in (1, 2, 3, 4):  # the new run's seqs 0..3, its track ids from 1 again
            link.pub.publish_alert(_alert(i))
        assert wait_for(lambda: _sent_alerts(link.pub) == 4, 5)
        link.relay.restore()
        assert wait_for(lambda: len(_texts(app)) == 7, 15), _texts(app)
        time.sleep(0.5)
        texts = _texts(app)
        assert len(texts) == 7 and all("late" in t for t in texts[3:])
        assert [t.split(":", 1)[1].split(" (")[0].strip() for t in texts[3:]] == [
            f"Intruder #{i} confirmed" for i in (1, 2, 3, 4)]
        assert app.engine.restarts == {"uas1": 1}


# ---- restart races, made deterministic: the real GroundApp code, its zenoh session's
# ``get`` answered by a stand-in of the payload's history queryable, and samples handed to
# its subscription callbacks in a chosen order

_OLD_WALL, _NEW_WALL = 1_000_000_000, 9_000_000_000


def _envelope(kind: m.Kind, seq: int, wall_ns: int, body: dict[str, Any],
              t_us: int = 0, run_id: str | None = None) -> bytes:
    return m.encode(m.envelope(kind, "uas1", t_us, body, seq=seq, wall_time_ns=wall_ns,
                               run_id=run_id))


def _alert_env(seq: int, track_id: int, wall_ns: int, run_id: str | None = None) -> bytes:
    return _envelope(m.Kind.ALERT, seq, wall_ns, m.alert_body(_alert(track_id)), 0, run_id)


def _tracks_env(seq: int, wall_ns: int, t_us: int, lon: float) -> bytes:
    fix = GeoFix(47.0, lon, 0.0, 2.0)
    t = dataclasses.replace(track(1, 10.0, 20.0, geo=fix), t_us=t_us)
    return _envelope(m.Kind.TRACKS, seq, wall_ns, m.tracks_body([t]), t_us)


def _sample(kind: str, raw: bytes) -> Any:
    return SimpleNamespace(key_expr=f"uas/uas1/payload/{kind}",
                           payload=SimpleNamespace(to_bytes=lambda: raw), attachment=None)


def _presence(app: GroundApp, alive: bool) -> None:
    app._on_alive(SimpleNamespace(  # type: ignore[arg-type]
        key_expr="uas/uas1/payload/alive",
        kind=zenoh.SampleKind.PUT if alive else zenoh.SampleKind.DELETE))


class _History:
    """The payload's history queryable for ``app._session.get``: the kept envelopes above
    ``since``, all of them when ``since`` is above the newest (payload/publish/_queryables.py);
    ``between``, when set, runs once after the first reply (a live sample landing while the
    replies are collected)."""

    def __init__(self, real: Any, kept: list[bytes]) -> None:
        self.real, self.kept = real, kept
        self.asked: list[int] = []
        self.between: Callable[[], None] | None = None

    def get(self, selector: str, **_: Any) -> Iterator[Any]:
        since = int(selector.split("since=")[1])
        self.asked.append(since)
        seqs = [json.loads(raw)["seq"] for raw in self.kept]
        if since > max(seqs, default=-1):
            since = -1
        for i, raw in enumerate(r for r, seq in zip(self.kept, seqs, strict=True)
                                if seq > since):
            if i == 1 and self.between is not None:
                between, self.between = self.between, None
                between()
            yield SimpleNamespace(ok=SimpleNamespace(
                payload=SimpleNamespace(to_bytes=lambda raw=raw: raw)), err=None)

    def __getattr__(self, name: str) -> Any:  # close() and the rest: the real session
        return getattr(self.real, name)


@contextlib.contextmanager
def _scripted_app(tmp_path: Path) -> Iterator[tuple[GroundApp, _History]]:
    # the port has no payload: only the samples and history replies of the test reach it
    app = GroundApp([f"tcp/127.0.0.1:{free_port()}"], RulesConfig(payload_degraded=False),
                    tmp_path / "j.jsonl")
    hist = _History(app._session, [])
    app._session = hist  # type: ignore[assignment]
    try:
        yield app, hist
    finally:
        app.close()


def _payload_alert_texts(app: GroundApp) -> list[str]:
    return [a.text.split(":", 1)[1].split(" (")[0].strip() for a in app.state.alerts
            if a.detail.get("source") == "payload"]


def _settle(app: GroundApp, hist: _History, n_asked: int) -> None:
    """Wait until the fetch thread has asked ``n_asked`` times and taken the replies."""
    assert wait_for(lambda: len(hist.asked) >= n_asked and app._fetches.empty(), 10)
    time.sleep(0.5)


@pytest.mark.timeout(60)
def test_a_restart_whose_new_seqs_passed_the_old_ones_is_told_by_the_run_id(
        tmp_path: Path) -> None:
    with _scripted_app(tmp_path) as (app, hist):
        # GIVEN the old run's intruders #1..#3 (seqs 0..2) heard live, then a long dropout
        _presence(app, True)
        for seq in range(3):
            app._on_sample(_sample("alerts", _alert_env(seq, seq + 1, _OLD_WALL + seq, "a" * 16)))
        _presence(app, False)
        _settle(app, hist, 1)
        # AND the payload restarted unheard and ran on: its history keeps seqs 100..102 only
        # (intruders #1..#3 of the new run), no seq of it at or below the old run's
        hist.kept = [_alert_env(100 + i, i + 1, _NEW_WALL + i, "b" * 16) for i in range(3)]
        # WHEN the link is back
        _presence(app, True)
        _settle(app, hist, 2)
        # THEN the new run's intruders are raised (before: neither a seq going back nor a
        # seq delivered twice told the restart, and the old run's keys held them back)
        texts = _payload_alert_texts(app)
        assert sorted(texts) == sorted([f"Intruder #{i} confirmed" for i in (1, 2, 3)] * 2), \
            texts
        assert app.engine.restarts == {"uas1": 1}


@pytest.mark.timeout(60)
def test_a_restart_seen_live_while_the_history_replies_come_is_handled_once(
        tmp_path: Path) -> None:
    with _scripted_app(tmp_path) as (app, hist):
        # GIVEN the old run's intruders #1..#7 (seqs 0..6) heard live, then a dropout
        _presence(app, True)
        for seq in range(7):
            app._on_sample(_sample("alerts", _alert_env(seq, seq + 1, _OLD_WALL + seq)))
        _presence(app, False)
        _settle(app, hist, 1)
        # AND the payload restarted unheard: its new intruders #1..#4 are kept (seqs 0..3)
        new = [_alert_env(seq, seq + 1, _NEW_WALL + seq) for seq in range(6)]
        hist.kept = new[:4]
        # WHEN the link is back and its next alert (#5, seq 4) comes live while the history
        # replies are being collected
        def live_meanwhile() -> None:
            hist.kept = new[:5]
            app._on_sample(_sample("alerts", new[4]))
        hist.between = live_meanwhile
        _presence(app, True)
        _settle(app, hist, 2)
        # AND then its #6 comes live, and the link drops and comes back once more
        app._on_sample(_sample("alerts", new[5]))
        hist.kept = new
        _presence(app, False)
        _presence(app, True)
        _settle(app, hist, len(hist.asked) + 1)
        # THEN one restart; each run's intruders shown once (before: the history's replies
        # counted as a second restart, which forgot the key of the live #5, so the next
        # fetch raised it again)
        texts = _payload_alert_texts(app)
        assert sorted(texts) == sorted([f"Intruder #{i} confirmed" for i in range(1, 8)]
                                       + [f"Intruder #{i} confirmed" for i in range(1, 7)]), \
            texts
        assert app.engine.restarts == {"uas1": 1}


@pytest.mark.timeout(60)
def test_a_gap_fetch_that_meets_a_restart_and_a_live_alert_raises_nothing_twice(
        tmp_path: Path) -> None:
    """The audit's interleaving: a fetch asked from the old run's last seq (a seq jump) is
    answered with the new run's seqs 0..1; its live seq 2 lands meanwhile, its seq 3 after."""
    with _scripted_app(tmp_path) as (app, hist):
        for seq in range(5):
            app._on_sample(_sample("alerts", _alert_env(seq, seq + 1, _OLD_WALL + seq)))
        new = [_alert_env(seq, seq + 1, _NEW_WALL + seq) for seq in range(4)]
        hist.kept = new[:2]

        def live_meanwhile() -> None:
            hist.kept = new[:3]
            app._on_sample(_sample("alerts", new[2]))
        hist.between = live_meanwhile
        app._fetch_history("uas1", 4)
        hist.kept = new
        app._on_sample(_sample("alerts", new[3]))
        _settle(app, hist, 2)  # the new run's seqs 0..1 were never seen live: all asked
        app._fetch_history("uas1", -1)  # the link back once more: all kept, copies now
        texts = _payload_alert_texts(app)
        assert sorted(texts) == sorted([f"Intruder #{i} confirmed" for i in range(1, 6)]
                                       + [f"Intruder #{i} confirmed" for i in range(1, 5)]), \
            texts
        assert app.engine.restarts == {"uas1": 1}


@pytest.mark.timeout(60)
def test_a_restart_seen_in_the_track_lists_first_is_not_handled_again_by_the_history(
        tmp_path: Path) -> None:
    with _scripted_app(tmp_path) as (app, hist):
        # GIVEN the old run: intruder #1 in its track lists (30 s of stream time, at 8.000 E)
        # and its alerts #1, #2 (seqs 0, 1), heard live; then a dropout
        _presence(app, True)
        for seq in range(10):
            app._on_sample(_sample("tracks", _tracks_env(seq, _OLD_WALL + seq,
                                                         30_000_000 + seq * 100_000, 8.0)))
        for seq in range(2):
            app._on_sample(_sample("alerts", _alert_env(seq, seq + 1, _OLD_WALL + seq)))
        _presence(app, False)
        _settle(app, hist, 1)
        before = len(app.state.alerts)
        # WHEN the payload, restarted unheard, sends a track list (its counter from 0, its
        # own intruder #1 1 km east) before the history replies come; its alerts #1, #2
        # (seqs 0, 1) were sent during the dropout
        hist.kept = [_alert_env(seq, seq + 1, _NEW_WALL + seq) for seq in range(2)]
        app._on_sample(_sample("tracks", _tracks_env(0, _NEW_WALL, 0, 8.013)))
        _presence(app, True)
        _settle(app, hist, 2)
        # THEN one restart: the new #1 announced once (its track list and its alert share the
        # key), its #2 shown late (before: asked from seq 1, the payload had none above it)
        assert app.engine.restarts == {"uas1": 1}
        new_run = app.state.alerts[before:]
        assert [(a.rule, a.subject, a.detail.get("late")) for a in new_run] == [
            ("intruder_new", "1", None), ("intruder_new", "2", True)], \
            [a.text for a in app.state.alerts]
        # AND the live map shows the new #1 alone, not a line from the old one
        pts = app.state.flights()["uas1"].tracks[1].points
        assert pts and all(p.lon_deg > 8.01 for p in pts)


def test_gap_tracker_asks_for_what_never_came_and_delivers_each_alert_once() -> None:
    g = AlertGaps()
    assert g.live("v", 0, 100) == (True, None)
    assert g.live("v", 1, 101) == (True, None)
    assert g.live("v", 4, 104) == (True, 1)  # 2 and 3 never came: ask from 1
    assert g.recovered("v", 2, 102) and g.recovered("v", 3, 103)
    assert not g.recovered("v", 4, 104)  # already delivered live
    assert not g.went_back("v", 3, 103)  # a live copy of a recovered one: no restart
    assert g.live("v", 3, 103) == (False, None)
    # the token comes back: everything kept is asked; copies are not new, nor a restart
    replies = [(seq, 100 + seq) for seq in range(6)]
    assert not g.conflicts("v", replies)
    assert [g.recovered("v", seq, w) for seq, w in replies] == [False] * 5 + [True]
    # a payload restart: a live seq back with another wall time, or a history reply whose
    # seq was delivered with another wall time; the app forgets, then delivers afresh
    assert g.went_back("v", 0, 900) and g.conflicts("v", [(7, 907), (0, 900)])
    g.forget("v")
    assert not g.went_back("v", 0, 900) and g.live("v", 0, 900) == (True, None)
    assert not g.conflicts("v", [(0, 900), (1, 901)])
    # first heard in the middle of a run: everything before it is asked for
    assert g.live("w", 5, 505) == (True, -1)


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
