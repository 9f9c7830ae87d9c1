"""`payload export`: a constructed log with known tracks, alerts and telemetry, read back by
independent readers (the `geojson` package, fastkml validating against the OGC KML 2.2
schema, the csv module); thinning as a property; bad input."""

from __future__ import annotations

import csv
import itertools
import json
import math
from pathlib import Path

import geojson
import pytest
from fastkml import kml
from hypothesis import given
from hypothesis import strategies as st

from payload.alerts import Alert, AlertKind, Severity
from payload.cli import main
from payload.config.schema import RecorderConfig
from payload.errors import CorruptFileError, PayloadError
from payload.events import EventBatch, Sensor, empty_events
from payload.export import ExportError, collect, export_log
from payload.export._collect import PathPoint, thin
from payload.recording.writer import McapRecorder
from payload.records import RecordingInfo, TelemetrySample
from payload.track import GeoFix, Track, TrackStatus

SENSOR = Sensor(346, 260, "sim")
COV = tuple(tuple(1.0 if i == j else 0.0 for j in range(4)) for i in range(4))
LAT0, LON0 = 47.0, 8.0


def _track(tid: int, t_us: int, status: TrackStatus, k: int | None) -> Track:
    """Track ``tid`` at ``t_us``; ``k`` places it on a known line (None: no ground fix)."""
    geo = None if k is None else GeoFix(LAT0 + k * 1e-6, LON0 + k * 2e-6, 400.0, 2.0 + k / 100,
                                        velocity_east_mps=3.0, velocity_north_mps=4.0)
    return Track(tid, t_us, (100.0 + k if k else 100.0, 50.0, 0.0, 0.0), COV,  # type: ignore[arg-type]
                 (90.0, 40.0, 110.0, 60.0), status, 10 + (k or 0), 0, 0, 0.9, geo)


def write_flight(path: Path, rotate_s: float = 0.0) -> None:
    """1.2 s: track 1 confirmed 0.1-1.0 s every 10 ms (k = 0..90) then deleted; track 2 only
    ever tentative; track 3 confirmed 0.5-0.6 s without a ground fix; track 4 one confirmed
    fix at 0.8 s; telemetry every 20 ms; one positioned alert and one without a position."""
    info = RecordingInfo("sim", "sim", 346, 260, has_truth=False)
    cfg = RecorderConfig(record_events=False, chunk_size_bytes=16384,  # several chunks to cut
                         rotate_s=rotate_s)
    with McapRecorder(path, cfg, SENSOR, info, block_when_full=True) as rec:
        for t_ms in range(0, 1200, 10):
            t = t_ms * 1000
            tel = ()
            if t_ms % 20 == 0:
                tel = (TelemetrySample(t, LAT0 - 1e-4, LON0 + t_ms * 1e-7, 430.0,
                                       (0.0, 0.0, 30.0), (0.0, 0.0, 0.0), 0.0, 0.0, 0.0),)
            rec.write_batch(EventBatch(empty_events(), SENSOR, t, t + 10_000, (), tel))
            tracks = []
            if 100 <= t_ms <= 1000:
                tracks.append(_track(1, t, TrackStatus.CONFIRMED, (t_ms - 100) // 10))
            elif t_ms == 1010:
                tracks.append(_track(1, t, TrackStatus.DELETED, 90))
            if 200 <= t_ms <= 260:
                tracks.append(_track(2, t, TrackStatus.TENTATIVE, 1))
            if 500 <= t_ms <= 600:
                tracks.append(_track(3, t, TrackStatus.CONFIRMED, None))
            if t_ms == 800:
                tracks.append(_track(4, t, TrackStatus.CONFIRMED, 7))
            rec.write_json("/tracks", "uas_payload.TrackList", t,
                           {"t_us": t, "tracks": [tr.to_json() for tr in tracks]})
            if t_ms == 100:
                rec.write_json("/alerts", "uas_payload.Alert", t, Alert(
                    1, t, AlertKind.INTRUDER_NEW, Severity.ALERT, "Intruder #1 confirmed", 1,
                    LAT0, LON0).to_json())
            if t_ms == 300:
                rec.write_json("/alerts", "uas_payload.Alert", t, Alert(
                    2, t, AlertKind.PAYLOAD_DEGRADED, Severity.WARNING, "degraded").to_json())


@pytest.fixture(scope="module")
def flight(tmp_path_factory: pytest.TempPathFactory) -> Path:
    p = tmp_path_factory.mktemp("export") / "flight.mcap"
    write_flight(p)
    return p


def test_geojson_holds_the_reported_tracks_in_lon_lat_order(flight: Path, tmp_path: Path) -> None:
    out = tmp_path / "f.geojson"
    r = export_log(flight, out)
    text = out.read_text()
    obj = geojson.loads(text)
    assert obj.is_valid, obj.errors()
    feats = {(f["properties"]["kind"], f["properties"]["name"]): f for f in obj["features"]}
    assert set(feats) == {("track", "T1"), ("track", "T4"),
                          ("alert", "Intruder #1 confirmed"), ("vehicle", "vehicle")}
    t1 = feats[("track", "T1")]
    assert t1["geometry"]["type"] == "LineString"
    coords = t1["geometry"]["coordinates"]
    # 0.1 .. 1.0 s thinned to one point per 0.2 s: k = 0, 20, 40, 60, 80 and the last, 90
    assert [c[0] for c in coords] == pytest.approx([LON0 + k * 2e-6 for k in (0, 20, 40, 60, 80, 90)])
    assert [c[1] for c in coords] == pytest.approx([LAT0 + k * 1e-6 for k in (0, 20, 40, 60, 80, 90)])
    p = t1["properties"]
    assert (p["first_seen_s"], p["last_seen_s"], p["points"], p["ended"]) == (0.1, 1.0, 6, True)
    assert p["median_accuracy_m"] == pytest.approx(2.5)  # 2 + k/100 over the 6 points kept
    assert p["max_accuracy_m"] == pytest.approx(2.9)
    assert p["mean_speed_mps"] == pytest.approx(5.0)
    assert p["first_seen_utc"].endswith("Z") and p["first_seen_utc"] <= p["last_seen_utc"]
    t4 = feats[("track", "T4")]
    assert t4["geometry"] == {"type": "Point", "coordinates": pytest.approx([LON0 + 14e-6, LAT0 + 7e-6])}
    alert = feats[("alert", "Intruder #1 confirmed")]
    assert alert["geometry"]["coordinates"] == [LON0, LAT0]
    assert alert["properties"]["severity"] == "ALERT" and alert["properties"]["track_id"] == 1
    veh = feats[("vehicle", "vehicle")]["geometry"]["coordinates"]
    assert veh[0] == pytest.approx([LON0, LAT0 - 1e-4]) and len(veh) == 7  # 0..1.18 s by 0.2 s
    assert (r.tracks, r.geolocated_tracks, r.image_only_tracks, r.tentative_tracks) == (2, 2, 1, 1)
    assert r.track_points == 7 and r.alerts == 1 and r.vehicle_points == 7
    assert any("no ground position" in w and ".csv" in w for w in r.warnings)


def test_min_interval_zero_keeps_every_logged_point(flight: Path, tmp_path: Path) -> None:
    out = tmp_path / "all.json"
    export_log(flight, out, min_interval_s=0)
    t1 = next(f for f in json.loads(out.read_text())["features"]
              if f["properties"]["name"] == "T1")
    assert len(t1["geometry"]["coordinates"]) == 91


def test_kml_validates_against_the_kml_schema_and_holds_the_same_paths(
        flight: Path, tmp_path: Path) -> None:
    out = tmp_path / "f.kml"
    export_log(flight, out)
    doc = kml.KML.parse(out, strict=True, validate=True).features[0]  # OGC KML 2.2 XSD
    folders = {f.name: f for f in doc.features}
    assert set(folders) == {"Intruder tracks", "Alerts", "Vehicle"}
    marks = {p.name: p for p in folders["Intruder tracks"].features}
    assert set(marks) == {"T1", "T4"}
    geoms = list(marks["T1"].geometry.geoms)
    line = next(g for g in geoms if g.geom_type == "LineString")
    last = next(g for g in geoms if g.geom_type == "Point")
    assert [v for c in line.coords for v in c[:2]] == pytest.approx(
        [v for k in (0, 20, 40, 60, 80, 90) for v in (LON0 + k * 2e-6, LAT0 + k * 1e-6)])
    assert last.coords[0][:2] == pytest.approx((LON0 + 180e-6, LAT0 + 90e-6))
    span = marks["T1"].times
    assert span.begin.dt <= span.end.dt
    data = {d.name: d.value for d in marks["T1"].extended_data.elements}
    assert data["track_id"] == "1" and data["ended"] == "true" and data["points"] == "6"
    assert marks["T4"].geometry.geom_type == "Point"
    assert [p.name for p in folders["Alerts"].features] == ["Intruder #1 confirmed"]


def test_csv_lists_every_reported_point_with_image_only_tracks(flight: Path, tmp_path: Path) -> None:
    out = tmp_path / "f.csv"
    r = export_log(flight, out, min_interval_s=0)
    with out.open(newline="") as f:
        rows = list(csv.DictReader(f))
    by_id: dict[str, list[dict[str, str]]] = {}
    for row in rows:
        by_id.setdefault(row["track_id"], []).append(row)
    assert {k: len(v) for k, v in by_id.items()} == {"1": 91, "3": 11, "4": 1}
    assert all(row["lat_deg"] == "" and row["x_px"] == "100.00" for row in by_id["3"])
    assert float(by_id["1"][90]["lat_deg"]) == pytest.approx(LAT0 + 90e-6)
    assert [float(row["t_s"]) for row in rows] == sorted(float(row["t_s"]) for row in rows)
    assert r.tracks == 3 and r.track_points == 103 and not r.warnings


def test_a_log_without_ground_positions_gives_an_empty_map_and_says_so(tmp_path: Path) -> None:
    log = tmp_path / "bench.mcap"  # a bench recording: no telemetry, no tracks
    info = RecordingInfo("file", "DAVIS346", 346, 260)
    with McapRecorder(log, RecorderConfig(record_events=False), SENSOR, info) as rec:
        rec.write_batch(EventBatch(empty_events(), SENSOR, 0, 10_000))
    r = export_log(log, tmp_path / "empty.geojson")
    assert json.loads((tmp_path / "empty.geojson").read_text()) == {
        "type": "FeatureCollection", "features": []}
    assert any("the map is empty" in w for w in r.warnings)


@given(st.lists(st.integers(0, 10_000), min_size=0, max_size=60), st.integers(0, 3_000))
def test_thinning_keeps_ends_and_spaces_the_rest(ts: list[int], step: int) -> None:
    pts = [PathPoint(t, 0) for t in sorted(ts)]
    out = thin(pts, step)
    assert [p.t_us for p in out] == sorted(p.t_us for p in out)
    if pts:
        assert out[0] is pts[0] and out[-1] is pts[-1]
    ids = [id(p) for p in pts]
    assert all(id(p) in ids for p in out)
    inner = out[:-1]
    if step > 0:
        assert all(b.t_us - a.t_us >= step for a, b in itertools.pairwise(inner))
    else:
        assert len(out) == len(pts)


def test_a_track_without_a_fix_at_its_ends_keeps_its_fixes_on_the_map(tmp_path: Path) -> None:
    # track 5 reported 0.30-0.40 s every 10 ms, geolocated only in between (no fix yet at
    # the start, none left at the end); thinned as one path only the two fix-less ends stayed
    log = tmp_path / "ends.mcap"
    info = RecordingInfo("sim", "sim", 346, 260, has_truth=False)
    with McapRecorder(log, RecorderConfig(record_events=False), SENSOR, info,
                      block_when_full=True) as rec:
        for t_ms in range(300, 410, 10):
            t = t_ms * 1000
            rec.write_batch(EventBatch(empty_events(), SENSOR, t, t + 10_000))
            k = None if t_ms in (300, 400) else t_ms // 10 - 30
            rec.write_json("/tracks", "uas_payload.TrackList", t, {
                "t_us": t, "tracks": [_track(5, t, TrackStatus.CONFIRMED, k).to_json()]})
    fp = collect(log, 0.2)
    assert [p.t_us for p in fp.tracks[5].fixes] == [310_000, 390_000]  # first and last fix
    r = export_log(log, tmp_path / "ends.geojson")
    assert (r.geolocated_tracks, r.image_only_tracks) == (1, 0)
    t5 = json.loads((tmp_path / "ends.geojson").read_text())["features"][0]
    coords = t5["geometry"]["coordinates"]
    assert [c[0] for c in coords] == pytest.approx([LON0 + k * 2e-6 for k in (1, 9)])
    assert [c[1] for c in coords] == pytest.approx([LAT0 + k * 1e-6 for k in (1, 9)])
    export_log(log, tmp_path / "ends.csv")
    with (tmp_path / "ends.csv").open(newline="") as f:
        rows = list(csv.DictReader(f))
    assert [(r["t_s"], bool(r["lat_deg"])) for r in rows] == [
        ("0.300000", False), ("0.310000", True), ("0.390000", True), ("0.400000", False)]


def test_a_log_cut_by_a_crash_exports_what_precedes_the_damage(flight: Path, tmp_path: Path) -> None:
    data = flight.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    out = tmp_path / "cut.geojson"
    r = export_log(cut, out, min_interval_s=0)
    assert r.damage is not None and any("damaged" in w for w in r.warnings)
    full = collect(flight, 0)
    part = collect(cut, 0)
    n = len(part.tracks[1].points)
    assert 0 < n < len(full.tracks[1].points)
    assert part.tracks[1].points == full.tracks[1].points[:n]


def test_a_rotated_log_exports_from_its_first_file_with_every_part(flight: Path,
                                                                   tmp_path: Path) -> None:
    rotated = tmp_path / "rot.mcap"
    write_flight(rotated, rotate_s=0.3)
    assert len(list(tmp_path.glob("rot*.mcap"))) >= 3
    def path(log: Path) -> list[tuple[int, float, float]]:  # utc differs between writes
        return [(p.t_us, p.lat_deg, p.lon_deg) for p in collect(log, 0).tracks[1].points]

    assert len(path(rotated)) == 91 and path(rotated) == path(flight)


def test_bad_input_is_a_one_line_error_and_leaves_no_file(flight: Path, tmp_path: Path,
                                                          capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["export", str(flight), str(tmp_path / "f.shp")]) == 2
    err = capsys.readouterr().err
    assert "unknown export format '.shp'" in err and ".kml" in err
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"\x89MCAP0\r\n" + b"\0" * 100)
    with pytest.raises(CorruptFileError):
        export_log(junk, tmp_path / "j.geojson")
    assert main(["export", str(junk), str(tmp_path / "j.geojson")]) == 2
    assert "junk.mcap" in capsys.readouterr().err
    assert not (tmp_path / "j.geojson").exists()
    assert not list(tmp_path.glob(".j*"))  # no temporary left behind
    for bad in ("-1", "nan", "inf"):
        assert main(["export", str(flight), str(tmp_path / "x.csv"), "--min-interval-s", bad]) == 2
        assert "--min-interval-s" in capsys.readouterr().err
    odd = tmp_path / "log.json"  # a log under a name the exporter writes
    odd.write_bytes(flight.read_bytes())
    with pytest.raises(ExportError, match="is the log itself"):
        export_log(odd, odd, force=True)
    assert odd.read_bytes() == flight.read_bytes()


def test_an_existing_output_is_kept_unless_forced(flight: Path, tmp_path: Path,
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "f.kml"
    out.write_text("keep me")
    assert main(["export", str(flight), str(out)]) == 2
    assert "give --force" in capsys.readouterr().err and out.read_text() == "keep me"
    assert main(["export", str(flight), str(out), "--force", "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["format"] == "kml" and rep["geolocated_tracks"] == 2
    assert out.read_text().startswith("<?xml")


def test_coordinates_are_finite_numbers(flight: Path, tmp_path: Path) -> None:
    out = tmp_path / "f.geojson"
    export_log(flight, out, min_interval_s=0)
    for f in json.loads(out.read_text())["features"]:
        g = f["geometry"]
        cs = [g["coordinates"]] if g["type"] == "Point" else g["coordinates"]
        assert all(len(c) == 2 and all(math.isfinite(v) for v in c) for c in cs)
        assert all(-180 <= c[0] <= 180 and -90 <= c[1] <= 90 for c in cs)


def test_a_simulated_flight_exports_tracks_on_the_true_intruders(tmp_path: Path) -> None:
    from payload.config import load_config
    from payload.geodesy import latlon_to_enu
    from payload.runner import run

    log = tmp_path / "sim.mcap"
    # fixed packages: closed-loop spans follow the machine's speed, and with them the tracks
    run(load_config(None, ["sim.duration_s=3", "sim.seed=1", "zenoh.enabled=false",
                           "recorder.record_events=false", "packaging.mode=fixed"]), log)
    out = tmp_path / "sim.kml"
    r = export_log(log, out, truth=True)
    kml.KML.parse(out, strict=True, validate=True)
    assert r.geolocated_tracks >= 1 and r.truth_targets >= 1 and r.vehicle_points >= 10
    fp = collect(log, 0, truth=True)
    lat0, lon0 = fp.info.origin_lat_deg, fp.info.origin_lon_deg
    assert lat0 is not None and lon0 is not None
    errors_m = []
    for tp in fp.geolocated_tracks:
        for p in tp.fixes:
            e, n = latlon_to_enu(p.lat_deg, p.lon_deg, lat0, lon0)[:2]
            best = math.inf
            for pts in fp.truth.values():
                q = min(pts, key=lambda q: abs(q.t_us - p.t_us))  # the sample at that time
                qe, qn = latlon_to_enu(q.lat_deg, q.lon_deg, lat0, lon0)[:2]
                best = min(best, math.hypot(e - qe, n - qn))
            errors_m.append(best)
    errors_m.sort()
    median, p95 = errors_m[len(errors_m) // 2], errors_m[int(0.95 * (len(errors_m) - 1))]
    # the reported fixes are on true intruders, as well as the tracks claim (~2.5 m, 95 %);
    # the geolocation bound is median <= 1 m, p95 <= 3 m
    assert median < 1.0 and p95 < 3.0, (median, p95, errors_m[-5:])


def test_a_log_named_as_the_exports_temporary_file_is_refused_and_kept(
        flight: Path, tmp_path: Path) -> None:
    # GIVEN a log that carries the hidden name the export to out.kml is written through
    log = tmp_path / ".out.exporting.kml"
    log.write_bytes(flight.read_bytes())
    # THEN the export refuses and keeps it (before: read, then overwritten and deleted)
    with pytest.raises(PayloadError, match="temporary file"):
        export_log(log, tmp_path / "out.kml")
    assert log.read_bytes() == flight.read_bytes()
