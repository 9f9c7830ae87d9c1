"""The recorder thread's side of :class:`payload.recording.writer.McapRecorder`: how each
queued item becomes MCAP messages in the current :class:`Segment` (JSON records, events,
truth and telemetry, frames), and rotation to the next file. Only the recorder thread runs
this code; a mixin so that the writer module stays about the queue, the state and the
thread's drain loop.

A record whose encoding fails (a value JSON refuses, such as a numpy int64 or a set in a
truth or telemetry sample; an image the encoder refuses) is dropped and counted as
``encode_error_<kind>``, with one warning per channel: it is encoded in full before any byte
of it goes to mcap's writer, so the chunk holds no part of it and the log goes on. Only a
failure inside the writer or the file stops the log (the recorder's disk-error path). The
records the processing loop encodes itself (``write_json``, ``write_stats``) are dropped and
counted alike, on its thread (``_encode_failed``), and never queued.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import IO, Any, TypeVar

import numpy as np

from payload import _json
from payload.config.schema import FrameFormat, RecorderConfig
from payload.events import EventBatch
from payload.imu import imu_to_json
from payload.recording import channels as ch
from payload.recording import foxglove as fx
from payload.recording._event_codec import encode_array, split_for_codec
from payload.recording._segment import Segment, segment_path
from payload.records import RecordingInfo, TelemetrySample, TruthSample
from payload.stage import StageStats

_U64_MAX = 2**64 - 1
_log = logging.getLogger("payload.recording")
_T = TypeVar("_T")


def log_time_ns(t_us: int) -> int:
    """MCAP log_time (u64 ns) of a stream time; negative times clamp to 0 (the exact time is
    always inside the message too)."""
    return min(max(int(t_us), 0) * 1000, _U64_MAX)


def drop_kind(topic: str) -> str:
    return topic.strip("/").replace("/", "_")


def _events_data(part: EventBatch) -> memoryview:
    return encode_array(part).data


class ItemWriter:
    """Writes queue items into the log's current segment (recorder thread only)."""

    path: Path
    cfg: RecorderConfig
    info: RecordingInfo
    paths: list[Path]
    last_invalid: str | None
    _seg: Segment
    _writing: Path  # the file being opened or written: the one a disk error names
    _log_id: str  # the same in every file of the log (``uas_payload.segment``)
    _metadata: dict[str, dict[str, str]]
    _opener: Callable[[Path], IO[bytes]] | None
    _bytes_done: int
    rotate_bytes: int  # the config's, or lower below the filesystem's file-size limit
    _lock: threading.Lock
    stats: StageStats
    _count_drops: Callable[[str, Mapping[str, int]], None]
    """counts dropped items by kind under a prefix (the writer's method, which holds the
    stats lock)."""
    _encode_warned: set[str]  # channels whose encoding failure was logged (once each)
    _item_dropped: dict[str, int]  # records of the current queue item dropped at encoding
    _synced_at_s: float  # monotonic time the last sync ended

    def _encoded(self, topic: str, n: int, encode: Callable[..., _T], *args: Any) -> _T | None:
        """``encode(*args)``, or None when it raises: the record (``n`` items of ``topic``'s
        kind) is dropped as ``encode_error_<kind>``, text in ``last_invalid``, one warning
        per channel. Nothing of it reached mcap's writer, so the log goes on. Recorder
        thread only: the drop is also one of the current queue item's."""
        try:
            return encode(*args)
        except Exception as exc:  # any bad value of one record: never the whole log
            kind = drop_kind(topic)
            self._item_dropped[kind] = self._item_dropped.get(kind, 0) + n
            self._encode_failed(topic, n, exc)
            return None

    def _encode_failed(self, topic: str, n: int, exc: Exception) -> None:
        """Count a record (``n`` items of ``topic``'s kind) that could not be encoded as
        ``encode_error_<kind>``, text in ``last_invalid``; warn once per channel. Any
        thread: the processing loop encodes ``write_json``'s records itself."""
        kind = drop_kind(topic)
        self.last_invalid = f"{topic}: {type(exc).__name__}: {exc}"
        self._count_drops("encode_error", {kind: n})
        with self._lock:  # the loop and the recorder thread may fail on one channel at once
            first = topic not in self._encode_warned
            self._encode_warned.add(topic)
        if first:
            _log.warning("%s: a record that cannot be encoded is dropped (%s: %s); "
                         "later ones on this channel are counted as encode_error_%s",
                         topic, type(exc).__name__, exc, kind)

    def _sync(self, seg: Segment) -> None:
        """fdatasync ``seg``'s file, counted in the gauges ``fsyncs``, ``fsync_ms_total`` and
        ``fsync_ms_max`` (the cost, in the log's /stats). Raises ``OSError`` as a write."""
        t0 = time.perf_counter()
        seg.sync()
        self._count_sync((time.perf_counter() - t0) * 1e3)
        self._synced_at_s = time.monotonic()

    def _count_sync(self, ms: float) -> None:
        """One sync of ``ms`` milliseconds in the gauges (from either thread)."""
        with self._lock:
            g = self.stats.gauges
            g["fsyncs"] = g.get("fsyncs", 0.0) + 1
            g["fsync_ms_total"] = round(g.get("fsync_ms_total", 0.0) + ms, 3)
            g["fsync_ms_max"] = round(max(g.get("fsync_ms_max", 0.0), ms), 3)

    def _finish(self, seg: Segment) -> None:
        """Finish ``seg``'s file, synced before it is closed unless syncing is off."""
        seg.finish(self._sync if self.cfg.fsync_period_s > 0 else None)

    def _dumps(self, obj: Any, compact: bool = True) -> bytes:
        """JSON bytes of a record; NaN / infinity written as null and counted in the gauge
        ``json_nonfinite_nulled`` (see :mod:`payload._json`). Any thread."""
        data, n = _json.dumps(obj, compact)
        if n:
            with self._lock:
                g = self.stats.gauges
                g["json_nonfinite_nulled"] = g.get("json_nonfinite_nulled", 0) + n
        return data

    def _open_segment(self, index: int) -> Segment:
        # named before it opens: a file that fails to open is the one the error must name
        self._writing = segment_path(self.path, index)
        seg = Segment(self.path, index, self.cfg, self._metadata, self._opener, self._log_id)
        self.paths.append(seg.path)
        return seg

    def _json(self, topic: str, schema_name: str, t_us: int, data: bytes, wall_ns: int,
              kind: str | None, n: int = 1) -> None:
        """One JSON record, counted as ``n`` items of drop ``kind`` should it be lost."""
        cid = self._seg.json_channel(topic, schema_name)
        if cid is None:
            self._count_drops("schema_conflict", {drop_kind(topic): 1})
            return
        self._seg.add(cid, log_time_ns(t_us), data, wall_ns, kind, n)

    def _sample_json(self, sample: TruthSample | TelemetrySample) -> bytes:
        return self._dumps(sample.to_json())

    def _fixes_json(self, sample: TruthSample, lat0_deg: float, lon0_deg: float) -> list[bytes]:
        return [self._dumps(f) for f in fx.truth_fixes(sample, lat0_deg, lon0_deg)]

    def _imu_json(self, imu: np.ndarray) -> bytes:
        return self._dumps(imu_to_json(imu))

    def _write_side(self, batch: EventBatch, wall_ns: int) -> None:
        seg = self._seg
        truth_cid = seg.channel_id(ch.TRUTH_TOPIC)
        lat0, lon0 = self.info.origin_lat_deg, self.info.origin_lon_deg
        for s in batch.truth:
            data = self._encoded(ch.TRUTH_TOPIC, 1, self._sample_json, s)
            if data is None:
                continue  # its map fixes go with it: they show the same sample
            seg.add(truth_cid, log_time_ns(s.t_us), data, wall_ns, "truth")
            if lat0 is not None and lon0 is not None:
                fixes = self._encoded(ch.TRUTH_LOCATION_TOPIC, 1, self._fixes_json, s, lat0,
                                      lon0)
                for fix in fixes or ():
                    # not counted when lost: derived from the /truth sample, which is
                    # counted (as the queue's drops count a batch's samples, not their fixes)
                    self._json(ch.TRUTH_LOCATION_TOPIC, ch.LOCATION_FIX_SCHEMA, s.t_us,
                               fix, wall_ns, None)
        tel_cid = seg.channel_id(ch.TELEMETRY_TOPIC)
        for s in batch.telemetry:
            data = self._encoded(ch.TELEMETRY_TOPIC, 1, self._sample_json, s)
            if data is not None:
                seg.add(tel_cid, log_time_ns(s.t_us), data, wall_ns, "telemetry")
        if len(batch.imu):  # one record per package: ~1 kHz samples, not 1 kHz records
            data = self._encoded(ch.IMU_TOPIC, len(batch.imu), self._imu_json, batch.imu)
            if data is not None:
                self._json(ch.IMU_TOPIC, ch.IMU_SCHEMA, int(batch.imu["t"][0]), data,
                           wall_ns, "imu", len(batch.imu))

    def _write_batch(self, batch: EventBatch, wall_ns: int) -> int:
        self._write_side(batch, wall_ns)
        if not self.cfg.record_events:
            self._count_drops("not_recorded", {"events": len(batch)})
            return 0
        cid = self._seg.channel_id(ch.EVENTS_TOPIC)
        written = 0
        for part in split_for_codec(batch):
            data = self._encoded(ch.EVENTS_TOPIC, len(part), _events_data, part)
            if data is not None:
                self._seg.add(cid, log_time_ns(part.t_begin_us), data, wall_ns, "events",
                              len(part))
                written += len(part)
        return written

    def _write_frame(self, t_us: int, image: bytes | np.ndarray, fmt: str,
                     wall_ns: int) -> None:
        raw = isinstance(image, np.ndarray) and fmt == FrameFormat.RAW.value

        def encode() -> bytes:
            if isinstance(image, np.ndarray) and raw:
                msg = fx.raw_image(t_us, image, ch.CAMERA_FRAME_ID)
            else:
                data = image if isinstance(image, bytes) else fx.encode_image(
                    image, fmt, self.cfg.frame_jpeg_quality)
                msg = fx.compressed_image(t_us, data, fmt, ch.CAMERA_FRAME_ID)
            return self._dumps(msg, compact=False)

        data = self._encoded(ch.FRAME_TOPIC, 1, encode)
        if data is not None:
            schema = ch.RAW_IMAGE_SCHEMA if raw else ch.COMPRESSED_IMAGE_SCHEMA
            self._json(ch.FRAME_TOPIC, schema, t_us, data, wall_ns, drop_kind(ch.FRAME_TOPIC))

    @staticmethod
    def _item_time_us(item: tuple[Any, ...]) -> int:
        if item[0] == "batch":
            return int(item[1].t_begin_us)
        return int(item[1] if item[0] == "frame" else item[3])

    def _maybe_rotate(self, t_us: int) -> None:
        seg, cfg = self._seg, self.cfg
        if seg.t_first_us is None:
            seg.t_first_us = t_us
            return
        by_size = self.rotate_bytes > 0 and seg.bytes_on_disk() >= self.rotate_bytes
        by_time = cfg.rotate_s > 0 and t_us - seg.t_first_us >= cfg.rotate_s * 1e6
        if by_size or by_time:
            self._bytes_done += seg.bytes_on_disk()  # the summary adds a few kB more
            self._finish(seg)  # synced: whole on the disk before the next file starts
            self._seg = self._open_segment(seg.index + 1)
            self._seg.t_first_us = t_us

    def _handle(self, item: tuple[Any, ...]) -> int:
        """Write one item; returns the events it wrote."""
        self._maybe_rotate(self._item_time_us(item))
        if item[0] == "batch":
            return self._write_batch(item[1], item[2])
        if item[0] == "frame":
            self._write_frame(item[1], item[2], item[3], item[4])
        elif item[0] == "json_later":
            self._json_later(*item[1:])
        else:
            _, topic, schema_name, t_us, data, wall_ns = item
            self._json(topic, schema_name, t_us, data, wall_ns, drop_kind(topic))
        return 0

    def _json_later(self, topic: str, schema_name: str, t_us: int, obj: Any,
                    wall_ns: int) -> None:
        try:
            data = self._dumps(obj() if callable(obj) else obj)
        except Exception as exc:  # a caller's bad object must not stop the log
            self.last_invalid = f"{topic}: {type(exc).__name__}: {exc}"
            self._count_drops("invalid", {drop_kind(topic): 1})
            return
        self._json(topic, schema_name, t_us, data, wall_ns, drop_kind(topic))
