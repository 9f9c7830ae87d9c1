"""N-MNIST / N-Caltech101 ``.bin`` files (Orchard et al. 2015): 40-bit records, no header.

Each 5-byte record holds x (8 bit), y (8 bit), polarity (1 bit) and a 23-bit µs timestamp;
records with y == 240 mark a timestamp overflow (+2**13 µs). The sensor is 34x34 for
N-MNIST; files with larger coordinates (N-Caltech101) get the smallest known sensor that
holds them (the file is scanned once at open: it is small).

A file whose length is not a multiple of 5 is truncated; a timestamp that goes backwards,
or an event outside a sensor given as ``width``/``height``, is damage. Each raises
:class:`~payload.errors.CorruptFileError` with the byte offset of the bad record, after
every event before it.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from payload.errors import CorruptFileError
from payload.events import EventArray, Sensor, empty_events
from payload.records import RecordingInfo
from payload.sources.file_base import FileSource
from payload.sources.formats import _nmnist_kernels as K
from payload.sources.formats._geometry import infer_sensor
from payload.sources.registry import FileFormat, register_reader

RECORD_BYTES = 5
BLOCK_RECORDS = 1 << 20


class NmnistSource(FileSource):
    """Reader for N-MNIST-style ``.bin`` files."""

    format_name = "nmnist"

    def __init__(self, path: str | Path, width: int | None = None, height: int | None = None,
                 block_records: int = BLOCK_RECORDS) -> None:
        super().__init__(path)
        self._block = block_records
        raw = np.fromfile(self.path, dtype=np.uint8)
        n_rec = raw.shape[0] // RECORD_BYTES
        recs = raw[: n_rec * RECORD_BYTES].reshape(n_rec, RECORD_BYTES)
        is_ev = recs[:, 1] != K.OVERFLOW_Y
        if width is not None and height is not None:
            sensor = Sensor(width, height)
        elif is_ev.any():
            sensor = infer_sensor(int(recs[is_ev, 0].max()), int(recs[is_ev, 1].max()))
        else:
            sensor = Sensor(34, 34, "N-MNIST (ATIS crop)")
        self._sensor = sensor
        self._info = RecordingInfo(
            source_kind="file", sensor_name=sensor.name, width_px=sensor.width_px,
            height_px=sensor.height_px,
            extra={"format": "nmnist", "path": str(self.path), "records": n_rec},
        )
        self._load_sidecar()

    def _chunks(self) -> Iterator[EventArray]:
        raw = np.fromfile(self.path, dtype=np.uint8)
        size = raw.shape[0]
        n_rec = size // RECORD_BYTES
        t_off = 0
        prev_t = -1
        w, h = self._sensor.width_px, self._sensor.height_px
        for r0 in range(0, n_rec, self._block):
            r1 = min(n_rec, r0 + self._block)
            out = empty_events(r1 - r0)
            block = raw[r0 * RECORD_BYTES : r1 * RECORD_BYTES]
            k, used, t_off, prev_t = K.decode_nmnist(
                block, t_off, prev_t, out["t"], out["x"], out["y"], out["p"])
            outside = np.flatnonzero((out["x"][:k] >= w) | (out["y"][:k] >= h))
            if len(outside):  # only with a given sensor: an inferred one holds every event
                j = int(outside[0])
                if j:
                    yield out[:j]
                rec = int(np.flatnonzero(block[1::RECORD_BYTES] != K.OVERFLOW_Y)[j])
                raise CorruptFileError(
                    str(self.path), (r0 + rec) * RECORD_BYTES,
                    f"event at ({int(out['x'][j])}, {int(out['y'][j])}) is outside the "
                    f"{w}x{h} sensor")
            if k:
                yield out[:k]
            if used < r1 - r0:
                off = (r0 + used) * RECORD_BYTES
                raise CorruptFileError(str(self.path), off,
                                       f"timestamp goes backwards (previous event at {prev_t} µs)")
        if size % RECORD_BYTES:
            raise CorruptFileError(
                str(self.path), n_rec * RECORD_BYTES,
                f"truncated record: {size % RECORD_BYTES} trailing bytes of a {RECORD_BYTES}-byte record")


def _sniff(head: bytes, path: Path) -> bool:
    return False  # no magic number: chosen by extension only


def _open(path: Path, **options: Any) -> NmnistSource:
    return NmnistSource(path, **options)


register_reader(FileFormat(
    name="nmnist", extensions=(".bin",),
    description="N-MNIST / N-Caltech101 40-bit binary records",
    sniff=_sniff, open=_open,
))
