"""Wire schema: envelopes round-trip, versions and schemas are checked, keys validated."""

from __future__ import annotations

import contextlib
import json
import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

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


def _raw(**fields: str) -> bytes:
    """A TrackList envelope as JSON text, with some header values replaced by raw JSON."""
    head = {"schema": '"uas_payload.TrackList"', "version": "1", "vehicle": '"v"', "t_us": "0",
            "wall_time_ns": "1", "seq": "0"} | fields
    return ("{" + ",".join(f'"{k}":{v}' for k, v in head.items())
            + ',"count":0,"tracks":[]}').encode()


@pytest.mark.parametrize("fields, why", [
    ({"t_us": "null"}, "t_us None is not an integer"),
    ({"seq": '"x"'}, "seq 'x' is not an integer"),
    ({"seq": '"5"'}, "seq '5' is not an integer"),
    ({"t_us": "1e400"}, "t_us inf is not an integer"),
    ({"wall_time_ns": "NaN"}, "wall_time_ns nan is not an integer"),
    ({"t_us": "1.5"}, "t_us 1.5 is not an integer"),  # int() truncated it to 1
    ({"seq": "[0]"}, r"seq \[0\] is not an integer"),
    ({"t_us": "1" * 4301}, "t_us: an integer of 4301 digits"),
    ({"version": "true"}, "version True is not a positive integer"),
    ({"version": "1.0"}, "version 1.0 is not a positive integer"),
    ({"vehicle": "5"}, "vehicle 5 is not a string"),
    ({"vehicle": "null"}, "vehicle None is not a string"),
])
def test_decode_names_the_malformed_header_field(fields: dict, why: str) -> None:
    with pytest.raises(m.SchemaError, match=why):
        m.decode(_raw(**fields))


def test_decode_names_an_overlong_integer_in_the_body_and_survives_deep_nesting() -> None:
    body = b'"tracks":[{"track_id":' + b"9" * 5000 + b"}]"
    with pytest.raises(m.SchemaError, match=r"tracks\[0\]\.track_id: an integer of 5000"):
        m.decode(_raw().replace(b'"tracks":[]', body))
    with pytest.raises(m.SchemaError, match="nested too deeply"):
        m.decode(b"[" * 100_000 + b"]" * 100_000)
    # the longest integer Python parses is still a valid value (decoded unchanged)
    assert m.decode(_raw(t_us="7" * 4300)).t_us == int("7" * 4300)


def test_health_reads_null_gauges_as_unknown_and_names_a_bad_field() -> None:
    # a NaN rate goes out as null (docs/zenoh_schema.md): it reads back as NaN, not a crash
    h = m.Health(5, math.nan, math.nan, vehicle_position={"t_us": 5.0, "yaw_deg": math.nan})
    msg = m.decode(m.encode(m.envelope(m.Kind.HEALTH, "v", 5, h.to_json())))
    assert msg.body["event_rate_hz"] is None and msg.body["discard_fraction"] is None
    back = m.Health.from_json(msg.t_us, msg.body)
    assert math.isnan(back.event_rate_hz) and math.isnan(back.discard_fraction)
    assert back.vehicle_position is not None and math.isnan(back.vehicle_position["yaw_deg"])
    good = m.Health(5).to_json()
    for key, bad, why in (("event_rate_hz", "fast", "event_rate_hz 'fast' is not a number"),
                          ("discard_fraction", True, "discard_fraction True is not a number"),
                          ("recorder_state", 3, "recorder_state 3 is not a string"),
                          ("stages", "apm", "stages 'apm' is not a list of objects"),
                          ("extra", [1], r"extra \[1\] is not an object"),
                          ("vehicle_position", {"lat_deg": "x"}, "vehicle_position.lat_deg")):
        with pytest.raises(m.SchemaError, match=why):
            m.Health.from_json(5, good | {key: bad})
    with pytest.raises(m.SchemaError, match="lacks 'camera_state'"):
        m.Health.from_json(5, {k: v for k, v in good.items() if k != "camera_state"})


_JSON = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=8),
    lambda kids: st.lists(kids, max_size=3) | st.dictionaries(st.text(max_size=5), kids,
                                                               max_size=3),
    max_leaves=12)
_HEADER = {"schema": st.sampled_from([f"{m.SCHEMA_PREFIX}{k.value}" for k in m.Kind]) | _JSON,
           "version": st.sampled_from([1, 2, 0, True]) | _JSON,
           "vehicle": st.text(max_size=5) | _JSON,
           "t_us": st.integers() | _JSON, "wall_time_ns": st.integers() | _JSON,
           "seq": st.integers() | _JSON, "run_id": st.text(max_size=5) | _JSON}


@settings(max_examples=400, deadline=None)
@given(st.fixed_dictionaries({}, optional=_HEADER) | st.dictionaries(st.text(max_size=6), _JSON),
       st.dictionaries(st.text(max_size=6), _JSON, max_size=3))
def test_decode_of_any_json_object_returns_a_message_or_raises_schema_error(
        header: dict, extra: dict) -> None:
    obj = extra | header
    for decode in (lambda: m.decode_obj(obj),
                   lambda: m.decode(json.dumps(obj)),
                   lambda: m.decode(json.dumps(obj).encode())):
        try:
            msg = decode()
        except m.SchemaError:
            continue
        assert isinstance(msg.vehicle, str) and msg.version == obj["version"]
        assert all(type(v) is int for v in (msg.version, msg.t_us, msg.wall_time_ns, msg.seq))
        if msg.kind is m.Kind.HEALTH:  # its body either reads or names what is wrong
            with contextlib.suppress(m.SchemaError):
                m.Health.from_json(msg.t_us, msg.body)
