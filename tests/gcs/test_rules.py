"""Ground alert rules without zenoh: config parsing, geofence geometry, de-duplication."""

from __future__ import annotations

import json
import tomllib

import pytest

from gcs_plugin.ground.geofence import Geofence, point_in_polygon
from gcs_plugin.ground.journal import Journal, read_journal
from gcs_plugin.ground.rules import RuleEngine, RulesConfig, load_rules, parse_rules
from payload.config.schema import AlertConfig
from payload.errors import ConfigError
from payload.publish.alerts import AlertRules
from payload.publish.messages import Health
from tests.gcs._procs import REPO

SQUARE = ((0.0, 0.0), (0.0, 1.0), (1.0, 1.0), (1.0, 0.0))
L_SHAPE = ((0, 0), (0, 2), (1, 2), (1, 1), (2, 1), (2, 0))  # (lat, lon)


@pytest.mark.parametrize(("lat", "lon", "inside"), [
    (0.5, 0.5, True), (1.5, 0.5, True), (1.5, 1.5, False), (0.5, 1.5, True), (-0.1, 0.5, False),
    (2.5, 0.5, False), (0.5, 2.5, False)])
def test_point_in_a_concave_polygon(lat, lon, inside):
    assert point_in_polygon(lat, lon, L_SHAPE) is inside


def test_fence_validation_names_the_problem():
    with pytest.raises(ValueError, match="at least 3"):
        Geofence("f", ((0.0, 0.0), (1.0, 1.0)))
    with pytest.raises(ValueError, match="not a valid"):
        Geofence("f", ((0.0, 0.0), (95.0, 1.0), (1.0, 0.0)))
    with pytest.raises(ValueError, match="antimeridian"):
        Geofence("f", ((0.0, -179.0), (0.0, 179.0), (1.0, 179.0)))


def test_the_example_rules_file_loads():
    cfg = load_rules(REPO / "configs" / "gcs_rules.toml")
    assert cfg.fences[0].name == "example field" and cfg.fences[0].contains(47.3975, 8.5457)
    assert cfg.cooldown_s == 30.0 and cfg.bad_recorder_states == ("failed",)


def test_a_rules_file_saved_with_a_byte_order_mark_loads(tmp_path):
    # GIVEN the example rules as Windows Notepad saves them (UTF-8 with a BOM)
    p = tmp_path / "rules.toml"
    p.write_bytes(b"\xef\xbb\xbf" + (REPO / "configs" / "gcs_rules.toml").read_bytes())
    # THEN they load as without it (refused: "Invalid statement (at line 1, column 1)")
    assert load_rules(p) == load_rules(REPO / "configs" / "gcs_rules.toml")


@pytest.mark.parametrize("head", [b"", b"\xef\xbb\xbf"])
def test_a_rules_file_not_in_utf8_is_named_with_its_byte(tmp_path, head):
    p = tmp_path / "latin1.toml"
    p.write_bytes(head + "# café\n[dedup]\n".encode("latin-1"))
    with pytest.raises(ConfigError) as e:  # was a UnicodeDecodeError traceback
        load_rules(p)
    assert f"{p} is not UTF-8 text (byte 0xe9 at offset {len(head) + 5})" in str(e.value)


@pytest.mark.parametrize(("text", "key"), [
    ("[geofense]\nenabled = true", "geofense"),
    ("[payload_lost]\nenable = true", "payload_lost.enable"),
    ("[payload_degraded]\nmax_discard_fraction = 1.5", "payload_degraded.max_discard_fraction"),
    ("[[geofence.fence]]\nname = 'a'\npolygon = [[0, 0], [1]]", "geofence.fence[0].polygon"),
    ("[[geofence.fence]]\npolygon = [[0, 0], [1, 1]]", "geofence.fence[0].polygon"),
    ("[intruder_new]\nenabled = 'yes'", "intruder_new.enabled"),
])
def test_bad_rules_name_the_dotted_key(text, key):
    with pytest.raises(ConfigError) as e:
        parse_rules(tomllib.loads(text))
    assert key in str(e.value)


def _t(tid, lat, lon, status="confirmed"):
    return {"track_id": tid, "status": status, "geo": {"lat_deg": lat, "lon_deg": lon}}


def test_geofence_fires_on_entry_only_and_again_after_leaving_and_cooldown():
    eng = RuleEngine(RulesConfig(intruder_new=False, fences=(Geofence("sq", SQUARE),),
                                 cooldown_s=10.0))
    path = [(-0.2, 0.0), (-0.1, 1.0), (0.1, 2.0), (0.3, 3.0), (-0.1, 4.0), (0.2, 5.0),
            (-0.1, 20.0), (0.5, 21.0)]
    fired = {}
    for seq, (lat, now) in enumerate(path):
        out = eng.on_tracks("v", seq, [_t(1, lat, 0.5)], now)
        if out:
            fired[seq] = out[0]
    # enters at seq 2; out at 4; back at 5 within the cooldown: suppressed; back at 7: fires
    assert sorted(fired) == [2, 7]
    assert fired[2].detail["seq"] == 2 and fired[2].subject == "sq/1"
    assert eng.dedup.suppressed >= 2
    # a tentative track inside never counts
    assert eng.on_tracks("v", 9, [_t(2, 0.5, 0.5, "tentative")], 30.0) == []


def test_intruder_new_once_per_vehicle_and_track_from_either_source():
    eng = RuleEngine(RulesConfig())
    a = eng.on_payload_alert("v1", 0, {"kind": "intruder_new", "track_id": 4, "alert_id": 1,
                                       "text": "Intruder #4 confirmed"}, 0.0)
    assert [f.rule for f in a] == ["intruder_new"]
    assert eng.on_tracks("v1", 0, [_t(4, 1, 1)], 0.1) == []  # same key
    assert [f.subject for f in eng.on_tracks("v2", 0, [_t(4, 1, 1)], 0.1)] == ["4"]
    assert eng.on_tracks("v1", 1, [_t(5, 1, 1, "tentative")], 0.2) == []


def test_lost_degraded_and_recovery():
    eng = RuleEngine(RulesConfig(cooldown_s=0.0, health_timeout_s=2.0))
    assert eng.on_presence("v", True, 0.0) == []
    ok = {"discard_fraction": 0.1, "recorder_state": "open", "camera_state": "ok"}
    assert eng.on_health("v", ok, 0.5) == []
    bad = eng.on_health("v", {**ok, "recorder_state": "failed"}, 1.0)
    assert [f.rule for f in bad] == ["payload_degraded"] and "recorder failed" in bad[0].text
    assert eng.on_health("v", {**ok, "recorder_state": "failed"}, 1.5) == []  # still active
    assert eng.on_health("v", ok, 2.0) == []  # cleared
    stale = eng.tick(4.5)
    assert [f.rule for f in stale] == ["payload_degraded"] and "no health" in stale[0].text
    lost = eng.on_presence("v", False, 5.0)
    assert [f.rule for f in lost] == ["payload_lost"]
    assert eng.on_presence("v", False, 5.1) == []
    assert eng.on_presence("v", True, 6.0) == [] and eng.on_presence("v", False, 7.0)


def test_journal_appends_and_skips_a_cut_last_line(tmp_path):
    p = tmp_path / "j.jsonl"
    j = Journal(p)
    j.write({"record": "alert", "alert_id": 1})
    j.close()
    j = Journal(p)  # reopened: appends
    j.write({"record": "ack", "alert_id": 1})
    j.close()
    with open(p, "ab") as f:
        f.write(b'{"record": "alert", "al')  # power cut mid-write
    assert read_journal(p) == [{"record": "alert", "alert_id": 1},
                               {"record": "ack", "alert_id": 1}]


def test_a_restarted_payload_announces_its_new_intruder_1():
    eng = RuleEngine(RulesConfig(cooldown_s=30.0))
    # GIVEN intruder #1 of a first run, announced (from the track lists and its own alert)
    assert [f.rule for f in eng.on_tracks("v1", 40, [_t(1, 1, 1)], 0.0)] == ["intruder_new"]
    assert eng.on_payload_alert("v1", 3, {"alert_id": 4, "kind": "intruder_new",
                                          "track_id": 1, "text": "Intruder #1"}, 0.1) == []
    assert eng.on_tracks("v1", 41, [_t(1, 1, 1)], 0.2) == []  # the same intruder: once
    assert [f.rule for f in eng.on_payload_alert(
        "v1", 4, {"alert_id": 5, "kind": "intruder_lost", "track_id": 1,
                  "text": "Intruder #1 lost"}, 0.3)] == ["payload_alert"]
    # WHEN the payload restarts (a power glitch): its counters and ids start again
    fired = eng.on_tracks("v1", 0, [_t(1, 2, 2)], 5.0)
    # THEN its new intruder #1 is announced, and its alerts numbered from 1 again show
    assert [f.rule for f in fired] == ["intruder_new"] and eng.restarts == {"v1": 1}
    lost = eng.on_payload_alert("v1", 0, {"alert_id": 5, "kind": "intruder_lost",
                                          "track_id": 1, "text": "Intruder #1 lost"}, 6.0)
    assert [f.rule for f in lost] == ["payload_alert"]
    # another vehicle's keys are untouched
    assert [f.rule for f in eng.on_tracks("v2", 0, [_t(1, 1, 1)], 6.0)] == ["intruder_new"]
    assert eng.on_tracks("v2", 1, [_t(1, 1, 1)], 6.1) == []


def test_the_health_timer_starts_again_when_the_payload_comes_back():
    eng = RuleEngine(RulesConfig(health_timeout_s=5.0))
    ok = {"discard_fraction": 0.0, "recorder_state": "open", "camera_state": "ok"}
    # GIVEN a payload reporting health every second, then a radio dropout of 10 s
    assert eng.on_presence("v", True, 0.0) == []
    for k in range(11):
        assert eng.on_health("v", ok, float(k)) == []
    assert [f.rule for f in eng.on_presence("v", False, 10.5)] == ["payload_lost"]
    assert eng.tick(15.0) == []  # a lost payload is not "degraded" as well
    # WHEN the link is back (its token first, the next health report up to a period later)
    assert eng.on_presence("v", True, 20.5) == []
    # THEN the reports missed during the dropout do not count as "stopped"
    assert eng.tick(21.0) == [] and eng.tick(25.0) == []
    # but reports that really stop after it still do
    stale = eng.tick(26.0)
    assert [f.rule for f in stale] == ["payload_degraded"] and "no health" in stale[0].text


def test_a_restart_is_handled_once_and_told_to_the_app():
    told: list[str] = []
    eng = RuleEngine(RulesConfig(), on_restart=told.append)
    eng.on_tracks("v1", 40, [_t(1, 1, 1)], 0.0)
    eng.on_payload_alert("v1", 3, {"alert_id": 4, "kind": "intruder_new", "track_id": 1}, 0.1)
    # WHEN the new run's track list and then its first alert come (both counters go back)
    assert [f.rule for f in eng.on_tracks("v1", 0, [_t(1, 2, 2)], 5.0)] == ["intruder_new"]
    assert eng.on_payload_alert("v1", 0, {"alert_id": 1, "kind": "intruder_new",
                                          "track_id": 1}, 5.1) == []
    # THEN one restart: the alerts counter belonged to the old run and was forgotten with it
    assert eng.restarts == {"v1": 1} and told == ["v1"]


def test_a_new_run_id_is_a_restart_even_when_the_counters_went_on():
    told: list[str] = []
    eng = RuleEngine(RulesConfig(cooldown_s=30.0), on_restart=told.append)
    # GIVEN intruder #1 of run "a" announced, at track list seq 40
    eng.note_run("v1", "a")
    assert [f.rule for f in eng.on_tracks("v1", 40, [_t(1, 1, 1)], 0.0)] == ["intruder_new"]
    # WHEN a list of run "b" comes whose seq is past the old run's (the app heard nothing
    # of the restart): the counters alone cannot tell
    eng.note_run("v1", "b")
    fired = eng.on_tracks("v1", 900, [_t(1, 2, 2)], 5.0)
    # THEN the new run's intruder #1 is announced, one restart is told
    assert [f.rule for f in fired] == ["intruder_new"]
    assert eng.restarts == {"v1": 1} and told == ["v1"]
    # AND the same run id again, or a payload without run ids (None), is no restart
    eng.note_run("v1", "b")
    eng.note_run("v1", None)
    assert eng.on_tracks("v1", 901, [_t(1, 2, 2)], 5.1) == [] and eng.restarts == {"v1": 1}


def test_a_days_long_session_keeps_the_dedup_keys_of_recent_subjects_only():
    # 10,000 short-lived intruders (confirmed for 1 s, then deleted), each with the payload's
    # own new/lost alerts and a geofence entry, one every 0.5 s: ~83 min of a busy sky
    from gcs_plugin.ground.rules import RETIRE_S

    eng = RuleEngine(RulesConfig(fences=(Geofence("sq", SQUARE),)))
    seq = 0
    for tid in range(1, 10_001):
        now = tid * 0.5
        for dt, status in ((0.0, "confirmed"), (1.0, "confirmed"), (1.1, "deleted")):
            seq += 1
            eng.on_tracks("v", seq, [_t(tid, 0.5, 0.5, status)], now + dt)
        for k, kind in enumerate(("intruder_new", "intruder_lost")):
            eng.on_payload_alert("v", 2 * tid + k, {"alert_id": 2 * tid + k, "kind": kind,
                                                     "track_id": tid}, now + 1.1)
    fired_per_window = 5 * (1.25 * RETIRE_S / 0.5)  # keys of the last 1.25 retire periods
    d = eng.dedup
    assert len(d.active) <= fired_per_window and len(d.last_s) <= fired_per_window
    assert d.retired >= 10_000 * 3 - fired_per_window  # new, lost and fence keys
    # a live track keeps its key however long it lives: never announced twice
    eng2 = RuleEngine(RulesConfig())
    fired = [f for i in range(100_000) for f in eng2.on_tracks("v", i, [_t(1, 0, 0)], i * 0.1)]
    assert len(fired) == 1


def test_run_ids_are_remembered_for_the_recent_runs_only():
    from gcs_plugin.ground.rules import MAX_RUNS

    eng = RuleEngine(RulesConfig())
    for i in range(10_000):  # a payload restarted 10,000 times under one name
        assert eng.note_run("v", f"run{i}", float(i * 10))
    assert len(eng._runs["v"]) == MAX_RUNS and eng.restarts == {"v": 9_999}
    # a second payload under the name, heard alongside: still told apart
    assert not eng.note_run("v", "run9998", 99_995.0) and eng.clashes == {"v": 1}


# ---- payload_degraded: one key per condition, shared by the health rule and the payload --

_OK = {"discard_fraction": 0.1, "recorder_state": "open", "camera_state": "ok"}


def _payload_says(rules: AlertRules, t_us: int, discard: float = 0.1, recorder: str = "open",
                  mavlink_error: str | None = None) -> list[dict]:
    """The payload's own alerts for one of its health reports, as they go on the wire."""
    h = Health(t_us, 1e6, discard, recorder, "ok", mavlink_send_error=mavlink_error)
    return [json.loads(json.dumps(a.to_json())) for a in rules.on_health(h)]


def _degraded(fired) -> list[str]:
    return [f.subject for f in fired if f.rule == "payload_degraded"]


@pytest.mark.parametrize("ground_first", [True, False])
def test_a_condition_both_sources_see_is_told_once(ground_first):
    eng = RuleEngine(RulesConfig(cooldown_s=30.0))
    payload = AlertRules(AlertConfig(hold_us=0, min_repeat_us=0))
    (alert,) = _payload_says(payload, 0, discard=0.8)
    assert alert["kind"] == "payload_degraded" and alert["condition"] == "discard"
    # GIVEN the payload discarding 80 %: its health report and its own alert of it
    steps = [lambda now: eng.on_health("v", {**_OK, "discard_fraction": 0.8}, now),
             lambda now: eng.on_payload_alert("v", 0, alert, now)]
    if not ground_first:
        steps.reverse()
    # WHEN both reach the ground (either first), and the reports go on
    fired = steps[0](0.0) + steps[1](0.5)
    fired += eng.on_health("v", {**_OK, "discard_fraction": 0.8}, 1.0)
    # THEN the operator is told once (before: the health rule's "health" key and the alert's
    # id were two keys, so one fact was told twice)
    assert _degraded(fired) == ["condition/discard"], [f.text for f in fired]
    assert eng.dedup.suppressed == 2


def test_a_second_condition_while_one_is_active_is_told():
    eng = RuleEngine(RulesConfig(cooldown_s=30.0))
    payload = AlertRules(AlertConfig(hold_us=0, min_repeat_us=0))
    bad = {**_OK, "discard_fraction": 0.8}
    assert _degraded(eng.on_health("v", bad, 0.0)) == ["condition/discard"]
    (disc,) = _payload_says(payload, 0, discard=0.8)
    assert eng.on_payload_alert("v", 0, disc, 0.1) == []
    # WHEN the recorder fails as well, seen first in a health report (before: the one
    # "health" key was active for the discard, and the failed recorder went untold)
    fired = eng.on_health("v", {**bad, "recorder_state": "failed"}, 1.0)
    assert [(f.subject, f.text) for f in fired] == [
        ("condition/recorder", "v: payload degraded: recorder failed")]
    # AND the payload's own alert of it (refused writes: announced at once) is not told again
    rec = payload.degraded_now("recorder", 1_000_000, "logging stopped (ENOSPC)")
    assert rec is not None and rec.condition == "recorder"
    assert eng.on_payload_alert("v", 1, rec.to_json(), 1.1) == []
    # AND a condition only the payload checks is told beside them
    (mav,) = _payload_says(payload, 2_000_000, discard=0.8, recorder="failed",
                           mavlink_error="[Errno 101]")
    assert _degraded(eng.on_payload_alert("v", 2, mav, 2.0)) == ["condition/mavlink"]


def test_a_recovered_condition_is_told_again_after_the_cooldown():
    eng = RuleEngine(RulesConfig(cooldown_s=10.0))
    payload = AlertRules(AlertConfig(hold_us=0, min_repeat_us=0))
    seq = iter(range(100))

    def says(t_s: float, **h) -> list[str]:
        return _degraded(f for a in _payload_says(payload, int(t_s * 1e6), **h)
                         for f in eng.on_payload_alert("v", next(seq), a, t_s))

    # a condition no health report of the ground's rule clears: the payload's recovered must
    assert says(0.0, mavlink_error="[Errno 101]") == ["condition/mavlink"]
    assert says(2.0) == []  # recovered: cleared
    assert says(5.0, mavlink_error="[Errno 101]") == []  # again within the cooldown
    assert says(8.0) == []
    assert says(15.0, mavlink_error="[Errno 101]") == ["condition/mavlink"]
    # and one the ground checks too, told by the health rule, recovered in the reports
    assert _degraded(eng.on_health("v", {**_OK, "camera_state": "lost"}, 20.0)) == [
        "condition/camera"]
    assert eng.on_health("v", _OK, 21.0) == []
    assert eng.on_health("v", {**_OK, "camera_state": "lost"}, 25.0) == []  # cooldown
    assert eng.on_health("v", _OK, 26.0) == []
    assert _degraded(eng.on_health("v", {**_OK, "camera_state": "lost"}, 31.0)) == [
        "condition/camera"]


def test_a_payload_alert_without_a_condition_is_keyed_by_its_id():
    # a payload or log from before Alert.condition: its alerts are told one by one, as before
    eng = RuleEngine(RulesConfig(cooldown_s=30.0))
    old = [{"alert_id": i, "kind": "payload_degraded", "text": "Payload degraded: x",
            "track_id": -1, "lat_deg": None, "lon_deg": None, "severity": 4} for i in (3, 4)]
    assert _degraded(eng.on_health("v", {**_OK, "discard_fraction": 0.8}, 0.0)) == [
        "condition/discard"]
    assert _degraded(eng.on_payload_alert("v", 0, old[0], 0.1)) == ["alert/3"]
    assert _degraded(eng.on_payload_alert("v", 1, {**old[1], "condition": None}, 0.2)) == [
        "alert/4"]
    # its recovered names no condition: the health rule's keys stay as the reports say
    eng.on_payload_alert("v", 2, {"alert_id": 5, "kind": "payload_recovered"}, 0.3)
    assert eng.on_health("v", {**_OK, "discard_fraction": 0.8}, 0.4) == []


def test_an_alert_fetched_late_does_not_undo_a_newer_one_of_its_condition():
    eng = RuleEngine(RulesConfig(cooldown_s=30.0))

    def alert(aid: int, kind: str) -> dict:
        return {"alert_id": aid, "kind": kind, "condition": "clock", "text": f"{kind} {aid}"}

    # GIVEN clock degraded (alert 1) missed on the link, its recovery (2) heard live
    assert eng.on_payload_alert("v", 1, alert(2, "payload_recovered"), 0.0) == []
    # WHEN the history delivers alert 1 late: told (it was missed), not holding the key
    (late,) = eng.on_payload_alert("v", 0, alert(1, "payload_degraded"), 1.0, late=True)
    assert late.subject == "alert/1" and late.detail["late"]
    # THEN the clock going wrong again is told at once
    assert _degraded(eng.on_payload_alert("v", 2, alert(3, "payload_degraded"), 2.0)) == [
        "condition/clock"]
    # AND a recovery older than it, fetched late, does not clear it
    eng.on_payload_alert("v", 1, alert(2, "payload_recovered"), 3.0, late=True)
    assert ("payload_degraded", "v", "condition/clock") in eng.dedup.active


def test_a_restart_forgets_the_payloads_conditions_but_not_the_health_rules():
    eng = RuleEngine(RulesConfig(cooldown_s=30.0))
    eng.note_run("v", "a")
    mav = {"kind": "payload_degraded", "condition": "mavlink", "text": "MAVLink sends fail"}
    disc = {"kind": "payload_degraded", "condition": "discard", "text": "discards 80%"}
    assert _degraded(eng.on_health("v", {**_OK, "discard_fraction": 0.8}, 0.0)) == [
        "condition/discard"]
    assert _degraded(eng.on_payload_alert("v", 0, {**mav, "alert_id": 1}, 0.1)) == [
        "condition/mavlink"]
    # WHEN the payload restarts (its MAVLink fine at first: no recovery of the old run comes)
    eng.note_run("v", "b", 5.0)
    # THEN its new run's MAVLink failure is told; the discard the reports still show is not
    assert _degraded(eng.on_payload_alert("v", 0, {**mav, "alert_id": 1}, 6.0)) == [
        "condition/mavlink"]
    assert eng.on_payload_alert("v", 1, {**disc, "alert_id": 2}, 6.1) == []
    assert eng.on_health("v", {**_OK, "discard_fraction": 0.8}, 7.0) == []


def test_stopped_health_reports_are_a_condition_of_their_own():
    eng = RuleEngine(RulesConfig(cooldown_s=0.0, health_timeout_s=2.0))
    eng.on_presence("v", True, 0.0)
    assert eng.on_health("v", _OK, 0.0) == []
    assert _degraded(eng.tick(3.0)) == ["condition/health_stale"]
    # a report comes again, with the recorder failed: told (before: the stale alert's key
    # was the same "health" key, still active, and hid it); the stale key is cleared
    fired = eng.on_health("v", {**_OK, "recorder_state": "failed"}, 3.5)
    assert _degraded(fired) == ["condition/recorder"]
    assert _degraded(eng.tick(6.0)) == ["condition/health_stale"]
    # an unknown discard (a NaN on the payload, null on the wire) is no recovery either
    assert _degraded(eng.on_health("v", {**_OK, "discard_fraction": 0.9}, 7.0)) == [
        "condition/discard"]
    eng.on_health("v", {**_OK, "discard_fraction": None}, 8.0)
    assert ("payload_degraded", "v", "condition/discard") in eng.dedup.active


def test_a_payload_lost_again_within_the_cooldown_is_told_once_the_cooldown_ends():
    eng = RuleEngine(RulesConfig(cooldown_s=30.0, payload_degraded=False))  # no health here
    eng.on_presence("v", True, 0.0)
    assert [f.rule for f in eng.on_presence("v", False, 1.0)] == ["payload_lost"]
    assert eng.on_presence("v", True, 10.0) == []  # a radio link flapping at range
    # WHEN it is lost again within the cooldown, and stays lost (the drone went down)
    assert eng.on_presence("v", False, 20.0) == []  # the flap is held back
    assert eng.tick(25.0) == []
    # THEN the operator is told when the cooldown ends (before: never, the loss was offered
    # only at the token's DELETE, and the view's LOST was the only sign)
    (lost,) = eng.tick(31.5)
    assert lost.rule == "payload_lost" and lost.subject == "presence"
    assert eng.tick(35.0) == []  # once
    # AND a loss that ends before its turn comes is not told late
    assert eng.on_presence("v", True, 40.0) == []
    assert eng.on_presence("v", False, 42.0) == []
    assert eng.on_presence("v", True, 45.0) == []
    assert eng.tick(70.0) == [] and eng.tick(100.0) == []


def test_a_payload_condition_degraded_again_within_the_cooldown_is_told_once_it_ends():
    eng = RuleEngine(RulesConfig(cooldown_s=30.0))

    def alert(aid: int, kind: str) -> dict:
        return {"alert_id": aid, "kind": kind, "condition": "mavlink", "text": f"{kind} {aid}"}

    # GIVEN MAVLink sends failing (a condition only the payload checks), then recovered
    assert _degraded(eng.on_payload_alert("v", 0, alert(1, "payload_degraded"), 0.0)) == [
        "condition/mavlink"]
    assert eng.on_payload_alert("v", 1, alert(2, "payload_recovered"), 5.0) == []
    # WHEN they fail again within the cooldown: the payload says so once, and not again
    assert eng.on_payload_alert("v", 2, alert(3, "payload_degraded"), 10.0) == []
    # THEN it is told when the cooldown ends, once (before: never, while the link stayed down)
    assert eng.tick(29.0) == []
    assert [f.text for f in eng.tick(30.5)] == ["v: payload_degraded 3"]
    assert eng.tick(31.0) == []
    # AND one recovered before its turn came is not told late
    assert eng.on_payload_alert("v", 3, alert(4, "payload_recovered"), 40.0) == []
    assert eng.on_payload_alert("v", 4, alert(5, "payload_degraded"), 45.0) == []
    assert eng.on_payload_alert("v", 5, alert(6, "payload_recovered"), 50.0) == []
    assert eng.tick(70.0) == []
