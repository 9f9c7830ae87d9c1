"""A ground velocity that cannot be measured is NaN (unknown), never (0, 0) (standing still),
and every consumer of the fix says "unknown": the JSON (null), CAMERA_TRACKING_GEO_STATUS
(NaN, common.xml's "NAN if unknown"), ADSB_VEHICLE (the VALID_HEADING / VALID_VELOCITY
flags cleared), the export's CSV (an empty cell)."""

from __future__ import annotations

import json
import math

from payload.config.schema import GeolocationConfig
from payload.export._collect import track_point
from payload.export.csv_table import _f
from payload.geolocation import Geolocator, TelemetryHistory
from payload.publish import messages as zm
from payload.publish.mavlink import messages as enc
from payload.publish.mavlink._mav import mavlink
from payload.records import CameraModel, TelemetrySample
from payload.track import GeoFix, Track, TrackStatus

_COV1 = tuple(tuple(1.0 if i == j else 0.0 for j in range(4)) for i in range(4))
_ORIGIN = (37.4, -6.0)
_CAM = CameraModel(346, 260, 300.0, 300.0, 173.0, 130.0)  # nadir mount


def _sample(t_us: int, pitch_rad: float = 0.0) -> TelemetrySample:
    """Hovering 30 m above the origin, level (or pitched by ``pitch_rad``)."""
    return TelemetrySample(t_us, *_ORIGIN, 30.0, (0.0, 0.0, 30.0), (0.0, 0.0, 0.0), 0.0,
                           pitch_rad, 0.0)


def _track(t_us: int, vx_px_s: float = 30.0) -> Track:
    return Track(1, t_us, (200.0, 100.0, vx_px_s, 0.0), _COV1,  # type: ignore[arg-type]
                 (195.0, 95.0, 205.0, 105.0), TrackStatus.CONFIRMED, 10, 0)


def _locate(samples: list[TelemetrySample], t_us: int) -> GeoFix:
    fix = Geolocator(GeolocationConfig(), _CAM, _ORIGIN).locate(_track(t_us),
                                                                TelemetryHistory(samples))
    assert fix is not None
    return fix


def test_a_moving_track_with_both_poses_has_its_ground_speed() -> None:
    # GIVEN level hover at 30 m, f = 300 px, a track moving 30 px/s (nadir: 0.1 m per px)
    fix = _locate([_sample(t) for t in range(0, 1_000_001, 20_000)], 500_000)
    # THEN 3 m/s over the ground (a flat-plane, near-nadir pixel: within 5 %)
    speed = math.hypot(fix.velocity_east_mps, fix.velocity_north_mps)
    assert math.isclose(speed, 3.0, rel_tol=0.05)


def test_no_pose_one_baseline_earlier_gives_an_unknown_velocity_not_zero() -> None:
    # GIVEN telemetry that starts at 1 s and a track at 0.95 s: its pose is 50 ms ahead of
    # the telemetry (usable), the one 200 ms earlier 250 ms ahead (beyond the 200 ms limit)
    fix = _locate([_sample(t) for t in range(1_000_000, 2_000_001, 20_000)], 950_000)
    assert math.isfinite(fix.lat_deg)
    assert math.isnan(fix.velocity_east_mps) and math.isnan(fix.velocity_north_mps)


def test_an_earlier_ray_that_misses_the_ground_gives_an_unknown_velocity() -> None:
    # GIVEN the vehicle nose up past vertical (camera on the sky) until 0.32 s, level from
    # 0.34 s: the track at 0.5 s is located, the ray 200 ms earlier meets no ground
    tel = [_sample(t, math.radians(95.0) if t <= 320_000 else 0.0)
           for t in range(0, 1_000_001, 20_000)]
    fix = _locate(tel, 500_000)
    assert math.isnan(fix.velocity_east_mps) and math.isnan(fix.velocity_north_mps)


def test_a_geofix_without_velocity_is_unknown_by_default() -> None:
    fix = GeoFix(37.4, -6.0, 0.0, 2.0)
    assert math.isnan(fix.velocity_east_mps) and math.isnan(fix.velocity_north_mps)


def _unknown_velocity_track() -> Track:
    return Track(4, 1_000, (1.0, 2.0, 3.0, 4.0), _COV1, (0.0, 0.0, 2.0, 4.0),  # type: ignore[arg-type]
                 TrackStatus.CONFIRMED, 4, 500, geo=GeoFix(37.4, -6.0, 0.0, math.nan))


def test_an_unknown_velocity_and_accuracy_go_out_as_null_and_read_back_as_unknown() -> None:
    tr = _unknown_velocity_track()
    j = tr.to_json()["geo"]
    assert (j["velocity_east_mps"], j["velocity_north_mps"], j["horizontal_accuracy_m"]) == (
        None, None, None)
    # the zenoh message is strict JSON, and no NaN had to be nulled (the gauge counts faults)
    data, nulled = zm.encode_counted(zm.envelope(zm.Kind.TRACKS, "v", 1_000,
                                                 zm.tracks_body([tr])))
    assert nulled == 0 and b"NaN" not in data
    # the ground map, the export and the evaluation read the track back (float(None) made
    # it unreadable: dropped from the map, its whole list skipped in the export)
    back = Track.from_json(json.loads(json.dumps(zm.decode(data).body["tracks"][0])))
    assert back.geo is not None
    assert math.isnan(back.geo.velocity_east_mps) and math.isnan(back.geo.velocity_north_mps)
    assert math.isnan(back.geo.horizontal_accuracy_m)
    p = track_point(back, 0)
    assert (_f(p.velocity_east_mps, 3), _f(p.velocity_north_mps, 3)) == ("", "")
    # a fix written before the velocity fields existed: unknown, not standing still
    old = {k: v for k, v in j.items() if not k.startswith("velocity")}
    assert math.isnan(GeoFix.from_json(old).velocity_east_mps)


def _wire(msg: object) -> object:
    mav = mavlink.MAVLink(None, 1, 100)
    return mav.decode(bytearray(msg.pack(mav)))  # type: ignore[attr-defined]


def test_mavlink_says_the_velocity_is_unknown() -> None:
    tr = _unknown_velocity_track()
    geo = _wire(enc.tracking_geo_status(tr, (0.0, 0.0, 30.0)))
    assert math.isnan(geo.vel_n) and math.isnan(geo.vel_e)  # type: ignore[attr-defined]
    assert math.isnan(geo.hdg)  # type: ignore[attr-defined]
    adsb = _wire(enc.adsb_vehicle(tr, 0xF00000, 0.0))
    flags = adsb.flags  # type: ignore[attr-defined]
    assert not flags & mavlink.ADSB_FLAGS_VALID_VELOCITY
    assert not flags & mavlink.ADSB_FLAGS_VALID_HEADING
    assert flags & mavlink.ADSB_FLAGS_VALID_COORDS
