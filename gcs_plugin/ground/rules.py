"""Operator alert rules of the ground app, read from TOML, and their de-duplication.

Rules (``configs/gcs_rules.toml`` is the commented example)::

    [intruder_new]      enabled          a track seen confirmed for the first time, or the
                                         payload's own intruder_new alert (same key: once)
    [geofence]          enabled          a geolocated reported track inside a fence
    [[geofence.fence]]  name, polygon = [[lat, lon], ...]
    [payload_lost]      enabled          the vehicle's liveliness token went away
    [payload_degraded]  enabled, max_discard_fraction, bad_recorder_states,
                        bad_camera_states, health_timeout_s
    [dedup]             cooldown_s       a cleared key fires again only after this

Every alert has a key (rule, vehicle, subject). A key fires once and stays *active* until
its condition clears (the track leaves the fence, the payload comes back, health is good
again); the same key re-fires only after clearing and ``cooldown_s`` after its last firing.
Repeats suppressed this way are counted in ``suppressed``. A condition told only at its
transition (the payload lost: the token's DELETE; a payload's own degraded alert) that comes
back within the cooldown is *held*, and told when the cooldown ends unless it cleared
meanwhile (before, it was suppressed for good: a payload lost a second time within 30 s, a
radio link flapping at range and then the drone down, never raised an alert; the other
conditions are offered again while they last). A key not offered for
``RETIRE_S`` (its track ended, its alert went by, the vehicle went quiet) is forgotten
(``retired``): the app runs for days and every intruder and alert makes a key, so they must
not be kept for ever; offered again after that silence it fires as new. A payload that restarts (its
per-kind message counter ``seq`` goes back, or the app sees it in the alert history) numbers
its tracks and alerts from 1 again: the keys of its previous run are forgotten, so its new
intruder #1 is announced (``restarts``; once per restart, however many signs of it come).
Two payloads publishing under one vehicle name (the same ``run.vehicle`` on two drones) are
told apart by their run ids: a run id that comes back after another replaced it is not a
restart but a second payload, which raises ``vehicle_clash`` once; its messages are dropped
(counted) while the newest run is heard, so the two do not take turns "restarting".

``payload_degraded`` is keyed per condition, ``condition/<name>``, shared by both sources of
it: the ground's health rule (``discard``, ``recorder``, ``camera`` from the health reports,
each cleared by a report where that reason is gone; ``health_stale`` when the reports stop,
cleared by the next report) and the payload's own alerts, which name their condition
(``Alert.condition``: the same three plus ``clock`` and ``mavlink``, that only the payload
checks). Whichever source tells a condition first raises it; the other is suppressed. The
payload's ``payload_recovered`` of a condition clears its key. A payload alert without a
condition (payloads and logs from before the field) is keyed by its id, ``alert/<id>``.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Callable, Collection, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from gcs_plugin.ground.geofence import Geofence
from payload.errors import ConfigError

Key = tuple[str, str, str]
SEVERITY = {"intruder_new": 1, "geofence": 1, "payload_lost": 2, "payload_degraded": 4,
            "payload_alert": 4, "vehicle_clash": 2}


LATE_SUFFIX = " (delivered late: missed on the link)"  # an alert fetched from history
# a dedup key not offered for this long is forgotten: longer than any track's coasting or a
# health report's silence, so a live subject keeps its key
RETIRE_S = 600.0
# run ids remembered per vehicle (the most recently heard): a vehicle's payload restarts at
# every flight and each start has a new run id; two payloads sharing a name are both recent
MAX_RUNS = 16
# the conditions the ground's health rule checks itself, and its own "reports stopped": their
# keys follow the health reports, which a restarted payload goes on sending
HEALTH_CONDITIONS = ("discard", "recorder", "camera")
HEALTH_STALE = "health_stale"


def condition_subject(condition: str) -> str:
    """The ``payload_degraded`` subject of one condition, whichever source tells it."""
    return f"condition/{condition}"


@dataclass(frozen=True)
class RulesConfig:
    """The rules the operator configured (defaults: everything on, no fences)."""

    intruder_new: bool = True
    geofence: bool = True
    fences: tuple[Geofence, ...] = ()
    payload_lost: bool = True
    payload_degraded: bool = True
    max_discard_fraction: float = 0.5
    bad_recorder_states: tuple[str, ...] = ("failed",)
    bad_camera_states: tuple[str, ...] = ("lost",)
    health_timeout_s: float = 5.0
    cooldown_s: float = 30.0


_KNOWN: dict[str, set[str]] = {
    "intruder_new": {"enabled"}, "geofence": {"enabled", "fence"},
    "payload_lost": {"enabled"},
    "payload_degraded": {"enabled", "max_discard_fraction", "bad_recorder_states",
                         "bad_camera_states", "health_timeout_s"},
    "dedup": {"cooldown_s"},
}


def _num(d: Mapping[str, Any], key: str, dotted: str, default: float, lo: float,
         hi: float) -> float:
    v = d.get(key, default)
    if isinstance(v, bool) or not isinstance(v, int | float) or not lo <= v <= hi:
        raise ConfigError(dotted, f"must be a number in [{lo}, {hi}], got {v!r}")
    return float(v)


def _bool(d: Mapping[str, Any], dotted: str) -> bool:
    v = d.get("enabled", True)
    if not isinstance(v, bool):
        raise ConfigError(dotted + ".enabled", f"must be true or false, got {v!r}")
    return v


def _strs(d: Mapping[str, Any], key: str, dotted: str, default: tuple[str, ...]
          ) -> tuple[str, ...]:
    v = d.get(key, list(default))
    if not isinstance(v, list) or not all(isinstance(s, str) for s in v):
        raise ConfigError(dotted, f"must be a list of strings, got {v!r}")
    return tuple(v)


def _fence(i: int, f: Any) -> Geofence:
    dotted = f"geofence.fence[{i}]"
    if not isinstance(f, dict) or set(f) - {"name", "polygon"}:
        raise ConfigError(dotted, "needs only 'name' and 'polygon' = [[lat, lon], ...]")
    poly = f.get("polygon")
    if not isinstance(poly, list) or not all(
            isinstance(p, list) and len(p) == 2
            and all(isinstance(c, int | float) and not isinstance(c, bool) for c in p)
            for p in poly):
        raise ConfigError(dotted + ".polygon", f"must be a list of [lat, lon] pairs, got {poly!r}")
    try:
        return Geofence(str(f.get("name", f"fence{i}")),
                        tuple((float(a), float(b)) for a, b in poly))
    except ValueError as exc:
        raise ConfigError(dotted + ".polygon", str(exc)) from None


def parse_rules(doc: Mapping[str, Any]) -> RulesConfig:
    """A :class:`RulesConfig` from a parsed TOML document; unknown keys are errors."""
    for section, val in doc.items():
        if section not in _KNOWN:
            raise ConfigError(section, f"unknown rules section; known: {sorted(_KNOWN)}")
        if not isinstance(val, dict):
            raise ConfigError(section, "must be a table")
        extra = set(val) - _KNOWN[section]
        if extra:
            raise ConfigError(f"{section}.{sorted(extra)[0]}",
                              f"unknown key; known: {sorted(_KNOWN[section])}")
    g = doc.get("geofence", {})
    fences = g.get("fence", [])
    if not isinstance(fences, list):
        raise ConfigError("geofence.fence", "must be an array of tables [[geofence.fence]]")
    deg = doc.get("payload_degraded", {})
    return RulesConfig(
        intruder_new=_bool(doc.get("intruder_new", {}), "intruder_new"),
        geofence=_bool(g, "geofence"),
        fences=tuple(_fence(i, f) for i, f in enumerate(fences)),
        payload_lost=_bool(doc.get("payload_lost", {}), "payload_lost"),
        payload_degraded=_bool(deg, "payload_degraded"),
        max_discard_fraction=_num(deg, "max_discard_fraction",
                                  "payload_degraded.max_discard_fraction", 0.5, 0.0, 1.0),
        bad_recorder_states=_strs(deg, "bad_recorder_states",
                                  "payload_degraded.bad_recorder_states", ("failed",)),
        bad_camera_states=_strs(deg, "bad_camera_states", "payload_degraded.bad_camera_states",
                                ("lost",)),
        health_timeout_s=_num(deg, "health_timeout_s", "payload_degraded.health_timeout_s",
                              5.0, 0.5, 3600.0),
        cooldown_s=_num(doc.get("dedup", {}), "cooldown_s", "dedup.cooldown_s", 30.0, 0.0,
                        86400.0),
    )


def load_rules(path: str | Path | None) -> RulesConfig:
    """Rules from a TOML file (None: the defaults)."""
    if path is None:
        return RulesConfig()
    try:
        raw = Path(path).read_bytes()
    except OSError as exc:
        raise ConfigError("rules", f"cannot read {path}: {exc.strerror or exc}") from None
    try:
        # utf-8-sig: a file saved by Windows Notepad starts with a byte-order mark, which
        # tomllib refused as "Invalid statement (at line 1, column 1)"
        doc = tomllib.loads(raw.decode("utf-8-sig"))
    except UnicodeDecodeError as exc:
        at = exc.start + len(raw) - len(exc.object)  # the decoder's offsets skip the mark
        raise ConfigError("rules", f"{path} is not UTF-8 text (byte 0x{raw[at]:02x} at "
                                   f"offset {at}); TOML files are UTF-8") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError("rules", f"{path} is not valid TOML: {exc}") from None
    return parse_rules(doc)


@dataclass(slots=True)
class Fired:
    """What a rule raised; the app numbers, journals and shows it."""

    rule: str
    vehicle: str
    subject: str
    text: str
    severity: int
    detail: dict[str, Any] = field(default_factory=dict)


class Deduper:
    """Active keys and their last firing (monotonic s); see the module docstring.

    :param retire_s: a key not offered for this long is forgotten (at least ``cooldown_s``).
    """

    def __init__(self, cooldown_s: float, retire_s: float = RETIRE_S) -> None:
        self.cooldown_s = cooldown_s
        self.retire_s = max(retire_s, cooldown_s)
        self.active: set[Key] = set()
        self.last_s: dict[Key, float] = {}
        self.suppressed = 0
        self.retired = 0  # keys forgotten after retire_s without an offer
        # when each key was last offered: an intruder_new key is never cleared (the track's
        # end is not a condition that clears) and a payload alert's key names one alert, so
        # without this the keys of every track and alert of a days-long session were kept
        self._offered: dict[Key, float] = {}
        self._next_sweep_s = -math.inf
        # refused by the cooldown alone, of a condition nothing offers again (the token's
        # DELETE, a payload alert): told when the cooldown ends, unless it cleared meanwhile
        self.held: dict[Key, Fired] = {}

    def offer(self, key: Key, now_s: float) -> bool:
        """True when ``key`` may fire now (and marks it active)."""
        prev = self._offered.get(key)
        if prev is not None and now_s - prev > self.retire_s:
            self._retire(key)  # as the sweep would have: not up to when the sweep ran
        self._offered[key] = now_s
        if now_s >= self._next_sweep_s:
            self._sweep(now_s)
        last = self.last_s.get(key)
        if key in self.active or (last is not None and now_s - last < self.cooldown_s):
            self.suppressed += 1
            return False
        self.active.add(key)
        self.last_s[key] = now_s
        return True

    def clear(self, key: Key) -> None:
        self.active.discard(key)
        self.held.pop(key, None)

    def hold(self, key: Key, fired: Fired) -> None:
        """``fired`` was just refused for ``key``: if by its cooldown (the key is not
        active), it is told by :meth:`due` when the cooldown ends."""
        if key not in self.active:
            self.held[key] = fired

    def due(self, now_s: float) -> list[Fired]:
        """The held alerts whose cooldown has ended (their keys now active)."""
        out = []
        for key in [k for k in self.held
                    if now_s - self.last_s.get(k, -math.inf) >= self.cooldown_s]:
            fired = self.held.pop(key, None)  # None: retired by the sweep of an offer here
            if fired is not None and self.offer(key, now_s):
                out.append(fired)
        return out

    def _retire(self, key: Key) -> None:
        del self._offered[key]
        self.active.discard(key)
        self.held.pop(key, None)
        self.last_s.pop(key, None)
        self.retired += 1

    def _sweep(self, now_s: float) -> None:
        """Forget the keys not offered for ``retire_s`` (amortised: at most every quarter of
        it, so the keys held are those of the last ``1.25 * retire_s``)."""
        for key in [k for k, t in self._offered.items() if now_s - t > self.retire_s]:
            self._retire(key)
        self._next_sweep_s = now_s + self.retire_s / 4

    def forget(self, vehicle: str, rules: tuple[str, ...], subject_prefix: str = "",
               keep: Collection[str] = ()) -> None:
        """Drop ``vehicle``'s keys of ``rules`` (whose subject starts with
        ``subject_prefix``, other than the subjects in ``keep``) altogether, active and
        cooldown: their subjects now name other things (a restarted payload's ids)."""
        for key in [k for k in self._offered
                    if k[1] == vehicle and k[0] in rules and k[2].startswith(subject_prefix)
                    and k[2] not in keep]:
            self.active.discard(key)
            self.last_s.pop(key, None)
            self.held.pop(key, None)
            del self._offered[key]


class RuleEngine:
    """Turns decoded payload messages and presence changes into de-duplicated alerts.

    All inputs are plain values (already decoded), so the engine is tested without zenoh.

    :param on_restart: called with the vehicle each time a payload restart is handled, however
        it was noticed (the app forgets its delivered alerts and the live map's trails there,
        so that one restart is acted on once).
    """

    def __init__(self, cfg: RulesConfig,
                 on_restart: Callable[[str], None] | None = None) -> None:
        self.cfg = cfg
        self.on_restart = on_restart
        self.dedup = Deduper(cfg.cooldown_s)
        self._health_s: dict[str, float] = {}
        self._alive: dict[str, bool] = {}
        self._last_seq: dict[tuple[str, str], int] = {}
        self._run_id: dict[str, str] = {}
        self._runs: dict[str, dict[str, float]] = {}  # vehicle -> run id -> last heard (s)
        self.restarts: dict[str, int] = {}  # payload restarts seen per vehicle
        self.clashes: dict[str, int] = {}  # messages dropped: another payload of the name
        # (vehicle, condition) -> (alert id, degraded) of the newest payload alert applied to
        # the condition's key: one fetched late from the history may be older than one heard
        # live, and must not undo it
        self._condition_news: dict[tuple[str, str], tuple[int, bool]] = {}

    def note_run(self, vehicle: str, run_id: str | None, now_s: float = 0.0) -> bool:
        """The envelope's ``run_id`` (random per payload start; None from payloads without
        one). A change is a restart, told at the new run's first message however long this
        app was not listening: the counters going back (:meth:`_seen`) tell it only while
        the new run's seqs are below the old run's last ones.

        False: the message is of a run that an other one replaced and that is still heard,
        i.e. a second payload under this vehicle name; the caller drops it and raises
        :meth:`on_vehicle_clash`. Taking it for a restart each time the two alternated
        forgot every key on every message and re-raised each intruder at the list rate. Once
        the current run has been silent for ``health_timeout_s`` (that payload stopped, or
        was renamed), the other one is taken as the vehicle again."""
        if run_id is None:
            return True
        last = self._run_id.get(vehicle)
        runs = self._runs.setdefault(vehicle, {})
        if (run_id != last and run_id in runs and last is not None
                and now_s - runs[last] <= self.cfg.health_timeout_s):
            self.clashes[vehicle] = self.clashes.get(vehicle, 0) + 1
            return False
        runs[run_id] = now_s
        if len(runs) > MAX_RUNS:
            del runs[min(runs, key=runs.__getitem__)]  # the run heard least recently
        self._run_id[vehicle] = run_id
        if last is not None and last != run_id:
            self.payload_restarted(vehicle)
        return True

    def on_vehicle_clash(self, vehicle: str, run_id: str, now_s: float) -> list[Fired]:
        """A message :meth:`note_run` refused: said once (the key is never cleared; every
        refused message offers it, so it retires only once the clash stopped)."""
        out: list[Fired] = []
        self._fire(out, "vehicle_clash", vehicle, "run_id",
                   f"{vehicle}: two payloads publish as vehicle {vehicle!r} (runs "
                   f"{self._run_id.get(vehicle)} and {run_id}); only run "
                   f"{self._run_id.get(vehicle)} is shown, the other's tracks and alerts are "
                   "dropped: give each its own run.vehicle",
                   now_s, run_ids=[self._run_id.get(vehicle), run_id])
        return out

    def _seen(self, vehicle: str, kind: str, seq: int) -> None:
        """Track the per-kind message counter. One that goes back means the payload restarted:
        its track ids and alert ids start again from 1, so the keys of its previous run
        (intruder #1, alert 3, a fence entry of #2) must not hide the new run's alerts."""
        last = self._last_seq.get((vehicle, kind))
        self._last_seq[(vehicle, kind)] = seq
        if last is None or seq >= last:
            return
        self.payload_restarted(vehicle, keep=kind)

    def payload_restarted(self, vehicle: str, keep: str | None = None) -> None:
        """Forget the keys of the payload's previous run (seen by a counter that went back,
        or by its alert history replying an alert seq already delivered with another wall
        time); ``keep``: the kind whose counter already belongs to the new run.

        Every part of the app's picture of the old run goes here at once (keys, counters, and
        through ``on_restart`` delivered alerts and trails): a piece left behind would be
        taken later for a second restart, and forgetting again would drop the keys the new
        run has raised since, so its alerts would be raised twice."""
        self.restarts[vehicle] = self.restarts.get(vehicle, 0) + 1
        self.dedup.forget(vehicle, ("intruder_new", "payload_alert", "geofence"))
        self.dedup.forget(vehicle, ("payload_degraded",), "alert/")  # the payload's own
        # a condition only the payload checks (clock, mavlink) is announced by the new run
        # afresh, and its recovery may never come (the new run was never degraded): kept, its
        # key would hold the next degradation back. The health rule's keys are kept: the new
        # run's reports clear them or keep them true, and the fact is not told twice.
        self.dedup.forget(vehicle, ("payload_degraded",), "condition/",
                          keep={condition_subject(c) for c in (*HEALTH_CONDITIONS, HEALTH_STALE)})
        for news in [k for k in self._condition_news if k[0] == vehicle]:
            del self._condition_news[news]  # alert ids start again from 1
        for other in [k for k in self._last_seq if k[0] == vehicle and k[1] != keep]:
            del self._last_seq[other]  # the other kinds' counters restarted too
        if self.on_restart is not None:
            self.on_restart(vehicle)

    def _fire(self, out: list[Fired], rule: str, vehicle: str, subject: str, text: str,
              now_s: float, hold: bool = False, **detail: Any) -> None:
        """``hold``: the condition is not offered again while it lasts (it is told at a
        transition), so a refusal by the cooldown alone is held (:meth:`Deduper.hold`)."""
        key = (rule, vehicle, subject)
        if self.dedup.offer(key, now_s):
            out.append(Fired(rule, vehicle, subject, text, SEVERITY[rule], detail))
        elif hold:
            self.dedup.hold(key, Fired(rule, vehicle, subject, text, SEVERITY[rule], detail))

    def on_tracks(self, vehicle: str, seq: int, tracks: list[dict[str, Any]],
                  now_s: float) -> list[Fired]:
        out: list[Fired] = []
        self._seen(vehicle, "tracks", seq)
        for t in tracks:
            tid = int(t["track_id"])
            status = t.get("status")
            if self.cfg.intruder_new and status == "confirmed":
                self._fire(out, "intruder_new", vehicle, str(tid),
                           f"{vehicle}: new confirmed intruder #{tid}", now_s, track_id=tid,
                           seq=seq, source="tracks")
            geo = t.get("geo")
            if not (self.cfg.geofence and self.cfg.fences):
                continue
            reported = status in ("confirmed", "coasting")
            for fence in self.cfg.fences:
                key_subject = f"{fence.name}/{tid}"
                lat = None if geo is None else geo.get("lat_deg")
                lon = None if geo is None else geo.get("lon_deg")
                inside = (reported and lat is not None and lon is not None
                          and math.isfinite(lat) and math.isfinite(lon)
                          and fence.contains(lat, lon))
                if inside:
                    self._fire(out, "geofence", vehicle, key_subject,
                               f"{vehicle}: intruder #{tid} inside geofence {fence.name!r}",
                               now_s, track_id=tid, seq=seq, fence=fence.name, lat_deg=lat,
                               lon_deg=lon)
                else:
                    self.dedup.clear(("geofence", vehicle, key_subject))
        return out

    def on_payload_alert(self, vehicle: str, seq: int, alert: dict[str, Any],
                         now_s: float, late: bool = False) -> list[Fired]:
        """The payload's own alerts: intruder_new shares the ground rule's key; the rest
        are shown as they come (keyed by their alert id). ``late``: fetched from the
        payload's alert history after the link was down (its seq is older than the live
        ones, which is not a restart)."""
        out: list[Fired] = []
        if not late:
            self._seen(vehicle, "alerts", seq)
        kind = str(alert.get("kind"))
        text = f"{vehicle}: {alert.get('text', kind)}"
        if late:
            text += LATE_SUFFIX
        detail = {"seq": seq, "alert_id": alert.get("alert_id"), "source": "payload",
                  "late": late,
                  "track_id": alert.get("track_id", -1), "lat_deg": alert.get("lat_deg"),
                  "lon_deg": alert.get("lon_deg"), "payload_severity": alert.get("severity")}
        cond = alert.get("condition")
        cond = cond if isinstance(cond, str) and cond else None
        by_id = f"alert/{alert.get('alert_id')}"
        if cond is not None:
            detail["condition"] = cond
        if kind == "intruder_new" and self.cfg.intruder_new:
            self._fire(out, "intruder_new", vehicle, str(alert.get("track_id", -1)), text,
                       now_s, **detail)
        elif kind == "payload_degraded" and self.cfg.payload_degraded:
            # one key per condition, shared with the ground's health rule: one shared key
            # ("health") for all of them suppressed the payload's MAVLink or clock alert
            # while the ground's discard alert was active, and one per alert id told a
            # condition both sources see twice. Without a condition (an older payload) the
            # alert id, so that it is never suppressed by another condition.
            subject = by_id
            if cond is not None:
                newest, newest_degraded = self._condition_newest(vehicle, cond, alert, True)
                # older than the condition's recovery: told (it was missed), but by its id,
                # so it neither holds the recovered condition's key nor starts its cooldown
                subject = condition_subject(cond) if newest or newest_degraded else by_id
            self._fire(out, "payload_degraded", vehicle, subject, text, now_s,
                       hold=subject != by_id, **detail)
        elif kind == "payload_recovered":
            # not shown (the key clearing is the news); without a condition it cannot say
            # which key is over, and the health rule clears its own keys from the reports
            if cond is not None and self._condition_newest(vehicle, cond, alert, False)[0]:
                self.dedup.clear(("payload_degraded", vehicle, condition_subject(cond)))
        elif kind != "intruder_new":
            self._fire(out, "payload_alert", vehicle, f"alert/{alert.get('alert_id')}", text,
                       now_s, **detail)
        return out

    def _condition_newest(self, vehicle: str, cond: str, alert: Mapping[str, Any],
                          degraded: bool) -> tuple[bool, bool]:
        """Whether ``alert`` is the newest news of ``cond`` (kept as such if so), and
        whether the newest news is degraded. The payload numbers its alerts in order; an
        alert without an integer id is taken as newest."""
        aid = alert.get("alert_id")
        prev = self._condition_news.get((vehicle, cond))
        if isinstance(aid, int) and not isinstance(aid, bool):
            if prev is not None and aid < prev[0]:
                return False, prev[1]
            self._condition_news[(vehicle, cond)] = (aid, degraded)
        return True, degraded

    def on_health(self, vehicle: str, health: dict[str, Any], now_s: float) -> list[Fired]:
        """The ground's own degraded rule: one key per reason (:data:`HEALTH_CONDITIONS`,
        shared with the payload's alerts of that condition), cleared once the reason is
        gone; a report at all clears ``health_stale``."""
        out: list[Fired] = []
        self._health_s[vehicle] = now_s
        if not self.cfg.payload_degraded:
            return out
        self.dedup.clear(("payload_degraded", vehicle, condition_subject(HEALTH_STALE)))
        why: dict[str, str | None] = {}  # condition -> reason, None: that one is fine
        # null on the wire is a NaN on the payload (docs/zenoh_schema.md): unknown, neither
        # a reason nor a recovery (its key stays as it is); float(None) raised here and hid
        # a failed recorder or a lost camera too
        disc = health.get("discard_fraction")
        if isinstance(disc, int | float) and not isinstance(disc, bool):
            why["discard"] = (f"discarding {disc:.0%} of events"
                              if disc > self.cfg.max_discard_fraction else None)
        rec, cam = health.get("recorder_state"), health.get("camera_state")
        why["recorder"] = f"recorder {rec}" if rec in self.cfg.bad_recorder_states else None
        why["camera"] = f"camera {cam}" if cam in self.cfg.bad_camera_states else None
        for cond, reason in why.items():
            subject = condition_subject(cond)
            if reason is None:
                self.dedup.clear(("payload_degraded", vehicle, subject))
            else:
                self._fire(out, "payload_degraded", vehicle, subject,
                           f"{vehicle}: payload degraded: {reason}", now_s, reasons=[reason],
                           condition=cond, source="health")
        return out

    def on_presence(self, vehicle: str, alive: bool, now_s: float) -> list[Fired]:
        out: list[Fired] = []
        was = self._alive.get(vehicle)
        self._alive[vehicle] = alive
        if alive:
            self.dedup.clear(("payload_lost", vehicle, "presence"))
            if not was:
                # the health timer starts again: the reports sent while the link was down
                # never came, and the first one after it takes a report period
                self._health_s[vehicle] = now_s
        elif was and self.cfg.payload_lost:
            self._fire(out, "payload_lost", vehicle, "presence",
                       f"{vehicle}: payload lost (liveliness token gone)", now_s, hold=True)
        return out

    def tick(self, now_s: float) -> list[Fired]:
        """Time-based rules: an alive payload whose health reports stopped; the held
        alerts whose cooldown has ended."""
        out: list[Fired] = self.dedup.due(now_s)
        if not self.cfg.payload_degraded:
            return out
        for vehicle, last in self._health_s.items():
            if self._alive.get(vehicle) and now_s - last > self.cfg.health_timeout_s:
                self._fire(out, "payload_degraded", vehicle, condition_subject(HEALTH_STALE),
                           f"{vehicle}: payload degraded: no health report for "
                           f"{now_s - last:.0f} s", now_s, reasons=["health stale"],
                           condition=HEALTH_STALE)
        return out
