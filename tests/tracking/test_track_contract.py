"""Track / GeoFix JSON contract: round trip, schema name and version checks, validation."""

from __future__ import annotations

import json

import pytest

from payload.track import TRACK_SCHEMA, TRACK_SCHEMA_VERSION, GeoFix, Track, TrackStatus


def _track(geo: GeoFix | None = None) -> Track:
    cov = tuple(tuple(float(i == j) * (i + 1) for j in range(4)) for i in range(4))
    return Track(track_id=7, t_us=123_456, state=(10.5, 20.25, -3.0, 4.0),
                 covariance=cov,  # type: ignore[arg-type]
                 box_px=(5.0, 15.0, 16.0, 25.5), status=TrackStatus.COASTING, hits=9,
                 age_us=500_000, misses=2, score=0.75, geo=geo)


@pytest.mark.parametrize("geo", [None, GeoFix(37.41, -6.0, 0.0, 1.5, 0.3, -0.2, 12.0, -4.0),
                                 GeoFix(37.41, -6.0, 0.0, 1.5)])
def test_round_trip_through_json_text(geo: GeoFix | None) -> None:
    tr = _track(geo)
    d = json.loads(json.dumps(tr.to_json()))
    assert d["schema"] == TRACK_SCHEMA and d["version"] == TRACK_SCHEMA_VERSION
    back = Track.from_json(d)
    if geo is not None and geo.east_m != geo.east_m:  # nan round trip: compare fields
        assert back.geo is not None and back.geo.east_m != back.geo.east_m
        assert back.geo.lat_deg == geo.lat_deg
        assert back.__class__ is Track and back.state == tr.state
    else:
        assert back == tr


def test_foreign_schema_and_newer_version_are_rejected() -> None:
    d = _track().to_json()
    with pytest.raises(ValueError, match="schema"):
        Track.from_json({**d, "schema": "uas_payload.Detection"})
    with pytest.raises(ValueError, match="newer"):
        Track.from_json({**d, "version": TRACK_SCHEMA_VERSION + 1})


def test_invalid_tracks_are_rejected() -> None:
    tr = _track()
    with pytest.raises(ValueError, match="box_px"):
        Track(**{**_fields(tr), "box_px": (5.0, 15.0, 4.0, 25.0)})
    with pytest.raises(ValueError, match="not finite"):
        Track(**{**_fields(tr), "state": (float("nan"), 0.0, 0.0, 0.0)})
    with pytest.raises(ValueError, match=">= 0"):
        Track(**{**_fields(tr), "hits": -1})


def test_reported_status() -> None:
    assert _track().is_reported
    assert not Track(**{**_fields(_track()), "status": TrackStatus.TENTATIVE}).is_reported


def _fields(tr: Track) -> dict:
    return {f: getattr(tr, f) for f in Track.__slots__}  # type: ignore[attr-defined]


@pytest.mark.parametrize("extent", [(5.0, 15.0, 4.0, 25.0), (float("nan"), 0.0, 1.0, 1.0),
                                    (0.0, 0.0, float("inf"), 1.0)])
def test_an_invalid_extent_is_rejected(extent: tuple[float, float, float, float]) -> None:
    with pytest.raises(ValueError, match="extent_px"):
        Track(**{**_fields(_track()), "extent_px": extent})


def test_an_extent_is_kept_in_memory_and_not_serialised() -> None:
    tr = Track(**{**_fields(_track()), "extent_px": (0.0, 10.0, 20.0, 30.0)})
    assert tr.region_px == (0.0, 10.0, 20.0, 30.0)
    back = Track.from_json(json.loads(json.dumps(tr.to_json())))
    assert back.extent_px is None and back.region_px == back.box_px
