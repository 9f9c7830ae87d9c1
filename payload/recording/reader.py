"""Read a payload MCAP log back: config, recording info, batches with truth, JSON channels.

The reader walks the file's top-level records itself (opcode u8 + length u64 + body) instead of
trusting the footer, so a log cut by a crash (``kill -9``, power loss, full disk) still reads:
every chunk that is complete and passes its CRC is yielded, in file order, and then the damage
is reported as :class:`~payload.errors.CorruptFileError` naming the byte offset of the first
bad or missing record (``strict=True``, the default), or stored in ``LogReader.damage``
(``strict=False``). Chunks after the damage are never read: what is yielded is always a prefix
of what was written. :func:`recover` turns a damaged log into a valid one.

A rotated log (``run.mcap``, ``run_001.mcap`` ...) reads as one: give the first file (the
following ones are found by name and checked by their ``uas_payload.segment`` metadata: same
stem, next index, same log id) or the list of files, in order. A part missing from the middle
of the set is damage too: the walk ends where it is, and the damage names it and the parts
after it that were not read.
"""

from __future__ import annotations

import json
import re
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from io import BytesIO
from pathlib import Path
from typing import IO, Any, NamedTuple

import numpy as np
from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, Message, Metadata, Schema
from mcap.stream_reader import breakup_chunk

from payload.errors import CorruptFileError, SourceError
from payload.events import EventBatch, Sensor, empty_events
from payload.imu import ImuArray, concat_imu, imu_from_json, sort_imu, split_imu
from payload.recording import channels as ch
from payload.recording._event_codec import HEADER_SIZE, EventCodecError, decode_batch, decode_header
from payload.records import RecordingInfo, TelemetrySample, TruthSample

MAGIC = b"\x89MCAP0\r\n"
_KNOWN_OPCODES = {int(o) for o in Opcode}
_REC_HEAD = 9  # opcode u8 + length u64


@dataclass
class LogMessage:
    topic: str
    schema_name: str
    encoding: str
    log_time_ns: int
    publish_time_ns: int
    data: bytes
    offset: int  # byte offset of the record (chunk) holding it
    file_index: int = 0  # which file of a rotated log (``LogReader.paths``)


@dataclass
class LogSummary:
    """Counts over the readable part of a log (``payload info``)."""

    messages: dict[str, int] = field(default_factory=dict)
    chunks: int = 0
    events: int = 0
    events_on: int = 0
    t_first_us: int | None = None
    t_last_us: int | None = None
    complete: bool = True
    damage: str | None = None

    @property
    def events_off(self) -> int:
        return self.events - self.events_on


@dataclass(frozen=True)
class _FileStart:
    index: int
    path: Path


class _SegmentMeta(NamedTuple):
    part: int  # which file of the log, 0 for the first
    stem: str
    log_id: str  # "" in logs written before it existed


def _segment_meta(meta: dict[str, dict[str, str]]) -> _SegmentMeta | None:
    seg = meta.get(ch.META_SEGMENT)
    try:
        return (_SegmentMeta(int(seg["index"]), seg["stem"], seg.get("log_id", ""))
                if seg else None)
    except (KeyError, ValueError):
        return None


def rotated_part_of(path: str | Path) -> tuple[int, Path] | None:
    """``(index, first file)`` when ``path`` continues a rotated log (``<stem>_001.mcap``
    ...: its segment index is above 0), else ``None``. Reading the first file reads the
    parts too, so a tool given both must not read the part again.

    :raises CorruptFileError: not a payload log (as :class:`LogReader`).
    """
    p = Path(path)
    seg = _segment_meta(LogReader(p, follow_segments=False).metadata)
    if seg is None or seg[0] == 0:
        return None
    return seg[0], p.with_name(f"{seg[1]}{p.suffix}")


class LogReader:
    """A payload MCAP log. ``strict`` decides what damage does (see the module docstring).

    :param path: one file, or the files of a rotated log in order.
    :param follow_segments: given one file, also read the files that continue it
        (``<stem>_001.mcap`` ...); ``False`` reads exactly that file.
    :raises CorruptFileError: at construction when the file is not MCAP or lacks the payload's
        recording metadata (nothing usable precedes it).
    """

    def __init__(self, path: str | Path | Sequence[str | Path], strict: bool = True,
                 follow_segments: bool = True) -> None:
        given = [Path(path)] if isinstance(path, str | Path) else [Path(p) for p in path]
        if not given:
            raise ValueError("LogReader needs at least one file")
        self.path = given[0]
        self.paths = given
        self._cur_path = self.path
        self._footers = 0
        self.chunks_read = 0  # complete chunks met by the last walk over the records
        self.strict = False  # damage after the metadata is reported by the iterators
        self.damage: CorruptFileError | None = None
        self.complete = False
        self._gap: CorruptFileError | None = None  # a part missing before later ones
        self.metadata = self._read_metadata(self.path)
        cut, self.damage = self.damage, None
        rec_meta = self.metadata.get(ch.META_RECORDING)
        if rec_meta is None and cut is not None:
            # a log cut a few KB in (the config record comes first): the cut is the news,
            # where it is, not "not a payload log" at byte 8
            raise CorruptFileError(cut.path, cut.offset, f"no '{ch.META_RECORDING}' metadata "
                                   f"before the damage: {cut.reason}")
        if rec_meta is None:
            raise CorruptFileError(str(self.path), 8, f"no '{ch.META_RECORDING}' metadata before "
                                   "the first chunk: not a payload log, or cut before it")
        if len(given) == 1 and follow_segments:
            self.paths = self._find_segments(self.path)
        self.strict = strict
        try:  # metadata records carry no CRC: damaged bytes there read as bad values
            self.info = RecordingInfo.from_json(json.loads(rec_meta["info"]))
            self.sensor = Sensor(int(rec_meta["width_px"]), int(rec_meta["height_px"]),
                                 rec_meta.get("sensor_name", self.info.sensor_name))
        except (ValueError, KeyError, TypeError, AttributeError) as exc:
            raise CorruptFileError(str(self.path), 8, f"damaged '{ch.META_RECORDING}' "
                                   f"metadata: {type(exc).__name__}: {exc}") from None
        cfg = self.metadata.get(ch.META_CONFIG, {})
        self.config_toml: str = cfg.get("toml", "")
        self.config_json: str = cfg.get("json", "{}")
        # which software wrote it (empty for logs from before this record existed)
        self.software: dict[str, str] = dict(self.metadata.get(ch.META_SOFTWARE, {}))

    def _read_metadata(self, path: Path) -> dict[str, dict[str, str]]:
        """Metadata records before the first chunk of ``path`` (no damage reported)."""
        meta: dict[str, dict[str, str]] = {}
        for rec in self._file_records(path, stop_at_chunk=True):
            if isinstance(rec, Metadata):
                meta[rec.name] = dict(rec.metadata)
        return meta

    def _find_segments(self, first: Path) -> list[Path]:
        seg = _segment_meta(self.metadata)
        if seg is None:  # a log written before rotation existed
            return [first]
        paths = [first]
        strict, self.strict = self.strict, False
        try:
            index = seg.part
            while True:
                index += 1
                nxt = first.with_name(f"{seg.stem}_{index:03d}{first.suffix}")
                why = self._not_a_part(nxt, seg._replace(part=index))
                if why is not None:
                    break
                paths.append(nxt)
            later = self._later_parts(first, seg, index)
            if later:
                more = later[0].name if len(later) == 1 else (
                    f"{later[0].name}..{later[-1].name} ({len(later)} files)")
                self._gap = CorruptFileError(str(nxt), 0, f"{nxt.name} {why}: {more} of the "
                                             f"same log after it not read")
        finally:
            self.strict = strict
            self.damage = None
        return paths

    def _not_a_part(self, path: Path, want: _SegmentMeta) -> str | None:
        """Why ``path`` is not the part ``want`` of this log (None: it is)."""
        if not path.is_file():
            return "is missing"
        self.damage = None
        try:
            got = _segment_meta(self._read_metadata(path))
        except CorruptFileError as exc:
            return f"is unreadable ({exc.reason})"
        if got is None and self.damage is not None:
            # cut before its segment record (a part holding only the magic): not another
            # log's file, as the text said
            return f"is unreadable ({self.damage.reason})"
        return None if got == want else "belongs to another log"

    def _later_parts(self, first: Path, seg: _SegmentMeta, missing: int) -> list[Path]:
        """Parts of this log numbered past ``missing``, the part the set stopped at: any
        means a hole in the set, not its end."""
        name = re.compile(re.escape(seg.stem) + r"_(\d{3,})" + re.escape(first.suffix))
        found: list[tuple[int, Path]] = []
        try:
            candidates = list(first.parent.iterdir())
        except OSError:
            return []  # the folder is not listable: the set ends as far as we can tell
        for p in candidates:
            m = name.fullmatch(p.name)
            if m is None or int(m.group(1)) <= missing:
                continue
            k = int(m.group(1))
            if self._not_a_part(p, seg._replace(part=k)) is None:
                found.append((k, p))
        return [p for _, p in sorted(found)]

    # ---- raw record walk ------------------------------------------------------------------

    def _corrupt(self, offset: int, reason: str) -> CorruptFileError:
        return CorruptFileError(str(self._cur_path), offset, reason)

    def _top_records(self, stop_at_chunk: bool = False) -> Iterator[Any]:
        """Top-level records of every file in order, each file announced by a ``_FileStart``;
        damage ends the walk (see ``_damaged``), also for the files after it."""
        self._footers = 0
        self.chunks_read = 0
        self.complete = False
        for i, path in enumerate(self.paths):
            yield _FileStart(i, path)
            footers = self._footers
            yield from self._file_records(path, stop_at_chunk)
            if self._footers == footers:  # damaged (or stopped at the first chunk)
                return
        if self._gap is not None:
            self._damaged(self._gap)
            return
        self.complete = self._footers == len(self.paths)

    def _file_records(self, path: Path, stop_at_chunk: bool = False) -> Iterator[Any]:
        """Top-level records of one file; damage ends the walk (see ``_damaged``)."""
        self._cur_path = path
        try:
            fh: IO[bytes] = open(path, "rb")  # noqa: SIM115
        except FileNotFoundError:
            if path == self.paths[0]:  # nothing to read at all: not a damaged log
                raise SourceError(f"{path}: no such file") from None
            raise CorruptFileError(str(path), 0, "the file vanished") from None
        except OSError as exc:
            raise CorruptFileError(str(path), 0, f"cannot open: {exc}") from None
        with fh:
            off = 0
            try:
                size = fh.seek(0, 2)
                fh.seek(0)
                if fh.read(8) != MAGIC:
                    raise self._corrupt(0, "not an MCAP file (bad magic)")
                off = 8
                while True:
                    head = fh.read(_REC_HEAD)
                    if len(head) == 0:
                        self._damaged(self._corrupt(off, "file ends without DataEnd/Footer "
                                                    "records: the writer did not finish "
                                                    "(crash, kill or disk error)"))
                        return
                    if len(head) < _REC_HEAD:
                        self._damaged(self._corrupt(off, "truncated record header"))
                        return
                    opcode = head[0]
                    length = int.from_bytes(head[1:], "little")
                    if opcode not in _KNOWN_OPCODES and opcode < 0x80:
                        self._damaged(self._corrupt(off,
                                                    f"invalid record opcode 0x{opcode:02x}"))
                        return
                    if off + _REC_HEAD + length > size:
                        self._damaged(self._corrupt(off, f"truncated record (opcode "
                                                    f"0x{opcode:02x}): {length} bytes declared, "
                                                    f"{size - off - _REC_HEAD} left"))
                        return
                    if stop_at_chunk and opcode in (Opcode.CHUNK, Opcode.DATA_END):
                        return
                    if opcode in (Opcode.CHUNK, Opcode.METADATA, Opcode.FOOTER, Opcode.SCHEMA,
                                  Opcode.CHANNEL, Opcode.MESSAGE):
                        body = fh.read(length)
                        try:
                            yield self._parse(opcode, body, off)
                        except CorruptFileError as exc:
                            self._damaged(exc)
                            return
                        if opcode == Opcode.FOOTER:
                            # a file cut in its last 8 bytes (a disk that filled on the
                            # final flush) has every record, but strict readers refuse it
                            end = off + _REC_HEAD + length
                            if fh.read(len(MAGIC)) != MAGIC:
                                self._damaged(self._corrupt(end, "file ends without the "
                                                            "closing magic after its Footer "
                                                            "record"))
                                return
                            self._footers += 1
                            return
                    else:  # indexes, statistics, summary: rebuilt by the readers needing them
                        fh.seek(length, 1)
                    off += _REC_HEAD + length
            except OSError as err:
                # a bad sector (EIO) or a card pulled out: damage where the read failed,
                # so that the records before it are read and recovered
                self._damaged(self._corrupt(off, f"cannot read the file here: {err}"))

    def _parse(self, opcode: int, body: bytes, off: int) -> Any:
        stream = ReadDataStream(BytesIO(body))
        try:
            if opcode == Opcode.CHUNK:
                chunk = Chunk.read(stream)
                records = breakup_chunk(chunk, validate_crc=True)
                self.chunks_read += 1
                return _ChunkRecords(off, records)
            if opcode == Opcode.METADATA:
                return Metadata.read(stream)
            if opcode == Opcode.SCHEMA:
                return Schema.read(stream)
            if opcode == Opcode.CHANNEL:
                return Channel.read(stream)
            if opcode == Opcode.MESSAGE:
                return _ChunkRecords(off, [Message.read(stream, len(body))])
            return None  # footer
        except Exception as exc:  # decompression, CRC, short body: all mean "damaged here"
            raise self._corrupt(off, f"unreadable record (opcode 0x{opcode:02x}): "
                                f"{type(exc).__name__}: {exc}") from None

    def _damaged(self, exc: CorruptFileError) -> None:
        self.damage = exc
        if self.strict:
            raise exc

    # ---- messages --------------------------------------------------------------------------

    def iter_messages(self, topics: set[str] | None = None) -> Iterator[LogMessage]:
        """Every message on ``topics`` (all when None) in file order."""
        schemas: dict[int, Schema] = {}
        chans: dict[int, Channel] = {}
        file_index = 0
        for rec in self._top_records():
            if isinstance(rec, _FileStart):  # ids are per file
                schemas, chans, file_index = {}, {}, rec.index
            elif isinstance(rec, Schema):
                schemas[rec.id] = rec
            elif isinstance(rec, Channel):
                chans[rec.id] = rec
            elif isinstance(rec, _ChunkRecords):
                for r in rec.records:
                    if isinstance(r, Schema):
                        schemas[r.id] = r
                    elif isinstance(r, Channel):
                        chans[r.id] = r
                    elif isinstance(r, Message):
                        c = chans.get(r.channel_id)
                        if c is None:
                            self._damaged(self._corrupt(rec.offset, f"message on unknown channel "
                                                        f"{r.channel_id}"))
                            return
                        if topics is None or c.topic in topics:
                            s = schemas.get(c.schema_id)
                            yield LogMessage(c.topic, s.name if s else "", c.message_encoding,
                                             r.log_time, r.publish_time, r.data, rec.offset,
                                             file_index)

    def iter_raw(self) -> Iterator[tuple[Any, ...]]:
        """``(kind, record)`` in file order: ``("metadata", Metadata)``, ``("schema", Schema)``,
        ``("channel", Channel)``, ``("message", Message)`` (for :func:`recover`), and
        ``("file", _FileStart)`` where each file of a rotated log begins (ids restart)."""
        for rec in self._top_records():
            if isinstance(rec, _FileStart):
                yield ("file", rec)
            elif isinstance(rec, _ChunkRecords):
                for r in rec.records:
                    yield (type(r).__name__.lower(), r)
            elif rec is not None:
                yield (type(rec).__name__.lower(), rec)

    def _decode_events(self, m: LogMessage) -> EventBatch:
        try:
            return decode_batch(m.data, self.sensor)
        except EventCodecError as exc:
            raise self._corrupt(m.offset, f"bad {ch.EVENTS_TOPIC} message: {exc}") from None

    def iter_batches(self) -> Iterator[EventBatch]:
        """Event batches as recorded, each with the truth and telemetry written with it.

        Side records left after the last events message (a log without events, or cut just
        after them) come in one final batch without events.
        """
        truth: list[TruthSample] = []
        tel: list[TelemetrySample] = []
        imu: list[ImuArray] = []
        t_end = None
        topics = {ch.EVENTS_TOPIC, ch.TRUTH_TOPIC, ch.TELEMETRY_TOPIC, ch.IMU_TOPIC}
        for m in self.iter_messages(topics):
            if m.topic == ch.TRUTH_TOPIC:
                truth.append(TruthSample.from_json(json.loads(m.data)))
            elif m.topic == ch.TELEMETRY_TOPIC:
                tel.append(TelemetrySample.from_json(json.loads(m.data)))
            elif m.topic == ch.IMU_TOPIC:
                imu.append(imu_from_json(json.loads(m.data)))
            else:
                b = self._decode_events(m)
                t_end = b.t_end_us
                # the /imu record of a package is logged before its events but may hold
                # samples past the first /events message of a package cut for the codec
                here, rest = split_imu(sort_imu(concat_imu(imu)), b.t_end_us)
                imu = [rest] if len(rest) else []
                yield EventBatch(b.events, b.sensor, b.t_begin_us, b.t_end_us,
                                 tuple(truth), tuple(tel), here)
                truth, tel = [], []
        left = sort_imu(concat_imu(imu))
        if truth or tel or len(left):
            ts = [s.t_us for s in truth] + [s.t_us for s in tel] + left["t"].tolist()
            lo = min(ts) if t_end is None else t_end
            yield EventBatch(empty_events(), self.sensor, lo, max(lo, max(ts) + 1),
                             tuple(truth), tuple(tel), left)

    def iter_json(self, topic: str) -> Iterator[tuple[int, Any]]:
        """``(t_us, object)`` of every record on a JSON ``topic``."""
        for m in self.iter_messages({topic}):
            yield m.log_time_ns // 1000, json.loads(m.data)

    def iter_stats(self) -> Iterator[dict[str, Any]]:
        """The ``/stats`` records: ``{"t_us", "wall_time_s", "stages": [snapshot, ...]}``."""
        for _, obj in self.iter_json(ch.STATS_TOPIC):
            yield obj

    def summary(self) -> LogSummary:
        """Message counts per topic, event and ON counts, time span; never raises on damage."""
        strict, self.strict = self.strict, False
        s = LogSummary()
        offsets: set[tuple[int, int]] = set()
        try:
            for m in self.iter_messages():
                s.messages[m.topic] = s.messages.get(m.topic, 0) + 1
                offsets.add((m.file_index, m.offset))
                if m.topic != ch.EVENTS_TOPIC:
                    continue
                try:
                    t_base, _, _, n, _, _ = decode_header(m.data)
                except EventCodecError as exc:
                    self.damage = self._corrupt(m.offset, str(exc))
                    break
                if n == 0:
                    continue
                s.events += n
                pbits = np.frombuffer(m.data, np.uint8, offset=HEADER_SIZE + 8 * n)
                s.events_on += int(np.bitwise_count(pbits).sum())
                dt = np.frombuffer(m.data, "<u4", n, HEADER_SIZE)
                t0, t1 = t_base, t_base + int(dt[-1])
                s.t_first_us = t0 if s.t_first_us is None else min(s.t_first_us, t0)
                s.t_last_us = t1 if s.t_last_us is None else max(s.t_last_us, t1)
        finally:
            self.strict = strict
        s.chunks = len(offsets)
        s.complete = self.complete and self.damage is None
        s.damage = str(self.damage) if self.damage else None
        return s


@dataclass
class _ChunkRecords:
    offset: int
    records: list[Any]

