"""`payload convert` to every writable format, read back by the project's reader and by an
independent one (dv-processing, h5py, numpy, the mcap library), at the edges: no event, one,
chunk boundaries, times far from 0, equal times, the last pixel of a 1280x720 sensor. Then a
disk that fails midway (a real RLIMIT_FSIZE, as `ulimit -f` or a full card gives), times an
output cannot hold, and `payload info` on what the writers wrote."""

from __future__ import annotations

import json
import os
import resource
import signal
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from payload.cli import main
from payload.config.schema import RecorderConfig
from payload.events import EVENT_DTYPE, EventBatch, Sensor, concat_events
from payload.imu import make_imu
from payload.recording.writer import McapRecorder
from payload.records import RecordingInfo, TelemetrySample
from payload.sources.registry import open_file
from payload.sources.sidecar import read_sidecar, sidecar_path, write_sidecar

EXTS = ("aedat4", "h5", "npz", "mcap", "txt")


def _events(n: int, w: int, h: int, t0: int, equal_every: int = 1) -> np.ndarray:
    """``n`` events from ``t0``, ``equal_every`` of them per microsecond, the last at the
    sensor's far corner; x and y walk every column and row."""
    ev = np.zeros(n, EVENT_DTYPE)
    i = np.arange(n, dtype=np.int64)
    ev["t"] = t0 + i // equal_every
    ev["x"] = (i * 7) % w
    ev["y"] = (i * 13) % h
    ev["p"] = (i * 3 // 2) % 2
    if n:
        ev["x"][-1], ev["y"][-1] = w - 1, h - 1
    return ev


# name: (events, width, height)
CASES = {
    "none": (_events(0, 346, 260, 0), 346, 260),
    "one_at_t0_last_pixel": (_events(1, 346, 260, 0), 346, 260),
    "far_equal_times": (_events(5000, 346, 260, 2**40, equal_every=7), 346, 260),
    # past AEDAT4's 2^16 write blocks and 2^18 read chunks, HDF5's 2^18 / 2^20 chunks
    "chunks_1280x720": (_events((1 << 20) + 3, 1280, 720, 0, equal_every=3), 1280, 720),
}


def _input(tmp: Path, name: str) -> tuple[Path, np.ndarray, int, int]:
    ev, w, h = CASES[name]
    src = tmp / f"{name}.npz"
    np.savez(src, t=ev["t"], x=ev["x"], y=ev["y"], p=ev["p"], width=w, height=h)
    return src, ev, w, h


def _same(got: dict[str, np.ndarray], want: np.ndarray) -> None:
    assert len(got["t"]) == len(want)
    for f in "txyp":
        assert np.array_equal(np.asarray(got[f]).astype(np.int64), want[f].astype(np.int64)), f


def _independent(path: Path, ext: str) -> tuple[dict[str, np.ndarray], tuple[int, int]]:
    """The events and sensor size as a reader that is not this project's sees them."""
    if ext == "aedat4":
        dv = pytest.importorskip("dv_processing")
        rec = dv.io.MonoCameraRecording(str(path))
        parts = []
        while rec.isRunning():
            b = rec.getNextEventBatch()
            if b is None:
                break
            if len(b):
                parts.append(b.numpy())
        a = np.concatenate(parts) if parts else np.zeros(0, [("timestamp", "<i8"), ("x", "<i2"),
                                                           ("y", "<i2"), ("polarity", "u1")])
        return ({"t": a["timestamp"], "x": a["x"], "y": a["y"], "p": a["polarity"]},
                tuple(rec.getEventResolution()))
    if ext == "h5":
        import h5py
        with h5py.File(path) as f:
            return ({k: f["events"][k][:] for k in "txyp"},
                    (int(f.attrs["width"]), int(f.attrs["height"])))
    if ext == "npz":
        z = np.load(path)
        return {k: z[k] for k in "txyp"}, (int(z["width"]), int(z["height"]))
    if ext == "mcap":
        from mcap.reader import make_reader
        cols: dict[str, list[np.ndarray]] = {k: [] for k in "txyp"}
        with path.open("rb") as fh:
            meta = {m.name: m.metadata for m in make_reader(fh).iter_metadata()}
            rec = meta["uas_payload.recording"]  # docs/mcap_log.md, "Metadata records"
            size = (int(rec["width_px"]), int(rec["height_px"]))
            fh.seek(0)
            for _s, _c, m in make_reader(fh).iter_messages(topics=["/events"]):
                d = m.data  # docs/mcap_log.md, "/events binary layout"
                _, _, _, t_base, _, _, n, w, h = struct.unpack_from("<4sHHqqqIHH", d)
                assert (w, h) == size
                cols["t"].append(np.frombuffer(d, "<u4", n, 40).astype(np.int64) + t_base)
                cols["x"].append(np.frombuffer(d, "<i2", n, 40 + 4 * n))
                cols["y"].append(np.frombuffer(d, "<i2", n, 40 + 6 * n))
                cols["p"].append(np.unpackbits(np.frombuffer(d, np.uint8, (n + 7) // 8,
                                                             40 + 8 * n),
                                               count=n, bitorder="little"))
        return {k: np.concatenate(v) if v else np.zeros(0, np.int64)
                for k, v in cols.items()}, size
    assert ext == "txt"
    lines = [ln for ln in path.read_text().splitlines() if ln and not ln.startswith("#")]
    a = np.array([ln.split() for ln in lines], dtype=np.int64).reshape(-1, 4)
    head = path.read_text().splitlines()[1].split()  # "# width W height H"
    return {k: a[:, i] for i, k in enumerate("txyp")}, (int(head[2]), int(head[4]))


@pytest.mark.parametrize("name", list(CASES))
def test_every_writer_round_trips_exactly_through_ours_and_an_independent_reader(
        tmp_path: Path, name: str, capsys: pytest.CaptureFixture[str]) -> None:
    src, want, w, h = _input(tmp_path, name)
    for ext in EXTS:
        out = tmp_path / f"out.{ext}"
        assert main(["convert", str(src), str(out)]) == 0, (ext, capsys.readouterr().err)
        assert f"wrote {len(want):,} events" in capsys.readouterr().out
        # no truth, telemetry or camera in the input: no sidecar
        assert not sidecar_path(out).exists()
        s = open_file(out)
        try:
            got = concat_events([b.events for b in s])
            assert (s.sensor.width_px, s.sensor.height_px) == (w, h), ext
        finally:
            s.close()
        _same({f: got[f] for f in "txyp"}, want)
        ind, size = _independent(out, ext)
        assert size == (w, h), ext
        _same(ind, want)
        # and `payload info` states the figures of what was written
        assert main(["info", str(out), "--json"]) == 0
        d = json.loads(capsys.readouterr().out, parse_constant=_no_constant)
        on = int(np.count_nonzero(want["p"]))
        assert (d["width_px"], d["height_px"], d["events"], d["on_events"], d["off_events"]) \
            == (w, h, len(want), on, len(want) - on), ext
        first = int(want["t"][0]) if len(want) else None
        last = int(want["t"][-1]) if len(want) else None
        assert (d["t_first_us"], d["t_last_us"], d["damage"]) == (first, last, None), ext
        if len(want):
            assert (d["x_max"], d["y_max"]) == (w - 1, h - 1), ext
        out.unlink()


def _no_constant(c: str) -> None:
    raise AssertionError(f"not strict JSON: {c}")


def test_times_before_0_are_refused_by_aedat4_in_one_line_and_nothing_is_written(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    # GIVEN a text recording whose clock starts before 0 (the format allows it)
    src = tmp_path / "neg.txt"
    src.write_text("# width 346 height 260\n# t_us x y p\n-5 1 1 1\n3 2 2 0\n")
    out = tmp_path / "neg.aedat4"
    # THEN AEDAT4 (unsigned times) refuses it as an error, exit 2 (before: a ValueError
    # traceback), and formats that hold it keep it
    assert main(["convert", str(src), str(out)]) == 2
    assert "AEDAT4 keeps no time before 0" in capsys.readouterr().err
    assert not out.exists() and not list(tmp_path.glob(".*"))
    assert main(["convert", str(src), str(tmp_path / "neg.h5")]) == 0
    assert concat_events([b.events for b in open_file(tmp_path / "neg.h5")])["t"].tolist() \
        == [-5, 3]


def _payload_with_file_limit(limit: int, *args: str) -> subprocess.CompletedProcess[str]:
    """`python -m payload ARGS` whose files cannot grow past ``limit`` bytes (EFBIG, as
    `ulimit -f` gives; a full disk fails the same way, with ENOSPC)."""
    def limit_files() -> None:
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # the write fails instead of killing
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    env = {**os.environ, "PYTHONDONTWRITEBYTECODE": "1"}
    return subprocess.run([sys.executable, "-m", "payload", *args], capture_output=True,
                          text=True, preexec_fn=limit_files, env=env, timeout=300,
                          cwd=Path(__file__).resolve().parents[2])


@pytest.mark.parametrize("ext", EXTS)
def test_a_disk_error_midway_is_one_line_and_keeps_the_old_output_whole(
        tmp_path: Path, ext: str) -> None:
    src, _, _, _ = _input(tmp_path, "far_equal_times")
    big = tmp_path / "big.npz"  # 600 k random events: megabytes in any format
    rng = np.random.default_rng(1)
    n = 600_000
    np.savez(big, t=np.sort(rng.integers(0, 10**7, n)), x=rng.integers(0, 346, n),
             y=rng.integers(0, 260, n), p=rng.integers(0, 2, n), width=346, height=260)
    out = tmp_path / f"out.{ext}"
    assert main(["convert", str(src), str(out)]) == 0
    old = out.read_bytes()
    limit = 5_000_000 if ext == "h5" else 150_000  # HDF5 allocates whole 2^18-event chunks
    assert len(old) < limit
    # WHEN the replacement hits the file size limit midway
    r = _payload_with_file_limit(limit, "convert", str(big), str(out), "--force")
    # THEN one line naming the output, exit 2 (before: AEDAT4 and HDF5 tracebacks), the old
    # output as it was and no temporary file left
    assert r.returncode == 2, r.stderr
    assert "Traceback" not in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
    # (the MCAP recorder names the file it was writing: the hidden one beside out.mcap)
    assert f"out.{ext}" in r.stderr or "out.converting.mcap" in r.stderr, r.stderr
    assert "too large" in r.stderr.lower(), r.stderr
    assert out.read_bytes() == old
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(
        ["big.npz", "far_equal_times.npz", f"out.{ext}"])


def test_a_sidecar_that_cannot_be_written_fails_the_conversion_and_keeps_the_old_pair(
        tmp_path: Path) -> None:
    # GIVEN an output converted earlier, with its ground truth
    sensor_info = RecordingInfo("file", "test", 346, 260)
    src_old, _, _, _ = _input(tmp_path, "one_at_t0_last_pixel")
    tel = [TelemetrySample(0, 47.0, 8.0, 400.0, (0.0, 0.0, 30.0), (0.0, 0.0, 0.0), 0.0, 0.0,
                           0.0)]
    write_sidecar(sidecar_path(src_old), sensor_info, [], tel)
    out = tmp_path / "out.npz"
    assert main(["convert", str(src_old), str(out)]) == 0
    old, old_side = out.read_bytes(), sidecar_path(out).read_bytes()
    # AND a new input of few events but a long telemetry track (a 400 kB sidecar)
    src, _, _, _ = _input(tmp_path, "far_equal_times")
    long_tel = [TelemetrySample(2**40 + i // 3, 47.0 + i * 1e-7, 8.0, 400.0, (float(i), 0.0, 30.0),
                                (1.0, 0.0, 0.0), 0.01, 0.02, float("nan"))
                for i in range(2000)]
    write_sidecar(sidecar_path(src), sensor_info, [], long_tel)
    assert sidecar_path(src).stat().st_size > 300_000
    # WHEN the events fit under the file size limit but the sidecar does not
    r = _payload_with_file_limit(200_000, "convert", str(src), str(out), "--force")
    # THEN the conversion fails and the old events keep their old truth (before: the new
    # events were in place and their sidecar cut mid-JSON, so the file no longer opened)
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    assert out.read_bytes() == old and sidecar_path(out).read_bytes() == old_side
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]
    # and without the limit the pair is replaced: strict JSON, NaN written as null
    assert main(["convert", str(src), str(out), "--force"]) == 0
    doc = json.loads(sidecar_path(out).read_text(), parse_constant=_no_constant)
    assert len(doc["telemetry"]) == 2000 and doc["telemetry"][0]["yaw_rad"] is None
    _, _, back = read_sidecar(sidecar_path(out))
    assert np.isnan(back[0].yaw_rad) and back[5].enu_m == (5.0, 0.0, 30.0)


SENSOR = Sensor(346, 260, "test")


def _rotated_log(path: Path) -> np.ndarray:
    """A payload log of 1.2 s in rotated files (0.3 s each); returns its events."""
    info = RecordingInfo("file", "test", 346, 260)
    parts = []
    with McapRecorder(path, RecorderConfig(rotate_s=0.3), SENSOR, info,
                      block_when_full=True) as rec:
        for k in range(12):
            ev = _events(1000, 346, 260, k * 100_000)
            parts.append(ev)
            rec.write_batch(EventBatch(ev, SENSOR, k * 100_000, (k + 1) * 100_000))
    return np.concatenate(parts)


def test_a_later_file_of_a_rotated_input_log_is_never_the_output(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    log = tmp_path / "flight.mcap"
    want = _rotated_log(log)
    part = tmp_path / "flight_001.mcap"
    assert part.exists()
    before = part.read_bytes()
    # `payload info` of the first file counts the whole log
    assert main(["info", str(log), "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    on = int(np.count_nonzero(want["p"]))
    assert (d["events"], d["on_events"], d["off_events"]) == (len(want), on, len(want) - on)
    assert (d["t_first_us"], d["t_last_us"]) == (int(want["t"][0]), int(want["t"][-1]))
    # WHEN one asks to write the conversion of the log onto its second file, even with --force
    assert main(["convert", str(log), str(part), "--force"]) == 2
    # THEN it is refused as the input (before: replaced, cutting the log after its first file)
    assert "is part of the input log" in capsys.readouterr().err
    assert part.read_bytes() == before
    got = concat_events([b.events for b in open_file(log)])
    assert np.array_equal(got["t"], want["t"])


def test_info_of_imu_with_an_unknown_rate_is_strict_json_and_the_peak_of_the_known(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    # GIVEN a log whose IMU has one sample of unknown angular rate (NaN, logged as null)
    ev = _events(3, 346, 260, 10)
    gyro = np.array([[np.nan, 0.0, 0.0], [0.1, 0.0, 0.0], [0.0, 0.2, 0.0]])
    imu = make_imu([10, 20, 30], np.zeros((3, 3)), gyro, [20.0, 20.0, 20.0])
    log = tmp_path / "imu.mcap"
    with McapRecorder(log, RecorderConfig(), SENSOR, RecordingInfo("file", "test", 346, 260),
                      block_when_full=True) as rec:
        rec.write_batch(EventBatch(ev, SENSOR, 0, 40, (), (), imu))
    # THEN the peak is that of the known samples, 0.2 rad/s (before: NaN, printed as the
    # token NaN that no strict JSON reader takes)
    assert main(["info", str(log), "--json"]) == 0
    d = json.loads(capsys.readouterr().out, parse_constant=_no_constant)
    assert d["imu_samples"] == 3 and d["gyro_peak_dps"] == pytest.approx(0.2 * 180 / np.pi)
    assert main(["info", str(log)]) == 0
    assert "peak angular rate 11.5 deg/s" in capsys.readouterr().out
