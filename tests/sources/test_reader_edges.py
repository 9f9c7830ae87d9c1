"""File readers at the edges of their formats: header ends, old and unsupported variants,
events beyond the declared sensor, damaged sizes, bounded memory while sizing a sensor.

Each case is one a reader got wrong: it lost or invented events without a word, or failed
with a bare ``ValueError`` that named neither the file nor the place.
"""

from __future__ import annotations

import tracemalloc
from pathlib import Path

import numpy as np
import pytest

from payload.errors import CorruptFileError, UnsupportedFormatError
from payload.events import EventArray, concat_events
from payload.sources.registry import open_file
from tests.conftest import random_events


def _read_until_error(path: Path, **opts: object) -> tuple[EventArray, CorruptFileError | None]:
    parts, err = [], None
    try:
        for b in open_file(path, **opts):
            b.validate()
            parts.append(b.events)
    except CorruptFileError as exc:
        err = exc
    return concat_events(parts), err


# ----------------------------------------------------------------------------- jAER


def test_jaer_header_ends_at_its_end_line_even_when_the_data_starts_with_a_hash(
        tmp_path: Path) -> None:
    # GIVEN a DAVIS240 AEDAT 2.0 file whose header ends with jAER's "#End Of ASCII Header"
    # line and whose first record starts with byte 0x23 ('#': a DVS address with y_raw 140)
    # and ends with 0x0A (time stamp 10): read as one more header line, it vanished
    header = (b"#!AER-DAT2.0\r\n# AEChip: eu.seebetter.ini.chips.davis.DAVIS240C\r\n"
              b"#End Of ASCII Header\r\n")
    rec = np.zeros(3, dtype=[("a", ">u4"), ("t", ">u4")])
    rec["a"] = [0x2300_0000, 5 << 12, 7 << 12]  # x_raw 0, 5, 7; y_raw 140, 0, 0
    rec["t"] = [10, 20, 30]
    p = tmp_path / "hash.aedat"
    p.write_bytes(header + rec.tobytes())
    # WHEN it is read
    ev, err = _read_until_error(p)
    # THEN every record is an event, the first one included (jAER's image convention)
    assert err is None
    assert ev["t"].tolist() == [10, 20, 30]
    assert ev["x"].tolist() == [239, 234, 232] and ev["y"].tolist() == [39, 179, 179]


def _dvs128_addresses(ev: EventArray) -> np.ndarray:
    return (((127 - ev["x"].astype(np.uint32)) << 1) | ((127 - ev["y"].astype(np.uint32)) << 8)
            | (1 - ev["p"].astype(np.uint32)))


def test_jaer_aedat1_records_are_six_bytes(tmp_path: Path) -> None:
    # GIVEN a jAER AEDAT 1.0 file: 16-bit addresses, so 6-byte records (int16 address,
    # int32 time stamp, big-endian); read as 8-byte 2.0 records it was garbage
    ev = random_events(500, 128, 128, t0_us=1_000, span_us=50_000, seed=4)
    rec = np.empty(len(ev), dtype=[("a", ">u2"), ("t", ">i4")])
    rec["a"] = _dvs128_addresses(ev)
    rec["t"] = ev["t"]
    p = tmp_path / "old.aedat"
    p.write_bytes(b"#!AER-DAT1.0\r\n# AEChip: ch.unizh.ini.jaer.chip.retina.DVS128\r\n"
                  + rec.tobytes())
    # WHEN it is read
    got, err = _read_until_error(p)
    # THEN the events are those recorded
    assert err is None
    np.testing.assert_array_equal(got, ev)


def test_jaer_aedat1_cut_mid_record_names_the_record(tmp_path: Path) -> None:
    ev = random_events(100, 128, 128, t0_us=1_000, span_us=50_000, seed=5)
    rec = np.empty(len(ev), dtype=[("a", ">u2"), ("t", ">i4")])
    rec["a"] = _dvs128_addresses(ev)
    rec["t"] = ev["t"]
    header = b"#!AER-DAT1.0\r\n# AEChip: DVS128\r\n"
    p = tmp_path / "cut.aedat"
    p.write_bytes(header + rec.tobytes()[: 6 * 40 + 3])
    got, err = _read_until_error(p)
    np.testing.assert_array_equal(got, ev[:40])
    assert err is not None and err.offset == len(header) + 6 * 40
    assert "6-byte record" in err.reason


# ----------------------------------------------------------------------------- EVT


@pytest.mark.parametrize("header", [b"% evt 2.1\n% format EVT21;height=720;width=1280\n% end\n",
                                    b"% format EVT21;height=720;width=1280\n% end\n",
                                    b"% evt 2.1\n% geometry 1280x720\n"])
def test_evt21_raw_file_is_refused_not_decoded_as_evt2(tmp_path: Path, header: bytes) -> None:
    # GIVEN an EVT 2.1 file (64-bit vectorised words): its header said "2.x", and the
    # EVT 2.0 decoder made events of the validity masks, or called the file corrupt
    words = np.array([0x8000_0000_0000_0000 | (5 << 32), (1 << 60) | (3 << 32) | 0x0000_0005,
                      (1 << 60) | (4 << 32) | 0xFFFF_0000], dtype="<u8")
    p = tmp_path / "v21.raw"
    p.write_bytes(header + words.tobytes())
    # WHEN it is opened THEN it is refused as the format it is
    with pytest.raises(UnsupportedFormatError, match="EVT 2.1"):
        open_file(p)


# ----------------------------------------------------------------------------- text


@pytest.mark.parametrize("block_bytes", [1 << 20, 9])
def test_text_event_outside_the_header_sensor_is_damage_after_the_events_before_it(
        tmp_path: Path, block_bytes: int) -> None:
    # GIVEN a text file whose header says 10x10 and whose third event (line 7, after blank
    # and comment lines) has x = 20: it was yielded on a 10x10 sensor (downstream per-pixel
    # maps index past their end)
    p = tmp_path / "e.txt"
    p.write_text("# width 10 height 10\n\n1 1 1 1\n# note\n  \t\n2 2 2 0\n3 20 3 0\n4 2 2 1\n")
    # WHEN it is read (in one block, or in blocks of a line or two)
    ev, err = _read_until_error(p, block_bytes=block_bytes)
    # THEN the events before it are delivered and the error names its line
    assert ev["t"].tolist() == [1, 2]
    assert err is not None and err.unit == "line" and err.offset == 7
    assert "10x10" in err.reason and str(p) in str(err)


def test_text_width_option_is_a_sensor_the_events_must_fit(tmp_path: Path) -> None:
    p = tmp_path / "o.txt"
    p.write_text("1 1 1 1\n2 5 3 0\n3 2 9 1\n")
    ev, err = _read_until_error(p, width=8, height=8)
    assert ev["t"].tolist() == [1, 2]
    assert err is not None and err.offset == 3


@pytest.mark.parametrize("size", ["width 0 height 10", "width 5000 height 10"])
def test_text_header_size_no_sensor_has_names_the_file(tmp_path: Path, size: str) -> None:
    p = tmp_path / "s.txt"
    p.write_text(f"# {size}\n1 1 1 1\n")
    with pytest.raises(CorruptFileError) as ei:
        open_file(p)
    assert str(p) in str(ei.value) and ei.value.unit == "line" and ei.value.offset == 1


# ----------------------------------------------------------------------------- N-MNIST


def test_nmnist_event_outside_the_given_sensor_is_damage(tmp_path: Path) -> None:
    from payload.sources.formats.nmnist import NmnistSource

    p = tmp_path / "n.bin"
    p.write_bytes(bytes([1, 1, 0, 0, 10, 50, 2, 0, 0, 20, 3, 3, 0, 0, 30]))
    parts = []
    with pytest.raises(CorruptFileError) as ei:
        for b in NmnistSource(p, width=34, height=34):
            b.validate()
            parts.append(b.events)
    assert concat_events(parts)["t"].tolist() == [10]
    assert ei.value.offset == 5 and "34x34" in ei.value.reason


# ----------------------------------------------------------------------------- DAT


def _dat(path: Path, header: bytes, n: int, seed: int = 2) -> EventArray:
    ev = random_events(n, 304, 240, span_us=1_000_000, seed=seed)
    rec = np.empty(n, dtype=[("t", "<u4"), ("d", "<u4")])
    rec["t"] = ev["t"]
    rec["d"] = (ev["x"].astype(np.uint32) | (ev["y"].astype(np.uint32) << 14)
                | (ev["p"].astype(np.uint32) << 28))
    path.write_bytes(header + b"\x00\x08" + rec.tobytes())
    return ev


@pytest.mark.parametrize("size", [b"% Width abc\n% Height 240\n", b"% Width 0\n% Height 240\n",
                                  b"% geometry 99999x240\n"])
def test_dat_header_size_no_sensor_has_is_damage_naming_the_file(tmp_path: Path,
                                                                 size: bytes) -> None:
    p = tmp_path / "w.dat"
    _dat(p, b"% Data file containing Event2d events.\n% Version 2\n" + size, 10)
    with pytest.raises(CorruptFileError) as ei:
        open_file(p)
    assert str(p) in str(ei.value) and ei.value.offset == 0


def test_dat_sensor_inference_reads_the_file_in_bounded_memory(tmp_path: Path,
                                                              monkeypatch) -> None:
    from payload.sources.formats import dat

    # GIVEN an old DAT without geometry (the sensor is inferred from its records) of 500 k
    # records (4 MB), read 4 k records at a time: the inference loaded the whole file, and
    # two uint32 columns beside it, at once (10 MB here)
    monkeypatch.setattr(dat, "CHUNK_RECORDS", 1 << 12)
    p = tmp_path / "big.dat"
    ev = _dat(p, b"% Data file containing Event2d events.\n% Version 2\n", 500_000)
    open_file(p)  # imports and compiled code are not the reader's memory
    # WHEN it is opened
    tracemalloc.start()
    try:
        src = open_file(p)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    # THEN it took memory of the order of its 1 MB header read, not of the file, and sized
    # the ATIS
    assert peak < 3_000_000, peak
    assert (src.sensor.width_px, src.sensor.height_px) == (304, 240)
    got = concat_events([b.events for b in src])
    np.testing.assert_array_equal(got, ev)


# ----------------------------------------------------------------------------- NPZ / HDF5


@pytest.mark.parametrize("ext", [".npz", ".h5"])
def test_wide_coordinate_that_wraps_into_the_sensor_is_damage(tmp_path: Path, ext: str) -> None:
    # GIVEN int32 columns with x = 65536 + 5 at event 3 (a flipped bit 16): the cast to the
    # int16 event field made it x = 5, inside the sensor, and it was read as an event
    t = np.arange(6, dtype=np.int64) * 10
    x = np.array([1, 2, 3, 65541, 4, 5], dtype=np.int32)
    y = np.array([1, 1, 1, 1, 1, 1], dtype=np.int32)
    pol = np.ones(6, dtype=np.int32)
    p = tmp_path / f"w{ext}"
    if ext == ".npz":
        np.savez(p, t=t, x=x, y=y, p=pol, width=np.int32(346), height=np.int32(260))
    else:
        import h5py

        with h5py.File(p, "w") as f:
            f.attrs["width"], f.attrs["height"] = 346, 260
            for k, v in (("t", t), ("x", x), ("y", y), ("p", pol)):
                f[f"events/{k}"] = v
    ev, err = _read_until_error(p)
    assert ev["x"].tolist() == [1, 2, 3]
    assert err is not None and err.unit == "event" and err.offset == 3
    assert "65541" in err.reason

