"""The ground app's live map feed: intruder trails per vehicle (`gcs_plugin/ground/trails.py`)
served as KML and GeoJSON, read back by fastkml (against the OGC KML schema) and the geojson
package; end to end from a real zenoh publisher over loopback."""

from __future__ import annotations

import dataclasses
import json
import math
import urllib.request
from pathlib import Path
from typing import Any

import geojson
import pytest
from fastkml import kml

from gcs_plugin.ground.trails import Trails
from payload.publish.messages import Health
from payload.track import GeoFix, TrackStatus
from tests.gcs._ground import publisher_and_ground
from tests.publish.mavlink_helpers import track, wait_for


def _t(tid: int, t_us: int, status: str = "confirmed", lat: float = 47.0, lon: float = 8.0
       ) -> dict[str, Any]:
    """A track as the ground receives it (``Track.to_json``)."""
    fix = GeoFix(lat, lon, 0.0, 2.0, velocity_east_mps=1.0)
    return dataclasses.replace(track(tid, 10.0, 20.0, status=TrackStatus(status), geo=fix),
                               t_us=t_us).to_json()


def test_a_trail_keeps_a_point_per_step_and_a_moving_head() -> None:
    tr = Trails(step_s=0.5)
    for k in range(31):  # 3 s of track lists at 10 Hz
        tr.update([_t(1, k * 100_000, lon=8.0 + k * 1e-5)], now_s=k * 0.1)
    pts = tr.flight("v", now_s=3.0).tracks[1].points
    assert [p.t_us for p in pts] == [0, 500_000, 1_000_000, 1_500_000, 2_000_000, 2_500_000,
                                     3_000_000]
    assert pts[-1].lon_deg == 8.0 + 30 * 1e-5  # the head is the latest fix


def test_tentative_tracks_and_fixes_without_a_position_stay_off_the_map() -> None:
    tr = Trails()
    tr.update([_t(1, 0, status="tentative"), _t(2, 0, lat=math.nan), _t(3, 0, lat=123.0),
               {**_t(4, 0), "geo": None}], now_s=0.0)
    assert tr.flight("v", now_s=0.0).tracks == {}


def test_a_track_that_ends_stays_marked_ended_then_goes() -> None:
    tr = Trails(keep_lost_s=60.0, stale_s=5.0)
    tr.update([_t(1, 0), _t(2, 0)], now_s=0.0)
    tr.update([_t(1, 100_000, status="deleted"), _t(2, 100_000)], now_s=0.1)
    fp = tr.flight("v", now_s=0.2)
    assert fp.tracks[1].ended and not fp.tracks[2].ended
    assert tr.flight("v", now_s=6.0).tracks[2].ended  # no report for 5 s: the link is gone
    assert tr.flight("v", now_s=61.0).tracks == {}  # forgotten after keep_lost_s


def test_a_restarted_payloads_track_is_not_joined_onto_the_old_runs_trail() -> None:
    tr = Trails(step_s=0.5)
    # GIVEN intruder #1 of a first run, 30 s of stream time in, at 8.000 E
    for k in range(100):
        tr.update([_t(1, 30_000_000 + k * 100_000, lon=8.0 + k * 1e-6)], now_s=k * 0.1)
    # WHEN the payload restarts (stream time from 0, ids from 1) before the app has noticed,
    # and its own intruder #1 is 1 km east
    for k in range(20):
        tr.update([_t(1, k * 100_000, lon=8.013 + k * 1e-6)], now_s=20.0 + k * 0.1)
    # THEN the trail is the new intruder's alone (before: one line from the old #1 to the
    # new, its head stuck replacing itself), and the jump back in time is counted
    pts = tr.flight("v", now_s=22.0).tracks[1].points
    assert all(p.lon_deg > 8.01 for p in pts) and len(pts) == 5
    assert [p.t_us for p in pts] == sorted(p.t_us for p in pts) and tr.time_back == 1
    # AND when the app notices the restart, the old run's trails go at once
    tr.update([_t(2, 0)], now_s=23.0)
    tr.payload_restarted()
    assert tr.flight("v", now_s=23.0).tracks == {}


def _get(url: str) -> tuple[str, bytes]:
    with urllib.request.urlopen(url, timeout=5) as r:
        return r.headers.get("Content-Type", ""), r.read()


def test_live_feed_shows_a_published_intruder_in_kml_and_geojson(tmp_path: Path) -> None:
    with publisher_and_ground(tmp_path) as (pub, app, web):
        # GIVEN a payload publishing a geolocated intruder that walks east, and a tentative one
        for k in range(12):
            fix = GeoFix(47.1, 8.2 + k * 1e-5, 0.0, 2.5, velocity_east_mps=1.2)
            t_us = 1_000_000 + k * 250_000
            pub.publish_tracks(t_us, [
                dataclasses.replace(track(7, 100.0 + k, 80.0, geo=fix), t_us=t_us),
                track(9, 200.0, 50.0, status=TrackStatus.TENTATIVE, geo=fix)])
            assert wait_for(lambda k=k: app.state.snapshot()["vehicles"].get("uas1", {})
                            .get("tracks_t_us") == 1_000_000 + k * 250_000, 10)
        # AND its health reports say where the drone is
        for k in range(3):
            pub.publish_health(Health(t_us=4_000_000 + k * 1_000_000, vehicle_position={
                "t_us": 4e6 + k * 1e6, "lat_deg": 47.099, "lon_deg": 8.2 + k * 1e-4,
                "alt_m": 30.0, "yaw_deg": 90.0}))
            assert wait_for(lambda k=k: (app.state.snapshot()["vehicles"]["uas1"]["health"]
                                         or {}).get("vehicle_position", {}).get("lon_deg")
                            == 8.2 + k * 1e-4, 10)
        # WHEN a GIS fetches the feeds
        ctype, body = _get(web.url + "live.kml")
        _, gj = _get(web.url + "live.geojson")
        _, link = _get(web.url + "live-link.kml")
    # THEN the KML is valid KML 2.2 with the intruder under its vehicle, on its last fix
    assert ctype == "application/vnd.google-earth.kml+xml"
    (kml_path := tmp_path / "live.kml").write_bytes(body)
    doc = kml.KML.parse(kml_path, strict=True, validate=True).features[0]
    (vehicle,) = doc.features
    assert vehicle.name == "uas1"
    folders = {f.name: f for f in vehicle.features}
    marks = {p.name: p for p in folders["Intruder tracks"].features}
    assert set(marks) == {"T7"}
    (drone,) = folders["Vehicle"].features  # the drone's path from its health reports
    assert [c[:2] for c in drone.geometry.coords][-1] == pytest.approx((8.2 + 2e-4, 47.099))
    geoms = {g.geom_type: g for g in marks["T7"].geometry.geoms}
    assert geoms["Point"].coords[0][:2] == pytest.approx((8.2 + 11e-5, 47.1))
    assert len(geoms["LineString"].coords) >= 3  # a trail, one point per 0.5 s and the head
    # AND the GeoJSON holds the same, naming the vehicle
    fc = geojson.loads(gj.decode())
    assert fc.is_valid
    by_kind = {f["properties"]["kind"]: f for f in fc["features"]}
    assert set(by_kind) == {"track", "vehicle"}
    feat = by_kind["track"]
    assert feat["properties"]["vehicle"] == "uas1" and feat["properties"]["track_id"] == 7
    assert feat["geometry"]["coordinates"][-1] == pytest.approx([8.2 + 11e-5, 47.1])
    # AND the network link points Google Earth at this server's feed, refreshed
    (link_path := tmp_path / "link.kml").write_bytes(link)
    kml.KML.parse(link_path, strict=True, validate=True)
    text = link.decode()
    assert f"<href>{web.url}live.kml</href>" in text and "<refreshMode>onInterval" in text
    assert json.loads(gj)["type"] == "FeatureCollection"


def test_health_carries_the_vehicles_latest_position() -> None:
    from payload.config.schema import PayloadConfig
    from payload.events import EventBatch, Sensor, empty_events
    from payload.records import RecordingInfo, TelemetrySample
    from payload.sinks import Sinks

    cfg = PayloadConfig()
    cfg = dataclasses.replace(cfg, zenoh=dataclasses.replace(cfg.zenoh, enabled=False),
                              mavlink=dataclasses.replace(cfg.mavlink, enabled=False),
                              frames=dataclasses.replace(cfg.frames, enabled=False))
    sensor = Sensor(346, 260, "sim")
    sinks = Sinks(cfg, sensor, RecordingInfo("sim", "sim", 346, 260), None, "{}")
    assert sinks.on_health(0, 0.0, 0.0, []).vehicle_position is None  # no telemetry yet
    tel = [TelemetrySample(t, 47.0, 8.0 + t * 1e-9, 30.0, (0, 0, 30), (0, 0, 0), 0.0, 0.0,
                           math.pi / 2) for t in (10_000, 20_000)]
    sinks.on_package(EventBatch(empty_events(), sensor, 0, 30_000), [], [], tel)
    pos = sinks.on_health(30_000, 0.0, 0.0, []).vehicle_position
    assert pos == {"t_us": 20_000.0, "lat_deg": 47.0, "lon_deg": 8.0 + 2e-5, "alt_m": 30.0,
                   "yaw_deg": pytest.approx(90.0)}
    back = Health.from_json(30_000, Health(30_000, vehicle_position=pos).to_json())
    assert back.vehicle_position == pos
