"""Wire schema: envelopes round-trip, versions and schemas are checked, keys validated."""

from __future__ import annotations

import json

import pytest

from payload.alerts import Alert, AlertKind, Severity
from payload.detection import Detection
from payload.errors import PublishError
from payload.publish import messages as m
from payload.track import Track, TrackStatus

_COV = tuple(tuple(float(i == j) for j in range(4)) for i in range(4))


def test_track_list_round_trips_through_json():
    tr = Track(3, 1_000, (1.0, 2.0, 3.0, 4.0), _COV, (0.0, 0.0, 2.0, 4.0),  # type: ignore[arg-type]
               TrackStatus.CONFIRMED, 4, 500)
    env = m.envelope(m.Kind.TRACKS, "uas1", 1_000, m.tracks_body([tr]), seq=7, wall_time_ns=42)
    msg = m.decode(m.encode(env), m.Kind.TRACKS)
    assert (msg.kind, msg.version, msg.vehicle, msg.t_us, msg.wall_time_ns, msg.seq) == (
        m.Kind.TRACKS, 1, "uas1", 1_000, 42, 7)
    assert msg.body["count"] == 1
    assert Track.from_json(msg.body["tracks"][0]) == tr


def test_detections_alert_health_and_frame_bodies():
    det = Detection(5, (1.0, 1.0, 3.0, 3.0), (2.0, 2.0), 20, 2, 0.5, 9)
    a = Alert(1, 5, AlertKind.INTRUDER_LOST, Severity.WARNING, "lost", 9)
    h = m.Health(5, 2e6, 0.25, "failed", "lost", ({"stage": "apm"},), 3.0)
    for kind, body in ((m.Kind.DETECTIONS, m.detections_body([det])),
                       (m.Kind.ALERT, m.alert_body(a)), (m.Kind.HEALTH, h.to_json()),
                       (m.Kind.FRAME, m.frame_body(0, 33_333, 346, 260, 10, 5, 999, [1]))):
        msg = m.decode(m.encode(m.envelope(kind, "v", 5, body)), kind)
        assert msg.body == json.loads(json.dumps(body))
    msg = m.decode(m.encode(m.envelope(m.Kind.HEALTH, "v", 5, h.to_json())))
    assert m.Health.from_json(msg.t_us, msg.body) == h


def test_the_run_id_is_a_header_field_and_optional():
    env = m.envelope(m.Kind.HEALTH, "v", 0, {"x": 1}, run_id="0123abcd")
    msg = m.decode(m.encode(env))
    assert msg.run_id == "0123abcd" and msg.body == {"x": 1}
    # a payload from before run ids: the field is absent, and decodes as None
    assert "run_id" not in m.envelope(m.Kind.HEALTH, "v", 0, {})
    assert m.decode(m.encode(m.envelope(m.Kind.HEALTH, "v", 0, {}))).run_id is None


@pytest.mark.parametrize("mutate, why", [
    (lambda d: d.update(run_id=7), "run_id 7 is not a non-empty string"),
    (lambda d: d.update(run_id=""), "run_id '' is not"),
    (lambda d: d.update(version=2), "newer"),
    (lambda d: d.update(version=0), "positive"),
    (lambda d: d.update(schema="other.TrackList"), "not a uas_payload"),
    (lambda d: d.update(schema="uas_payload.Nope"), "unknown schema"),
    (lambda d: d.pop("wall_time_ns"), "lacks"),
])
def test_decode_names_what_is_wrong(mutate, why):
    env = m.envelope(m.Kind.TRACKS, "v", 0, m.tracks_body([]))
    mutate(env)
    with pytest.raises(m.SchemaError, match=why):
        m.decode(json.dumps(env).encode())


def test_decode_rejects_other_kind_and_non_json():
    env = m.envelope(m.Kind.HEALTH, "v", 0, {})
    with pytest.raises(m.SchemaError, match="expected 'uas_payload.TrackList'"):
        m.decode(m.encode(env), m.Kind.TRACKS)
    with pytest.raises(m.SchemaError, match="not UTF-8 JSON"):
        m.decode(b"\xff\xd8 jpeg")
    with pytest.raises(m.SchemaError, match="JSON list"):
        m.decode(b"[1]")


def test_encode_writes_nan_as_null_and_refuses_body_clashes():
    data, n = m.encode_counted(m.envelope(m.Kind.HEALTH, "v", 0, {"x": float("nan"),
                                                                 "y": [float("inf"), 1.0]}))
    assert n == 2 and m.decode(data).body == {"x": None, "y": [None, 1.0]}
    assert b"NaN" not in data and b"Infinity" not in data
    with pytest.raises(PublishError, match="not valid JSON"):
        m.encode(m.envelope(m.Kind.HEALTH, "v", 0, {"x": object()}))
    with pytest.raises(PublishError, match="redefines"):
        m.envelope(m.Kind.HEALTH, "v", 0, {"seq": 1})


def test_key_expressions():
    assert m.key_expr("uas", "uas1", m.Kind.FRAME) == "uas/uas1/payload/frames"
    assert m.key_expr("uas", "uas1", m.ALIVE_SUFFIX) == "uas/uas1/payload/alive"
    for bad in ("", "a/b", "x*"):
        with pytest.raises(PublishError, match="vehicle"):
            m.key_expr("uas", bad, m.Kind.TRACKS)
