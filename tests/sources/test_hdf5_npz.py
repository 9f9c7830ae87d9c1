"""HDF5 / NPZ / NPY readers and writers: round trips, the common layouts, damaged files."""

from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np
import pytest

from payload.errors import CorruptFileError
from payload.events import EventBatch, Sensor, concat_events
from payload.records import RecordingInfo
from payload.sources.registry import detect_format, open_file, write_file
from tests.conftest import batches_of, random_events

SENSOR = Sensor(346, 260, "DAVIS346")
INFO = RecordingInfo("test", "DAVIS346", 346, 260)


def _all(path: Path, **kw: object) -> tuple[np.ndarray, object]:
    src = open_file(path, **kw)
    ev = concat_events([b.events for b in src])
    return ev, src


def _stream(n: int = 50_000, seed: int = 0) -> list[EventBatch]:
    return batches_of(random_events(n, seed=seed), SENSOR, 20_000)


@pytest.mark.parametrize("ext", [".h5", ".npz"])
def test_round_trip_identical(tmp_path: Path, ext: str) -> None:
    batches = _stream()
    path = tmp_path / f"ev{ext}"
    assert write_file(path, batches, SENSOR, INFO) == 50_000
    ev, src = _all(path)
    assert np.array_equal(ev, concat_events([b.events for b in batches]))
    assert src.sensor.width_px == 346 and src.sensor.height_px == 260  # type: ignore[attr-defined]
    assert "resolution" not in src.info.extra  # type: ignore[attr-defined]


def _ref(n: int = 3000) -> np.ndarray:
    return random_events(n, width=240, height=180, t0_us=1_000, seed=4)


def test_hdf5_layouts(tmp_path: Path) -> None:
    ev = _ref()
    t_s = ev["t"] / 1e6
    layouts = {
        "plain": lambda f: [f.create_dataset(k, data=ev[k]) for k in "txyp"],
        "grouped_ts": lambda f: [f.create_dataset(f"events/{k}s", data=ev[k]) for k in "txyp"],
        "seconds": lambda f: [f.create_dataset(f"events/{k}", data=t_s if k == "t" else ev[k])
                              for k in "txyp"],
        "structured": lambda f: f.create_dataset("events", data=np.rec.fromarrays(
            [ev["t"], ev["x"], ev["y"], ev["p"]], names="t,x,y,p")),
        "nx4": lambda f: f.create_dataset("events", data=np.stack(
            [ev["t"], ev["x"], ev["y"], ev["p"]], axis=1).astype(np.int64)),
    }
    for name, make in layouts.items():
        p = tmp_path / f"{name}.h5"
        with h5py.File(p, "w") as f:
            make(f)
        out, src = _all(p)
        assert np.array_equal(out, ev), name
        info = src.info  # type: ignore[attr-defined]
        assert info.extra["resolution"] == "inferred" and src.sensor.width_px == 240, name  # type: ignore[attr-defined]
        assert info.extra["time_unit"] == ("s" if name == "seconds" else "us")


def test_dsec_t_offset_and_signed_polarity(tmp_path: Path) -> None:
    ev = _ref()
    p = tmp_path / "dsec.h5"
    with h5py.File(p, "w") as f:
        f.create_dataset("events/t", data=(ev["t"] - 1000).astype(np.uint32))
        f.create_dataset("events/x", data=ev["x"].astype(np.uint16))
        f.create_dataset("events/y", data=ev["y"].astype(np.uint16))
        f.create_dataset("events/p", data=np.where(ev["p"] > 0, 1, -1).astype(np.int8))
        f.create_dataset("t_offset", data=np.int64(1000))
        f.attrs["width"], f.attrs["height"] = 640, 480
    out, src = _all(p)
    assert np.array_equal(out, ev) and src.sensor.width_px == 640  # type: ignore[attr-defined]


def test_npz_and_npy_layouts(tmp_path: Path) -> None:
    ev = _ref()
    np.savez(tmp_path / "cols.npz", ts=ev["t"] / 1e6, xs=ev["x"], ys=ev["y"], ps=ev["p"])
    np.savez(tmp_path / "struct.npz", events=ev)
    np.save(tmp_path / "struct.npy", ev)
    np.save(tmp_path / "nx4.npy", np.stack([ev["t"], ev["x"], ev["y"], ev["p"]], 1))
    for name in ("cols.npz", "struct.npz", "struct.npy", "nx4.npy"):
        out, src = _all(tmp_path / name)
        assert np.array_equal(out, ev), name
        assert src.sensor.width_px == 240, name  # type: ignore[attr-defined]
    assert detect_format(tmp_path / "struct.npy").name == "npy"


def test_corrupted_hdf5_chunk_yields_prefix_then_names_event_index(tmp_path: Path) -> None:
    batches = _stream(800_000, seed=1)
    path = tmp_path / "ev.h5"
    write_file(path, batches, SENSOR, INFO)
    with h5py.File(path, "r") as f:  # byte offset of the t chunk holding event 600_000
        t_ds = f["events/t"]
        info = t_ds.id.get_chunk_info_by_coord((600_000 // 2**18 * 2**18,))
    data = bytearray(path.read_bytes())
    data[info.byte_offset + 100: info.byte_offset + 108] = b"\xff" * 8
    path.write_bytes(bytes(data))
    src = open_file(path)
    got = []
    with pytest.raises(CorruptFileError) as ei:
        for b in src:
            got.append(b.events)
    err = ei.value
    assert err.unit == "event" and err.path == str(path)
    assert err.offset == 0  # chunks of 1 Mi events: the first read already fails
    # smaller read chunks: everything before the damaged one is delivered
    got = []
    with pytest.raises(CorruptFileError) as ei:
        for b in open_file(path, chunk_events=2**18):
            got.append(b.events)
    start = 600_000 // 2**18 * 2**18
    assert ei.value.offset == start and f"event {start}" in str(ei.value)
    full = concat_events([b.events for b in batches])
    assert np.array_equal(concat_events(got), full[:start])


def test_truncated_and_garbage_hdf5_are_clear_errors(tmp_path: Path) -> None:
    path = tmp_path / "ev.h5"
    write_file(path, _stream(), SENSOR, INFO)
    data = path.read_bytes()
    cut = tmp_path / "cut.h5"
    cut.write_bytes(data[: len(data) // 2])
    with pytest.raises(CorruptFileError, match="truncated") as ei:
        open_file(cut)
    assert ei.value.offset == len(data) // 2 and str(cut) in str(ei.value)
    junk = tmp_path / "junk.h5"
    junk.write_bytes(b"this is not hdf5" * 100)
    with pytest.raises(CorruptFileError, match="not an HDF5 file") as ei:
        open_file(junk)
    assert ei.value.offset == 0
    empty = tmp_path / "nothing.h5"
    with h5py.File(empty, "w") as f:
        f.create_dataset("images", data=np.zeros(3))
    with pytest.raises(CorruptFileError, match="no event columns"):
        open_file(empty)


def test_truncated_npy_yields_complete_records(tmp_path: Path) -> None:
    ev = _ref(5000)
    path = tmp_path / "ev.npy"
    np.save(path, ev)
    data = path.read_bytes()
    path.write_bytes(data[:-16 * 1000 - 5])
    got = []
    with pytest.raises(CorruptFileError, match="truncated NPY") as ei:
        for b in open_file(path):
            got.append(b.events)
    assert np.array_equal(concat_events(got), ev[:3999])
    assert ei.value.offset == len(data) - 16 * 1001


def test_truncated_npz_and_bad_coordinates(tmp_path: Path) -> None:
    path = tmp_path / "ev.npz"
    write_file(path, _stream(), SENSOR, INFO)
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(CorruptFileError, match="truncated zip"):
        open_file(path)
    ev = _ref()
    ev["x"][2000] = 500
    np.savez(tmp_path / "bad.npz", t=ev["t"], x=ev["x"], y=ev["y"], p=ev["p"], width=240,
             height=180)
    got = []
    with pytest.raises(CorruptFileError, match="outside the 240x180 sensor") as ei:
        for b in open_file(tmp_path / "bad.npz"):
            got.append(b.events)
    assert ei.value.offset == 2000 and ei.value.unit == "event"
    assert np.array_equal(concat_events(got), ev[:2000])


@pytest.mark.parametrize("ext", ["npz", "h5"])
def test_a_damaged_coordinate_without_a_declared_size_is_damage_not_geometry(
        tmp_path: Path, ext: str) -> None:
    """No width/height in the file: the sensor is guessed from the coordinates. A damaged one
    (x = 60000) made a 60001 px "sensor", refused with a bare ValueError before any event."""
    ev = _ref()
    x = ev["x"].astype(np.int32)
    x[1500] = 60000
    path = tmp_path / f"bad.{ext}"
    if ext == "npz":
        np.savez(path, t=ev["t"], x=x, y=ev["y"], p=ev["p"])
    else:
        with h5py.File(path, "w") as f:
            g = f.create_group("events")
            for name, col in (("t", ev["t"]), ("x", x), ("y", ev["y"]), ("p", ev["p"])):
                g.create_dataset(name, data=col)
    got = []
    # WHEN it is read, THEN every event before the damage comes out, and the error names the
    # event and the file's own value
    with pytest.raises(CorruptFileError, match=r"event at \(60000, ") as ei:
        for b in open_file(path):
            got.append(b.events)
    assert ei.value.offset == 1500 and ei.value.unit == "event"
    assert np.array_equal(concat_events(got), ev[:1500])
