"""jAER / libcaer AEDAT 2.0 and 3.1 files (``.aedat``).

AEDAT 2.0 (``#!AER-DAT2.0``): ``#`` header lines (up to jAER's ``#End Of ASCII Header``
when present), then 8-byte big-endian records (int32 address, int32 µs time stamp); AEDAT
1.0 records are 6 bytes (int16 address). The address layout depends on the chip, read from
the header (``# AEChip: ...DAVIS240C`` / ``# HardwareInterface: eDVS128...``); pass
``chip=`` to override. AEDAT 3.1 (``#!AER-DAT3.1``): header up to ``#!END-HEADER``, then
libcaer packets; polarity packets become events, IMU6 / IMU9 packets IMU samples (g and °/s to SI). Bit layouts are in :mod:`._jaer_kernels`.

DAVIS IMU samples (AEDAT 2.0: seven words per sample, ax ay az temperature gx gy gz, type in
bits 28-30, int16 value in bits 12-27, scaled by the header's ``ImuAccelScale`` /
``ImuGyroScale``, jAER's defaults of 8 g / 1000 °/s when absent) travel with the events
(``EventBatch.imu``, SI units). APS, special and invalid events are skipped and counted in
``info.extra`` once the file has been read (``aps_words``, ``imu_words``, ``special_words``,
...).
"""

from __future__ import annotations

import re
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from payload.errors import CorruptFileError, SourceError
from payload.events import EVENT_DTYPE, EventArray, Sensor
from payload.imu import (
    STANDARD_GRAVITY_MPS2,
    ImuArray,
    concat_imu,
    make_imu,
    make_imu_g_dps,
    sort_imu,
)
from payload.records import RecordingInfo
from payload.sources.file_base import FileSource, sort_if_needed
from payload.sources.formats import _jaer_kernels as _k
from payload.sources.formats._geometry import infer_sensor
from payload.sources.registry import FileFormat, register_reader

CHUNK_RECORDS = 1 << 20          # AEDAT 2.0 records per chunk (8 MB)
CHUNK_BYTES_31 = 8 << 20         # AEDAT 3.1 bytes per read
_MAX_HEADER_BYTES = 16 << 20     # jAER preference dumps can be long

# (name fragment, width, height, layout, sensor name); first match wins, DAVIS before DVS.
_CHIPS: tuple[tuple[str, int, int, int, str], ...] = (
    ("DAVIS346", 346, 260, _k.LAYOUT_DAVIS, "DAVIS346"),
    ("DAVIS640", 640, 480, _k.LAYOUT_DAVIS, "DAVIS640"),
    ("DAVIS240", 240, 180, _k.LAYOUT_DAVIS, "DAVIS240"),
    ("SBRET10", 240, 180, _k.LAYOUT_DAVIS, "DAVIS240"),
    ("DAVIS128", 128, 128, _k.LAYOUT_DAVIS, "DAVIS128"),
    ("DVXPLORER", 640, 480, _k.LAYOUT_DAVIS, "DVXplorer"),
    ("DVS128", 128, 128, _k.LAYOUT_DVS128, "DVS128"),
    ("EDVS", 128, 128, _k.LAYOUT_DVS128, "eDVS128"),
)


_END_OF_HEADER = b"#end of ascii header"  # jAER's last header line (AEDataFile), any case


def read_jaer_header(head: bytes) -> tuple[str, float, int]:
    """(header text, AEDAT version, offset of the first data byte)."""
    if head.startswith(b"#!AER-DAT3"):
        end = head.find(b"#!END-HEADER")
        if end < 0:
            raise SourceError("AEDAT 3.x header has no '#!END-HEADER' line")
        nl = head.find(b"\n", end)
        pos = len(head) if nl < 0 else nl + 1
        return head[:pos].decode("latin-1"), float(head[9:12].decode("latin-1")), pos
    pos = 0
    while pos < len(head) and head[pos : pos + 1] == b"#":
        nl = head.find(b"\n", pos)
        if nl < 0:
            break
        line = head[pos:nl].rstrip(b"\r")
        pos = nl + 1
        if line.lower() == _END_OF_HEADER:
            # jAER stops here: the first record may start with '#' (0x23 is a DAVIS address
            # byte), and read as one more header line it was lost with its neighbours
            break
    m = re.match(rb"#!AER-DAT(\d+\.\d+)", head)
    version = float(m[1]) if m else 1.0
    return head[:pos].decode("latin-1"), version, pos


def chip_geometry(header: str, chip: str | None = None) -> tuple[int, int, int, str] | None:
    """(width, height, layout, name) of the chip named in the header (or ``chip``)."""
    if chip is None:
        keys = re.findall(r"#\s*(?:AEChip|HardwareInterface|Source \d+|-Source \d+)\s*:\s*([^\r\n]*)",
                          header)
        chip = " ".join(keys)
    up = chip.upper()
    for frag, w, h, layout, name in _CHIPS:
        if frag in up:
            return w, h, layout, name
    return None


def _sniff(head: bytes, path: Path) -> bool:
    return head.startswith((b"#!AER-DAT2", b"#!AER-DAT3", b"#!AER-DAT1"))


JAER_DAVIS_IMU_TO_CAMERA = "x,-y,-z"

# MPU-6x50 full-scale settings as jAER names them -> LSB per g / per °/s (datasheet)
_ACCEL_LSB_PER_G = {"ImuAccelScaleG2": 16384.0, "ImuAccelScaleG4": 8192.0,
                    "ImuAccelScaleG8": 4096.0, "ImuAccelScaleG16": 2048.0}
_GYRO_LSB_PER_DPS = {"GyroFullScaleDegPerSec250": 131.0, "GyroFullScaleDegPerSec500": 65.5,
                     "GyroFullScaleDegPerSec1000": 32.8, "GyroFullScaleDegPerSec2000": 16.4}
_JAER_DEFAULT_SCALE = ("ImuAccelScaleG8", "GyroFullScaleDegPerSec1000")


def imu_scale(header: str) -> tuple[float, float]:
    """(m/s² per LSB, rad/s per LSB) from the header's ``ImuAccelScale`` / ``ImuGyroScale``
    preferences (jAER writes its settings there), jAER's defaults when absent."""
    acc = re.search(r'key="ImuAccelScale" value="(\w+)"', header)
    gyr = re.search(r'key="ImuGyroScale" value="(\w+)"', header)
    a = _ACCEL_LSB_PER_G.get(acc[1] if acc else "", _ACCEL_LSB_PER_G[_JAER_DEFAULT_SCALE[0]])
    g = _GYRO_LSB_PER_DPS.get(gyr[1] if gyr else "", _GYRO_LSB_PER_DPS[_JAER_DEFAULT_SCALE[1]])
    return STANDARD_GRAVITY_MPS2 / a, np.pi / 180.0 / g


class _ImuWords:
    """AEDAT 2.0 DAVIS IMU words -> samples, numpy over a chunk (only chunks that hold IMU
    words pay for it). A sample is seven consecutive IMU words of types 0..6 (ax, ay, az,
    temperature, gx, gy, gz); a group cut by the chunk's end waits for the next chunk, a
    broken group is counted in ``unpaired``."""

    def __init__(self, scale: tuple[float, float]) -> None:
        self.accel_per_lsb, self.gyro_per_lsb = scale
        self._carry_t = np.empty(0, np.int64)
        self._carry_w = np.empty(0, np.int64)
        self.unpaired = 0

    def decode(self, buf: np.ndarray, base: int, last: int, have: int) -> ImuArray:
        rec = buf.view(">u4").reshape(-1, 2).astype(np.int64)
        a, ts = rec[:, 0], rec[:, 1]
        # stream time as the event kernel computes it: a drop by more than half the 32-bit
        # range is a wrap
        prev = np.concatenate(([last if have else ts[0]], ts[:-1])) if len(ts) else ts
        t = base + ts + (np.cumsum(prev - ts > (1 << 31)) << 32)
        is_imu = ((a >> 31) & 1).astype(bool) & ((a & 0xC00) == 0xC00)
        t_w = np.concatenate((self._carry_t, t[is_imu]))
        w = np.concatenate((self._carry_w, a[is_imu]))
        typ = (w >> 28) & 7
        n = len(w)
        starts = np.flatnonzero(typ == 0)
        full = starts[starts + 6 < n]
        ok = np.ones(len(full), bool)
        for k in range(1, 7):
            ok &= typ[full + k] == k
        good = full[ok]
        # everything not in a good group, except a group still open at the end, is broken
        tail = int(starts[-1]) if len(starts) and starts[-1] + 6 >= n else n
        if tail < n and np.any(typ[tail:] != np.arange(n - tail)):
            tail = n  # the open group is already out of order: broken
        self.unpaired += tail - 7 * len(good)
        self._carry_t, self._carry_w = t_w[tail:], w[tail:]
        val = ((w >> 12) & 0xFFFF).astype(np.uint16).view(np.int16).astype(np.float64)
        acc = np.stack([val[good + k] for k in (0, 1, 2)], 1) * self.accel_per_lsb
        gyr = np.stack([val[good + k] for k in (4, 5, 6)], 1) * self.gyro_per_lsb
        temp = val[good + 3] / 340.0 + 35.0  # MPU-6x50 datasheet
        return sort_imu(make_imu(t_w[good], acc, gyr, temp))


class JaerFileSource(FileSource):
    """An AEDAT 2.0 / 3.1 file. ``chip`` overrides the header's chip (e.g. ``"DAVIS346"``)."""

    format_name = "aedat2"

    def __init__(self, path: str | Path, *, chip: str | None = None) -> None:
        super().__init__(path)
        with self.path.open("rb") as fh:
            head = fh.read(_MAX_HEADER_BYTES)
        try:
            header, self.version, self._data_offset = read_jaer_header(head)
        except SourceError as exc:
            raise CorruptFileError(str(self.path), 0, str(exc)) from None
        self.format_name = "aedat3" if self.version >= 3 else "aedat2"
        self._file_size = self.path.stat().st_size
        geom = chip_geometry(header, chip)
        if self.version >= 3:
            if geom is None:
                s = self._scan_sensor()
                geom = (s.width_px, s.height_px, _k.LAYOUT_DAVIS, s.name)
        elif geom is None:
            raise SourceError(
                f"{self.path}: AEDAT {self.version} header names no known chip (AEChip / "
                f"HardwareInterface); pass chip= one of {sorted({c[4] for c in _CHIPS})}")
        w, h, self._layout, name = geom
        self._imu_scale = imu_scale(header)
        self._sensor = Sensor(w, h, name)
        extra: dict[str, Any] = {"format": self.format_name, "aedat_version": self.version,
                                 "data_offset": self._data_offset}
        if self._layout == _k.LAYOUT_DAVIS and self.version < 3:
            # jAER's IMU axes (AEDAT 2.0; libcaer's 3.1 conversion is not measured) in camera axes (y up, z out of the lens): measured on the real
            # davis240c-imu-rotdisk by contrast maximisation (docs: payload/clustering/_gate_gyro)
            extra["imu_to_camera"] = JAER_DAVIS_IMU_TO_CAMERA
        self._info = RecordingInfo(
            source_kind="file", sensor_name=name, width_px=w, height_px=h, extra=extra)
        self._load_sidecar()

    def _scan_sensor(self) -> Sensor:
        """AEDAT 3.1 without a known source name: the smallest sensor holding every event."""
        mx = my = 0
        self._sensor = Sensor(4096, 4096)
        self._info = RecordingInfo(source_kind="file", sensor_name="", width_px=4096,
                                   height_px=4096)
        for ev in self._chunks31(check=False):
            if len(ev):
                mx, my = max(mx, int(ev["x"].max())), max(my, int(ev["y"].max()))
        return infer_sensor(mx, my, "AEDAT3")

    def _chunks(self) -> Iterator[EventArray]:
        if self.version >= 3:
            yield from self._chunks31()
        else:
            yield from self._chunks2()

    def _chunks2(self) -> Iterator[EventArray]:
        state = _k.new_aedat2_state()
        w, h = self._sensor.width_px, self._sensor.height_px
        offset = self._data_offset
        imu = _ImuWords(self._imu_scale)
        rec_bytes = 6 if self.version < 2 else 8  # AEDAT 1.0: int16 address, int32 time
        with self.path.open("rb") as fh:
            fh.seek(offset)
            while raw := fh.read(CHUNK_RECORDS * rec_bytes):
                n_rec = len(raw) // rec_bytes
                buf = np.frombuffer(raw, dtype=np.uint8)
                if rec_bytes == 6:  # widened to 2.0 records: the address's top bytes are 0
                    wide = np.zeros((n_rec, 8), dtype=np.uint8)
                    wide[:, 2:] = buf[: 6 * n_rec].reshape(n_rec, 6)
                    buf = wide.reshape(-1)
                out = np.empty(n_rec, dtype=EVENT_DTYPE)
                before = (int(state[_k.J_BASE]), int(state[_k.J_LAST]), int(state[_k.J_HAVE]),
                          int(state[_k.J_IMU]))
                n = _k.decode_aedat2(buf, n_rec, self._layout, w, h, 1, state, out)
                if state[_k.J_IMU] > before[3]:  # this chunk held IMU words
                    n_ok = int(state[_k.J_BAD_AT]) if state[_k.J_BAD_AT] >= 0 else n_rec
                    samples = imu.decode(buf[: 8 * n_ok], *before[:3])
                    if len(samples):
                        self._imu_parts.append(samples)
                self._count2(state)
                if state[_k.J_IMU]:
                    self._info.extra["imu_words_unpaired"] = imu.unpaired
                if n:
                    yield sort_if_needed(out[:n])
                if state[_k.J_BAD_AT] >= 0:
                    bad = int(state[_k.J_BAD_AT])
                    a = int.from_bytes(buf[8 * bad : 8 * bad + 4].tobytes(), "big")
                    raise CorruptFileError(
                        str(self.path), offset + rec_bytes * bad,
                        f"address 0x{a:08X} is not a {self._sensor.name} ({w}x{h}) address")
                if len(raw) % rec_bytes:
                    raise CorruptFileError(
                        str(self.path), offset + rec_bytes * n_rec,
                        f"truncated: file ends {len(raw) % rec_bytes} byte(s) into a "
                        f"{rec_bytes}-byte record")
                offset += len(raw)

    def _count2(self, state: np.ndarray) -> None:
        self._info.extra.update({
            "aps_words": int(state[_k.J_APS]), "imu_words": int(state[_k.J_IMU]),
            "special_words": int(state[_k.J_SPECIAL]),
            "backward_timestamps": int(state[_k.J_NONMONO]),
        })

    def _chunks31(self, check: bool = True) -> Iterator[EventArray]:
        state = _k.new_aedat31_state()
        w, h = self._sensor.width_px, self._sensor.height_px
        base = self._data_offset  # file offset of buf[0]
        pending = b""
        with self.path.open("rb") as fh:
            fh.seek(base)
            while True:
                raw = fh.read(CHUNK_BYTES_31)
                buf = np.frombuffer(pending + raw, dtype=np.uint8)
                pos = 0
                parts = []
                others = int(state[_k.P_OTHER_PACKETS])
                while True:
                    out = np.empty(max(1 << 16, len(buf) // 8), dtype=EVENT_DTYPE)
                    new_pos, n = _k.decode_aedat31(buf, pos, w, h, state, out, 0)
                    if n:
                        parts.append(out[:n])
                    if (new_pos == pos and n == 0) or state[_k.P_BAD_AT] >= 0:
                        break
                    pos = new_pos
                if check and state[_k.P_OTHER_PACKETS] > others:  # IMU6 / IMU9 packets?
                    imu = imu_packets31(buf, pos)
                    if len(imu):
                        self._imu_parts.append(imu)
                        self._info.extra["imu_packets"] = (
                            self._info.extra.get("imu_packets", 0) + 1)
                self._count31(state)
                for p in parts:
                    yield sort_if_needed(p)
                if state[_k.P_BAD_AT] >= 0 and check:
                    at = int(state[_k.P_BAD_AT])
                    what = ("malformed packet header" if state[_k.P_BAD_KIND] == 1
                            else f"polarity event outside the {w}x{h} sensor")
                    raise CorruptFileError(str(self.path), base + at, what)
                if state[_k.P_BAD_AT] >= 0:
                    return
                pending = buf[pos:].tobytes()
                base += pos
                if not raw:
                    if pending:
                        raise CorruptFileError(
                            str(self.path), base,
                            f"truncated: last packet incomplete ({len(pending)} bytes left)")
                    return

    def _count31(self, state: np.ndarray) -> None:
        self._info.extra.update({
            "polarity_packets": int(state[_k.P_POLARITY_PACKETS]),
            "other_packets": int(state[_k.P_OTHER_PACKETS]),
            "other_events": int(state[_k.P_OTHER_EVENTS]),
            "invalid_events": int(state[_k.P_INVALID]),
        })


_IMU31_TYPES = {3: 36, 4: 48}  # libcaer IMU6 / IMU9 event type -> event bytes
_IMU31_FIELDS = ["info", "ts", "ax", "ay", "az", "gx", "gy", "gz", "temp"]


def imu_packets31(buf: np.ndarray, stop: int) -> ImuArray:
    """The samples of the complete libcaer IMU6 / IMU9 packets in ``buf[:stop]`` (a walk
    over the packet headers, not the events; called only for buffers with non-polarity
    packets). libcaer's IMU events: uint32 info (bit 0 valid), int32 time stamp, float32
    acceleration x y z (g), angular rate x y z (°/s), temperature (°C)[, magnetometer];
    time = ``ts_overflow << 31 | ts``. Invalid events are skipped."""
    out: list[ImuArray] = []
    pos = 0
    while pos + _k.PACKET_HEADER_BYTES <= stop:
        hdr = buf[pos:pos + _k.PACKET_HEADER_BYTES].view("<i4")
        typ, size, overflow, number = int(hdr[0]) & 0xFFFF, int(hdr[1]), int(hdr[3]), int(hdr[5])
        end = pos + _k.PACKET_HEADER_BYTES + number * size
        if size < 1 or number < 0 or end > stop:
            break  # the event decoder stopped here too (and says why)
        if _IMU31_TYPES.get(typ) == size and number:
            dt = np.dtype({"names": _IMU31_FIELDS, "formats": ["<u4", "<i4"] + ["<f4"] * 7,
                           "offsets": [0, 4, 8, 12, 16, 20, 24, 28, 32], "itemsize": size})
            ev = np.frombuffer(buf[pos + _k.PACKET_HEADER_BYTES:end].tobytes(), dt)
            ev = ev[(ev["info"] & 1) == 1]
            t = (np.int64(overflow) << 31) | (ev["ts"].astype(np.int64) & 0x7FFFFFFF)
            out.append(make_imu_g_dps(t, np.stack([ev["ax"], ev["ay"], ev["az"]], 1),
                                      np.stack([ev["gx"], ev["gy"], ev["gz"]], 1), ev["temp"]))
        pos = end
    return sort_imu(concat_imu(out))


def open_aedat(path: Path, **options: Any) -> JaerFileSource:
    return JaerFileSource(path, **options)


register_reader(FileFormat(
    name="aedat2",
    extensions=(".aedat",),
    description="jAER AEDAT 2.0 (DVS128 / DAVIS addresses) and libcaer AEDAT 3.1",
    sniff=_sniff,
    open=open_aedat,
))

__all__ = ["JaerFileSource", "chip_geometry", "read_jaer_header"]
