"""Log records are valid JSON even when they hold NaN (MAVLink's "unknown"): strict readers
(Foxglove's JSON.parse) refuse the bare token Python writes (payload/_json.py)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st
from mcap.reader import make_reader

from payload import _json
from payload.config.schema import RecorderConfig
from payload.publish.mavlink.messages import tracking_image_status
from payload.recording.writer import McapRecorder
from payload.records import TargetKind, TargetTruth, TruthSample
from tests.recording._helpers import INFO, SENSOR


def _strict(data: bytes) -> object:
    def refuse(token: str) -> None:
        raise ValueError(f"not JSON: {token}")

    return json.loads(data, parse_constant=refuse)


def test_nan_and_infinity_become_null_and_are_counted() -> None:
    data, n = _json.dumps({"a": float("nan"), "b": [1.0, float("inf"), {"c": -math.inf}],
                           "d": (2, "x")})
    assert _strict(data) == {"a": None, "b": [1.0, None, {"c": None}], "d": [2, "x"]}
    assert n == 3
    assert _json.dumps({"a": 1.5}) == (b'{"a":1.5}', 0)
    with pytest.raises(TypeError):
        _json.dumps({"a": object()})


@given(st.recursive(st.floats() | st.integers() | st.text(max_size=3) | st.none(),
                    lambda kids: st.lists(kids, max_size=3)
                    | st.dictionaries(st.text(max_size=3), kids, max_size=3), max_leaves=12))
def test_any_record_gives_strict_json_equal_where_finite(obj: object) -> None:
    data, _n = _json.dumps(obj)
    back = _strict(data)
    if "NaN" not in json.dumps(obj) and "Infinity" not in json.dumps(obj):
        assert back == json.loads(json.dumps(obj))


def test_the_idle_tracking_status_logged_on_mavlink_out_is_valid_json(tmp_path: Path) -> None:
    # GIVEN the CAMERA_TRACKING_IMAGE_STATUS the camera streams when it tracks nothing
    # (point and rectangle NaN, as MAVLink says) logged as the MAVLink hook logs it
    msg = tracking_image_status(None, None)  # type: ignore[arg-type]
    d = msg.to_dict()
    assert math.isnan(d["point_x"])
    path = tmp_path / "m.mcap"
    with McapRecorder(path, RecorderConfig(), SENSOR, INFO) as rec:
        rec.write_json("/mavlink/out", "uas_payload.MavlinkMessage", 1000, d)
        rec.write_json_deferred("/mavlink/in", "uas_payload.MavlinkMessage", 2000,
                                {"altitude_terrain": float("nan"), "x": 1.0})
    assert rec.stats.gauges["json_nonfinite_nulled"] == 7 + 1
    # THEN a strict JSON reader decodes every record, the unknowns as null
    with open(path, "rb") as fh:
        recs = {ch.topic: _strict(m.data) for _s, ch, m in make_reader(fh).iter_messages()
                if ch.topic.startswith("/mavlink/")}
    assert recs["/mavlink/out"]["point_x"] is None  # type: ignore[index]
    assert recs["/mavlink/out"]["mavpackettype"] == "CAMERA_TRACKING_IMAGE_STATUS"  # type: ignore[index]
    assert recs["/mavlink/in"] == {"altitude_terrain": None, "x": 1.0}


def test_a_truth_sample_with_unknown_values_reads_back_as_nan_everywhere() -> None:
    # GIVEN a target without a box or a ground position (NaN), written as strict JSON
    nan = math.nan
    ts = TruthSample(5, (TargetTruth(3, TargetKind.PERSON, (nan, nan, nan, nan), (nan, nan, nan),
                                     (nan, nan), False),))
    back = TruthSample.from_json(_strict(_json.dumps(ts.to_json())[0]))  # type: ignore[arg-type]
    # THEN every unknown is NaN again, the box too (before: None, which arithmetic refuses)
    (tg,) = back.targets
    assert all(isinstance(v, float) and math.isnan(v)
               for v in (*tg.box_px, *tg.world_m, *tg.velocity_mps))
