"""Text event files: one event per line, ``t x y p`` (RPG / ESIM ``events.txt`` style).

Columns are blank- or comma-separated. The column order is ``t x y p`` unless a header
names it: a comment line (``# x y t p``) or a first line of names (``timestamp,x,y,polarity``)
is recognised. Timestamps with a decimal point or exponent are seconds, integers are
microseconds (override with ``time_unit="s" | "ms" | "us" | "ns"``). Polarity may be 0/1 or
-1/+1. ``#`` / ``%`` lines are comments; ``# width 346 height 260`` (or ``width=346``) in a
comment gives the sensor size, else ``width=``/``height=`` options, else the smallest known
sensor holding every event (one extra pass over the file; a file with no event to size one
on, empty or damaged at its first, is refused at open).

The file is read in blocks and parsed by a compiled kernel (no per-line Python). A
malformed line, or an event outside the sensor (the header's or the options'), raises
:class:`~payload.errors.CorruptFileError` with ``unit="line"`` and the 1-based line number,
after every event of the lines before it has been yielded.
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any

import numpy as np

from payload.errors import CorruptFileError, SourceError
from payload.events import EventArray, EventBatch, Sensor, empty_events
from payload.records import RecordingInfo
from payload.sources.file_base import FileSource
from payload.sources.formats import _text_kernels as K
from payload.sources.formats._geometry import infer_sensor
from payload.sources.registry import FileFormat, FileWriter, register_reader, register_writer

BLOCK_BYTES = 4 * 1024 * 1024
_HEADER_BYTES = 64 * 1024

_NAMES = {
    "t": K.ROLE_T, "ts": K.ROLE_T, "time": K.ROLE_T, "timestamp": K.ROLE_T, "t_us": K.ROLE_T,
    "t_s": K.ROLE_T, "t_ns": K.ROLE_T, "t_ms": K.ROLE_T,
    "x": K.ROLE_X, "y": K.ROLE_Y,
    "p": K.ROLE_P, "pol": K.ROLE_P, "polarity": K.ROLE_P,
}
_UNIT_DEC = {"s": 6, "ms": 3, "us": 0, "ns": -3}
_UNIT_FROM_NAME = {"t_s": "s", "t_ms": "ms", "t_us": "us", "t_ns": "ns"}
_ERRORS = {
    K.ERR_SYNTAX: "not a number",
    K.ERR_FEW_COLUMNS: "too few columns",
    K.ERR_MANY_COLUMNS: "too many columns",
    K.ERR_NOT_INTEGER: "pixel coordinate or polarity is not an integer",
    K.ERR_RANGE: "value out of range (x, y in [0, 32767], polarity in {-1, 0, 1})",
    K.ERR_BACKWARDS: "timestamp smaller than the previous line's",
}
_SIZE_RE = re.compile(rb"width\s*[=:]?\s*(\d+)[\s,;]+height\s*[=:]?\s*(\d+)", re.IGNORECASE)
_NUM_RE = re.compile(rb"^[\s,]*[-+]?[0-9.]")


class _Layout:
    """What the header says: column roles, time unit, sensor size, lines to skip."""

    def __init__(self) -> None:
        self.roles: list[int] = [K.ROLE_T, K.ROLE_X, K.ROLE_Y, K.ROLE_P]
        self.unit: str | None = None
        self.size: tuple[int, int] | None = None
        self.size_line = 0  # 1-based line of the size comment
        self.skip_bytes = 0  # a bare names line at the top is skipped
        self.skip_lines = 0


def _names_to_roles(tokens: list[str]) -> list[int] | None:
    roles = [_NAMES.get(tok.lower(), K.ROLE_IGNORE) for tok in tokens]
    if sorted(r for r in roles if r != K.ROLE_IGNORE) != [0, 1, 2, 3]:
        return None
    return roles


def _read_layout(head: bytes) -> _Layout:
    lay = _Layout()
    pos = 0
    for idx, raw in enumerate(head.split(b"\n")[:-1]):  # the last piece may be a partial line
        line = raw.strip()
        is_comment = line.startswith((b"#", b"%"))
        if line and not is_comment and _NUM_RE.match(line):
            break  # first data line
        if line and not is_comment:
            tokens = re.split(r"[\s,]+", line.decode("utf-8", "replace").strip())
            roles = _names_to_roles(tokens)
            if roles is None or lay.skip_lines:
                break  # garbage; the kernel will report it with its line number
            lay.roles = roles
            lay.unit = lay.unit or _unit_from_names(tokens)
            lay.skip_lines = idx + 1
            lay.skip_bytes = pos + len(raw) + 1
        elif is_comment:
            m = _SIZE_RE.search(line)
            if m:
                lay.size = (int(m.group(1)), int(m.group(2)))
                lay.size_line = idx + 1
            tokens = re.split(r"[\s,]+", line.lstrip(b"#%").decode("utf-8", "replace").strip())
            roles = _names_to_roles(tokens)
            if roles is not None:
                lay.roles = roles
                lay.unit = lay.unit or _unit_from_names(tokens)
        pos += len(raw) + 1
    return lay


def _unit_from_names(tokens: list[str]) -> str | None:
    for tok in tokens:
        if tok.lower() in _UNIT_FROM_NAME:
            return _UNIT_FROM_NAME[tok.lower()]
    return None


def _guess_unit(head: bytes, roles: list[int], skip_bytes: int) -> str:
    """Seconds if the first data line's time token has a '.' or exponent, else µs."""
    for raw in head[skip_bytes:].split(b"\n"):
        line = raw.strip()
        if not line or line.startswith((b"#", b"%")):
            continue
        tokens = re.split(rb"[\s,]+", line)
        it = roles.index(K.ROLE_T)
        if it < len(tokens) and any(c in tokens[it] for c in (b".", b"e", b"E")):
            return "s"
        return "us"
    return "us"


class TextSource(FileSource):
    """Reader for ``t x y p`` text files (see the module docstring)."""

    format_name = "text"

    def __init__(
        self,
        path: str | Path,
        time_unit: str = "auto",
        width: int | None = None,
        height: int | None = None,
        block_bytes: int = BLOCK_BYTES,
    ) -> None:
        super().__init__(path)
        if time_unit not in ("auto", *_UNIT_DEC):
            raise SourceError(f"{path}: time_unit must be auto, s, ms, us or ns, got {time_unit!r}")
        with self.path.open("rb") as fh:
            head = fh.read(_HEADER_BYTES)
        self._layout = _read_layout(head)
        unit = time_unit if time_unit != "auto" else (
            self._layout.unit or _guess_unit(head, self._layout.roles, self._layout.skip_bytes))
        self.time_unit = unit
        self._block_bytes = block_bytes
        n_cols = len(self._layout.roles)
        self._roles = np.asarray(self._layout.roles, dtype=np.int64)
        self._dec = np.asarray(
            [_UNIT_DEC[unit] if r == K.ROLE_T else 0 for r in self._layout.roles], dtype=np.int64)
        self._exact = np.asarray(
            [r in (K.ROLE_X, K.ROLE_Y, K.ROLE_P) for r in self._layout.roles], dtype=np.uint8)
        del n_cols
        self._bounds: tuple[int, int] | None = None  # the sensor events must fit, once known
        if width is not None and height is not None:
            sensor = Sensor(width, height)
        elif self._layout.size is not None:
            try:
                sensor = Sensor(*self._layout.size)
            except ValueError as exc:
                raise CorruptFileError(str(self.path), self._layout.size_line,
                                       f"header sensor size: {exc}", unit="line") from None
        else:
            sensor = self._scan_sensor()
        self._sensor = sensor
        self._bounds = (sensor.width_px, sensor.height_px)
        self._info = RecordingInfo(
            source_kind="file", sensor_name=sensor.name, width_px=sensor.width_px,
            height_px=sensor.height_px,
            extra={"format": "text", "time_unit": unit, "path": str(self.path)},
        )
        self._load_sidecar()

    def _scan_sensor(self) -> Sensor:
        max_x = max_y = -1
        try:
            for chunk in self._chunks():
                if len(chunk):
                    max_x = max(max_x, int(chunk["x"].max()))
                    max_y = max(max_y, int(chunk["y"].max()))
        except CorruptFileError:
            if max_x < 0:  # damaged before its first event: nothing to size a sensor on
                raise
            # else reported when the events are read
        if max_x < 0:
            # nothing to size a sensor on: the smallest known sensor holding "no event" was
            # the 34x34 N-MNIST crop, and a header-only .csv was described as one
            raise SourceError(f"{self.path}: no events in this text file (only comments or "
                              "a header), and no '# width W height H' line for its sensor")
        return infer_sensor(max_x, max_y)

    def _first_outside(self, ev: EventArray) -> int | None:
        if self._bounds is None or not len(ev):
            return None
        w, h = self._bounds
        bad = np.flatnonzero((ev["x"] >= w) | (ev["y"] >= h))  # >= 0: the parser checks it
        return int(bad[0]) if len(bad) else None

    def _chunks(self) -> Iterator[EventArray]:
        line_no = self._layout.skip_lines  # lines before the current block
        file_off = self._layout.skip_bytes
        prev_t = np.iinfo(np.int64).min
        carry = b""
        with self.path.open("rb") as fh:
            fh.seek(file_off)
            while True:
                data = fh.read(self._block_bytes)
                eof = not data
                block = carry + data
                if not block:
                    return
                cut = len(block) if eof else block.rfind(b"\n") + 1
                if cut == 0:  # a line longer than a block: read more
                    carry = block
                    continue
                carry = block[cut:]
                buf = np.frombuffer(block, dtype=np.uint8, count=cut)
                n_max = int(np.count_nonzero(buf == 10)) + 1
                out = empty_events(n_max)
                # the kernel writes straight into the strided field views
                n_ev, n_lines, err, err_byte, prev_t = K.parse_text_block(
                    buf, self._roles, self._dec, self._exact, prev_t,
                    out["t"], out["x"], out["y"], out["p"])
                out = out[:n_ev]
                outside = self._first_outside(out)
                if outside is not None:
                    # an event the header's (or the caller's) sensor cannot hold: damage at
                    # its line, as a malformed line is (downstream maps are sized by it)
                    if outside:
                        yield out[:outside]
                    w, h = self._bounds or (0, 0)
                    raise CorruptFileError(
                        str(self.path), line_no + _data_line(buf, outside) + 1,
                        f"event at ({int(out['x'][outside])}, {int(out['y'][outside])}) is "
                        f"outside the {w}x{h} sensor", unit="line")
                if n_ev:
                    yield out
                if err != K.ERR_NONE:
                    bad = bytes(buf[err_byte : err_byte + 60]).split(b"\n")[0]
                    raise CorruptFileError(
                        str(self.path), line_no + n_lines + 1,
                        f"{_ERRORS[err]} (byte {file_off + err_byte}: {bad!r})", unit="line")
                line_no += n_lines
                file_off += cut
                if eof:
                    return


def _data_line(buf: np.ndarray, k: int) -> int:
    """0-based line in ``buf`` of its ``k``-th data line (the parser's rule: a line is data
    unless, after blanks, it is empty or starts with ``#`` or ``%``)."""
    n = len(buf)
    starts = np.concatenate(([0], np.flatnonzero(buf == 10) + 1))
    starts = starts[starts < n]
    solid = np.flatnonzero((buf != 32) & (buf != 9) & (buf != 13))
    j = np.searchsorted(solid, starts)
    first = np.full(len(starts), 10, dtype=np.uint8)  # a line of blanks to the end: empty
    has = j < len(solid)
    first[has] = buf[solid[j[has]]]
    data = (first != 10) & (first != 35) & (first != 37)
    return int(np.flatnonzero(data)[k])


def _sniff(head: bytes, path: Path) -> bool:
    """Plain ASCII whose first data line has four or more numbers."""
    if not head or b"\x00" in head:
        return False
    try:
        text = head.decode("ascii")
    except UnicodeDecodeError:
        return False
    lay = _read_layout(head)
    for line in text[lay.skip_bytes :].splitlines()[:3]:
        s = line.strip()
        if not s or s[0] in "#%":
            continue
        tokens = re.split(r"[\s,]+", s)
        if len(tokens) < 4:
            return False
        try:
            [float(tok) for tok in tokens]
        except ValueError:
            return False
        return True
    return False


def _open(path: Path, **options: Any) -> TextSource:
    return TextSource(path, **options)


def write_text(path: Path, batches: Iterable[EventBatch], sensor: Sensor,
               info: RecordingInfo) -> int:
    """Write ``t_us x y p`` lines with a header naming the columns and the sensor size."""
    n = 0
    with Path(path).open("wb") as fh:
        fh.write(
            f"# uas_payload text events v1\n# width {sensor.width_px} height {sensor.height_px}\n"
            f"# sensor {sensor.name}\n# t_us x y p\n".encode())
        for batch in batches:
            ev = batch.events
            if not len(ev):
                continue
            buf = np.empty(K.MAX_LINE_BYTES * len(ev), dtype=np.uint8)
            nb = K.format_text_block(
                np.ascontiguousarray(ev["t"]), np.ascontiguousarray(ev["x"]),
                np.ascontiguousarray(ev["y"]), np.ascontiguousarray(ev["p"]), buf)
            fh.write(buf[:nb].tobytes())
            n += len(ev)
    return n


register_reader(FileFormat(
    name="text", extensions=(".txt", ".csv", ".events"),
    description="text lines 't x y p' (seconds or µs; header may reorder columns)",
    sniff=_sniff, open=_open,
))
register_writer(FileWriter(name="text", extensions=(".txt",), write=write_text))
