"""The event camera's IMU: the sample type, decoding from AEDAT4 and jAER AEDAT 2.0 (real
recordings and constructed files with known values), slicing and packaging keep every
sample in its batch, and the MCAP log keeps them (``/imu``) through a replay."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from payload.config.schema import PackagingConfig, PackagingMode, SliceMode
from payload.events import EventBatch, Sensor, make_events
from payload.imu import (
    IMU_DTYPE,
    NO_IMU,
    STANDARD_GRAVITY_MPS2,
    concat_imu,
    imu_from_json,
    imu_to_json,
    in_interval,
    make_imu,
    same_samples,
    split_imu,
)
from payload.packaging.packager import Packager
from payload.sources import formats
from payload.sources.formats.jaer import imu_scale
from payload.sources.slicing import slice_batches
from tests.sources._helpers import all_imu, read_validated

SENSOR = Sensor(240, 180, "DAVIS240")


def _imu(n: int, t0: int = 0, dt: int = 1000, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return make_imu(t0 + dt * np.arange(n), rng.normal(0, 3, (n, 3)), rng.normal(0, 1, (n, 3)),
                    rng.normal(30, 1, n))


# ---- the sample type ----------------------------------------------------------------------

def test_imu_dtype_fields_and_units_layout() -> None:
    assert IMU_DTYPE.itemsize == 40 and IMU_DTYPE.names == (
        "t", "ax", "ay", "az", "gx", "gy", "gz", "temp_c")
    a = make_imu([5, 6], [[0, 0, 9.8], [1, 2, 3]], [[0.1, 0.2, 0.3], [0, 0, 0]])
    assert a["t"].tolist() == [5, 6] and a["az"][0] == pytest.approx(9.8)
    assert np.isnan(a["temp_c"]).all()  # unknown temperature
    with pytest.raises(ValueError, match="differ in length"):
        make_imu([1, 2], [[0, 0, 0]], [[0, 0, 0], [0, 0, 0]])
    assert not NO_IMU.flags.writeable and len(EventBatch(make_events([], [], [], []), SENSOR,
                                                          0, 1).imu) == 0


def test_split_and_interval_partition_the_samples() -> None:
    imu = _imu(10)  # t = 0, 1000, ..., 9000
    a, b = split_imu(imu, 4000)
    assert a["t"].tolist() == [0, 1000, 2000, 3000] and b["t"][0] == 4000
    assert in_interval(imu, 1000, 3001)["t"].tolist() == [1000, 2000, 3000]
    assert len(in_interval(imu, 20000, 30000)) == 0
    assert concat_imu([a, NO_IMU, b]).tobytes() == imu.tobytes()


def test_json_record_round_trips_and_gives_plot_fields() -> None:
    imu = _imu(7)
    imu["temp_c"][2] = np.nan
    d = json.loads(json.dumps(imu_to_json(imu), allow_nan=False))  # valid JSON: no NaN token
    assert d["temp_c"][2] is None
    back = imu_from_json(d)
    assert back["t"].tolist() == imu["t"].tolist()
    for f in ("ax", "ay", "az", "gx", "gy", "gz"):
        np.testing.assert_array_equal(back[f], imu[f])
    assert d["angular_velocity"]["z"] == pytest.approx(float(imu["gz"].astype(float).mean()))
    assert d["timestamp"] == {"sec": 0, "nsec": 0}


def test_json_record_keeps_unknown_values_as_nan() -> None:
    imu = _imu(3)
    imu["gx"][1] = np.nan  # a ROS Imu without an angular-rate estimate
    d = json.loads(json.dumps(imu_to_json(imu)).replace("NaN", "null"))  # as the log writes
    back = imu_from_json(d)
    assert np.isnan(back["gx"][1]) and same_samples(back, imu)


def test_batch_validate_names_imu_past_its_end() -> None:
    ev = make_events([10], [1], [1], [1])
    EventBatch(ev, SENSOR, 5, 20, imu=_imu(2, t0=0, dt=10)).validate()  # before: first batch
    with pytest.raises(ValueError, match="IMU"):
        EventBatch(ev, SENSOR, 5, 20, imu=_imu(3, t0=0, dt=10)).validate()  # t = 20


# ---- real recordings ----------------------------------------------------------------------

def test_davis346_aedat4_imu_is_decoded_in_si_units(real_data: Path) -> None:
    batches, src = read_validated(real_data / "davis346-lab-robot-flicker" / "davis.aedat4")
    imu = all_imu(batches)
    assert len(imu) == 130  # the recording's README: 130 IMU samples
    assert np.all(np.abs(np.diff(imu["t"]) - 1000) <= 1)  # DV's 1 kHz, on the events' µs clock
    ev_t = np.concatenate([b.events["t"] for b in batches])
    assert ev_t[0] - 2000 <= imu["t"][0] and imu["t"][-1] <= ev_t[-1]
    acc = np.stack([imu["ax"], imu["ay"], imu["az"]], 1)
    # a camera at rest on a bench: gravity only, ~1 g (in g it would read ~1)
    assert np.linalg.norm(acc, axis=1) == pytest.approx(STANDARD_GRAVITY_MPS2, rel=0.03)
    assert np.degrees(np.abs(imu["gx"])).max() < 10  # rad/s, not °/s: DV's 6.45 °/s offset
    assert 20 < float(imu["temp_c"].mean()) < 40
    assert src.info.extra["imu_samples"] == 130


def test_davis240_aedat2_imu_matches_the_rotation_in_its_readme(real_data: Path) -> None:
    batches, src = read_validated(real_data / "davis240c-imu-rotdisk" / "IMU_rotDisk.aedat")
    imu = all_imu(batches)
    assert len(imu) == 7384 and src.info.extra["imu_words_unpaired"] == 0
    snap = src.snapshot()  # what the log's /stats records for the source
    assert snap is not None and snap["gauges"]["imu_samples"] == 7384 and not snap["dropped"]
    assert np.all(np.diff(imu["t"]) > 0)
    # the README: the camera rolls about its optical axis at ~30 °/s (1000 °/s full scale
    # in the header; with the 500 °/s scale it would read ~15)
    assert float(np.degrees(imu["gz"]).mean()) == pytest.approx(29.5, abs=1.5)
    acc = np.stack([imu["ax"], imu["ay"], imu["az"]], 1)
    assert float(np.linalg.norm(acc, axis=1).mean()) == pytest.approx(9.81, rel=0.03)  # 8 g
    assert 20 < float(imu["temp_c"].mean()) < 40
    batches2, _ = read_validated(real_data / "davis240c-imu-translboxes" / "IMU_translBoxes.aedat")
    imu2 = all_imu(batches2)
    assert len(imu2) == 4833 and abs(float(np.degrees(imu2["gz"]).mean())) < 3  # translation


def test_files_without_imu_give_none(real_data: Path) -> None:
    batches, src = read_validated(real_data / "edvs128-pen" / "DVS128-2017-03-21-short.aedat")
    assert len(all_imu(batches)) == 0 and "imu_samples" not in src.info.extra


# ---- constructed AEDAT 2.0 files: known values, broken groups, chunk boundaries -------------

def _davis_imu_words(t_us: int, raw: list[int]) -> list[tuple[int, int]]:
    """Seven AEDAT 2.0 DAVIS IMU words (ax ay az temp gx gy gz raw int16 values)."""
    out = []
    for k, v in enumerate(raw):
        a = (1 << 31) | (k << 28) | ((v & 0xFFFF) << 12) | 0xC00
        out.append((a, t_us))
    return out


def _dvs_word(x: int, y: int, p: int) -> int:
    return ((179 - y) << 22) | ((239 - x) << 12) | (p << 11)


def _write_aedat2(path: Path, records: list[tuple[int, int]], scale_prefs: bool) -> None:
    header = b"#!AER-DAT2.0\r\n# AEChip: eu.seebetter.ini.chips.davis.DAVIS240C\r\n"
    if scale_prefs:
        header += (b'#  <entry key="ImuGyroScale" value="GyroFullScaleDegPerSec250"/>\r\n'
                   b'#  <entry key="ImuAccelScale" value="ImuAccelScaleG2"/>\r\n')
    rec = np.array(records, dtype=[("a", ">u4"), ("t", ">i4")])
    path.write_bytes(header + rec.tobytes())


def test_constructed_aedat2_imu_values_scale_and_broken_groups(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    raw = [4096, -4096, 8192, 340, 328, -164, 0]  # 1 g, -1 g, 2 g at 8 g; 10, -5, 0 °/s at 1000
    recs: list[tuple[int, int]] = [(_dvs_word(1, 2, 1), 100)]
    recs += _davis_imu_words(200, raw)
    recs += [(_dvs_word(3, 4, 0), 300)]
    recs += _davis_imu_words(400, raw)[:4]  # a broken group: 4 words, then a new sample
    recs += _davis_imu_words(500, raw)
    recs += [(_dvs_word(5, 6, 1), 600)]
    path = tmp_path / "imu.aedat"
    _write_aedat2(path, recs, scale_prefs=False)
    for chunk in (1 << 20, 5):  # whole file, and groups cut by chunk boundaries
        monkeypatch.setattr(formats.jaer, "CHUNK_RECORDS", chunk)
        batches, src = read_validated(path)
        imu = all_imu(batches)
        assert imu["t"].tolist() == [200, 500], chunk
        assert src.info.extra["imu_words_unpaired"] == 4
        g0 = STANDARD_GRAVITY_MPS2
        np.testing.assert_allclose(imu["ax"], g0, rtol=1e-6)
        np.testing.assert_allclose(imu["ay"], -g0, rtol=1e-6)
        np.testing.assert_allclose(imu["az"], 2 * g0, rtol=1e-6)
        np.testing.assert_allclose(np.degrees(imu["gx"]), 10.0, rtol=1e-5)
        np.testing.assert_allclose(np.degrees(imu["gy"]), -5.0, rtol=1e-5)
        np.testing.assert_allclose(imu["temp_c"], 36.0, rtol=1e-6)  # 340 / 340 + 35
        assert sum(len(b) for b in batches) == 3
    _write_aedat2(path, recs, scale_prefs=True)  # the header's 2 g / 250 °/s settings
    imu = all_imu(read_validated(path)[0])
    np.testing.assert_allclose(imu["ax"], STANDARD_GRAVITY_MPS2 * 4096 / 16384, rtol=1e-6)
    np.testing.assert_allclose(np.degrees(imu["gx"]), 328 / 131.0, rtol=1e-5)


def test_constructed_aedat31_imu6_packets_are_decoded(tmp_path: Path) -> None:
    # GIVEN a libcaer AEDAT 3.1 file: a polarity packet, an IMU6 packet with two valid
    # samples and an invalid one (g, deg/s, degC as libcaer writes them), another polarity
    # packet, in the second overflow epoch
    header = b"#!AER-DAT3.1\r\n#Format: RAW\r\n#Source 1: DAVIS346B\r\n#!END-HEADER\r\n"

    def polarity(ts: list[int]) -> bytes:
        hdr = np.array([1 | (1 << 16), 8, 4, 1, len(ts), len(ts), len(ts)], "<i4")
        body = np.array([(1 | (1 << 1) | (5 << 2) | (7 << 17), t) for t in ts],
                        dtype=[("d", "<u4"), ("t", "<i4")])
        return hdr.tobytes() + body.tobytes()

    imu = np.zeros(3, dtype=[("info", "<u4"), ("ts", "<i4"), ("v", "<f4", 7)])
    imu["info"] = [1, 0, 1]
    imu["ts"] = [150, 160, 170]
    imu["v"][0] = [0.0, 0.0, -1.0, 90.0, 0.0, -45.0, 30.0]
    imu["v"][2] = [1.0, 0.5, 0.0, 0.0, 180.0, 0.0, 31.0]
    imu_packet = np.array([3 | (1 << 16), 36, 4, 1, 3, 3, 2], "<i4").tobytes() + imu.tobytes()
    path = tmp_path / "imu31.aedat"
    path.write_bytes(header + polarity([100, 120]) + imu_packet + polarity([200, 220]))
    batches, src = read_validated(path)
    got = all_imu(batches)
    # THEN the two valid samples, on the events' clock (overflow 1 -> + 2**31), in SI units
    assert got["t"].tolist() == [(1 << 31) + 150, (1 << 31) + 170]
    g0 = STANDARD_GRAVITY_MPS2
    np.testing.assert_allclose(got["az"], [-g0, 0.0], atol=1e-5)
    np.testing.assert_allclose(got["ax"], [0.0, g0], atol=1e-5)
    np.testing.assert_allclose(np.degrees(got["gx"]), [90.0, 0.0], atol=1e-4)
    np.testing.assert_allclose(np.degrees(got["gy"]), [0.0, 180.0], atol=1e-4)
    np.testing.assert_allclose(got["temp_c"], [30.0, 31.0])
    assert src.info.extra["imu_packets"] == 1 and sum(len(b) for b in batches) == 4
    assert "imu_to_camera" not in src.info.extra  # libcaer's axes are not measured


def test_imu_scale_from_header_and_defaults() -> None:
    a, g = imu_scale("")
    assert a == pytest.approx(STANDARD_GRAVITY_MPS2 / 4096) and g == pytest.approx(
        np.pi / 180 / 32.8)
    a, g = imu_scale('key="ImuAccelScale" value="ImuAccelScaleG16" '
                     'key="ImuGyroScale" value="GyroFullScaleDegPerSec2000"')
    assert a == pytest.approx(STANDARD_GRAVITY_MPS2 / 2048) and g == pytest.approx(
        np.pi / 180 / 16.4)


# ---- slicing and packaging keep every sample in the batch that holds its time -------------

def _stream(n_batches: int, span_us: int, imu_dt_us: int, seed: int) -> list[EventBatch]:
    rng = np.random.default_rng(seed)
    out = []
    imu = _imu(n_batches * span_us // imu_dt_us, dt=imu_dt_us, seed=seed)
    for k in range(n_batches):
        a, b = k * span_us, (k + 1) * span_us
        n = int(rng.integers(0, 50))
        ev = make_events(np.sort(rng.integers(a, b, n)), rng.integers(0, 240, n),
                         rng.integers(0, 180, n), rng.integers(0, 2, n))
        out.append(EventBatch(ev, SENSOR, a, b, imu=in_interval(imu, a, b)))
    return out


@settings(max_examples=40, deadline=None)
@given(span=st.integers(300, 5000), out_span=st.integers(100, 7000), dt=st.integers(50, 3000),
       count=st.integers(1, 80), mode=st.sampled_from(list(SliceMode)), seed=st.integers(0, 99))
def test_slicing_keeps_every_imu_sample_in_its_batch(span: int, out_span: int, dt: int,
                                                     count: int, mode: SliceMode,
                                                     seed: int) -> None:
    src = _stream(12, span, dt, seed)
    out = list(slice_batches(src, mode, span_us=out_span, count=count))
    for b in out:
        b.validate()
    assert same_samples(all_imu(out), all_imu(src))


def test_packages_carry_the_imu_of_their_slices() -> None:
    src = _stream(40, 1000, 250, seed=3)
    cfg = PackagingConfig(mode=PackagingMode.FIXED, fixed_span_us=4000)
    pk = Packager(cfg, SENSOR)
    pkgs = [p for b in src for p in pk.process(b)] + pk.flush()
    for p in pkgs:
        p.validate()
    assert same_samples(all_imu(pkgs), all_imu(src))


# ---- the log keeps them --------------------------------------------------------------------

def test_replayed_recording_logs_its_imu_and_reads_back(real_data: Path, tmp_path: Path
                                                        ) -> None:
    from payload.cli import main
    from payload.recording.reader import LogReader

    rec = real_data / "davis240c-imu-rotdisk" / "IMU_rotDisk.aedat"
    src_imu = all_imu(read_validated(rec)[0])
    log = tmp_path / "r.mcap"
    assert main(["run", "--config", "configs/replay.toml", "--set", f"source.path={rec}",
                 "--set", "zenoh.enabled=false", "--set", "mavlink.enabled=false",
                 "--set", "source.pacing=fast", "--out", str(log)]) == 0
    back = concat_imu([b.imu for b in LogReader(log).iter_batches()])
    assert same_samples(back, src_imu)
    # and replaying the log as a source gives them again, each inside its batch
    again = all_imu(read_validated(log)[0])
    assert same_samples(again, src_imu)


def test_convert_says_what_an_event_format_cannot_keep(real_data: Path, tmp_path: Path,
                                                       capsys: pytest.CaptureFixture[str]
                                                       ) -> None:
    from payload.cli import main

    rec = real_data / "davis240c-imu-rotdisk" / "IMU_rotDisk.aedat"
    assert main(["convert", str(rec), str(tmp_path / "r.aedat4")]) == 0
    assert "7,384 IMU samples are not written" in capsys.readouterr().err
    assert main(["convert", str(rec), str(tmp_path / "r.mcap")]) == 0
    assert "IMU" not in capsys.readouterr().err
    assert len(all_imu(read_validated(tmp_path / "r.mcap")[0])) == 7384


def test_jaer_davis_imu_axes_as_stated_sharpen_the_derotated_events(real_data: Path) -> None:
    """The axes the jAER reader states (``imu_to_camera``) are the ones contrast
    maximisation finds (``payload.imu_axes``): the rolling camera's events, turned back
    with them, pile up sharper than raw; with the axes taken as aligned they smear."""
    from payload.events import concat_events
    from payload.imu_axes import derotated_variance, estimate_axes, rotation_mappings

    batches, src = read_validated(real_data / "davis240c-imu-rotdisk" / "IMU_rotDisk.aedat")
    assert src.info.extra["imu_to_camera"] == "x,-y,-z"
    ev, imu = concat_events([b.events for b in batches]), all_imu(batches)
    assert len(rotation_mappings()) == 24 and "x,y,z" in rotation_mappings()
    est = estimate_axes(ev, imu, src.sensor, focal_px=192.0)
    assert est.best == "x,-y,-z" and est.ranked[0][1] > 3 * est.raw
    assert est.settled_axes()[2] == "-z"  # a roll about the optical axis settles z only
    sel = ev[(ev["t"] >= est.window_us[0]) & (ev["t"] < est.window_us[1])]
    assert derotated_variance(sel, imu, src.sensor, 192.0, "x,y,z") < est.raw


def test_axes_estimate_leaves_out_samples_without_a_rate(real_data: Path) -> None:
    """A NaN angular rate (a ROS Imu's "no estimate") is left out, as the gate does: one
    used to poison every window's mean after it (the ranking then ran on the first window
    holding it, at a NaN rate), and an IMU without rates gave a ranking of equal zeros."""
    from payload.events import concat_events
    from payload.imu_axes import estimate_axes

    batches, src = read_validated(real_data / "davis240c-imu-rotdisk" / "IMU_rotDisk.aedat")
    ev, imu = concat_events([b.events for b in batches]), all_imu(batches)
    clean = estimate_axes(ev, imu, src.sensor, focal_px=192.0)
    holed = imu.copy()
    holed["gx"][100] = np.nan
    est = estimate_axes(ev, holed, src.sensor, focal_px=192.0)
    assert est.window_us == clean.window_us and np.isfinite(est.rate_dps)
    assert est.best == "x,-y,-z" and est.ranked[0][1] > 3 * est.raw
    for f in ("gx", "gy", "gz"):
        holed[f] = np.nan
    with pytest.raises(ValueError, match="need IMU samples"):
        estimate_axes(ev, holed, src.sensor, focal_px=192.0)


def test_imu_axes_script_reports_and_refuses_clearly(real_data: Path,
                                                     capsys: pytest.CaptureFixture[str]
                                                     ) -> None:
    import importlib.util

    spec = importlib.util.spec_from_file_location(
        "imu_axes_script", Path(__file__).resolve().parents[2] / "scripts" / "imu_axes.py")
    assert spec is not None and spec.loader is not None
    script = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(script)
    rot = real_data / "davis240c-imu-rotdisk" / "IMU_rotDisk.aedat"
    assert script.main([str(rot)]) == 3  # x and y not settled by a roll
    out = capsys.readouterr().out
    assert 'set: detection.imu_to_camera = "x,-y,-z"' in out and "camera z: IMU -z" in out
    short = real_data / "davis346-lab-robot-flicker" / "davis.aedat4"  # 0.13 s, at rest
    assert script.main([str(short)]) == 2
    assert "less than the 0.300 s window" in capsys.readouterr().err
    assert script.main([str(short), "--window-s", "0.05"]) == 2  # its 6.5 deg/s is bias
    assert "barely turns" in capsys.readouterr().err
    trans = real_data / "davis240c-imu-translboxes" / "IMU_translBoxes.aedat"  # translation
    assert script.main([str(trans)]) == 2
    assert "barely turns" in capsys.readouterr().err


def test_payload_info_reports_the_imu(real_data: Path, capsys: pytest.CaptureFixture[str]
                                      ) -> None:
    from payload.cli import main

    rec = real_data / "davis240c-imu-rotdisk" / "IMU_rotDisk.aedat"
    assert main(["info", str(rec), "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["imu_samples"] == 7384
    assert d["imu_rate_hz"] == pytest.approx(2332, rel=0.01)  # jAER's DAVIS240C IMU rate
    assert 40 < d["gyro_peak_dps"] < 60
    assert main(["info", str(rec)]) == 0
    assert "imu         7,384 samples (2332 Hz)" in capsys.readouterr().out
