"""The recorder thread's side of :class:`payload.recording.writer.McapRecorder`: how each
queued item becomes MCAP messages in the current :class:`Segment` (JSON records, events,
truth and telemetry, frames), and rotation to the next file. Only the recorder thread runs
this code; a mixin so that the writer module stays about the queue, the state and the
thread's drain loop."""

from __future__ import annotations

import threading
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import IO, Any

import numpy as np

from payload import _json
from payload.config.schema import FrameFormat, RecorderConfig
from payload.events import EventBatch
from payload.imu import imu_to_json
from payload.recording import channels as ch
from payload.recording import foxglove as fx
from payload.recording._event_codec import encode_array, split_for_codec
from payload.recording._segment import Segment, segment_path
from payload.records import RecordingInfo
from payload.stage import StageStats

_U64_MAX = 2**64 - 1


def log_time_ns(t_us: int) -> int:
    """MCAP log_time (u64 ns) of a stream time; negative times clamp to 0 (the exact time is
    always inside the message too)."""
    return min(max(int(t_us), 0) * 1000, _U64_MAX)


def drop_kind(topic: str) -> str:
    return topic.strip("/").replace("/", "_")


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

    def _write_side(self, batch: EventBatch, wall_ns: int) -> None:
        seg = self._seg
        truth_cid = seg.channel_id(ch.TRUTH_TOPIC)
        origin = (self.info.origin_lat_deg, self.info.origin_lon_deg)
        for s in batch.truth:
            seg.add(truth_cid, log_time_ns(s.t_us), self._dumps(s.to_json()), wall_ns, "truth")
            if origin[0] is not None and origin[1] is not None:
                for fix in fx.truth_fixes(s, origin[0], origin[1]):
                    # not counted when lost: derived from the /truth sample, which is
                    # counted (as the queue's drops count a batch's samples, not their fixes)
                    self._json(ch.TRUTH_LOCATION_TOPIC, ch.LOCATION_FIX_SCHEMA, s.t_us,
                               self._dumps(fix), wall_ns, None)
        tel_cid = seg.channel_id(ch.TELEMETRY_TOPIC)
        for s in batch.telemetry:
            seg.add(tel_cid, log_time_ns(s.t_us), self._dumps(s.to_json()), wall_ns,
                    "telemetry")
        if len(batch.imu):  # one record per package: ~1 kHz samples, not 1 kHz records
            self._json(ch.IMU_TOPIC, ch.IMU_SCHEMA, int(batch.imu["t"][0]),
                       self._dumps(imu_to_json(batch.imu)), wall_ns, "imu", len(batch.imu))

    def _write_batch(self, batch: EventBatch, wall_ns: int) -> int:
        self._write_side(batch, wall_ns)
        if not self.cfg.record_events:
            self._count_drops("not_recorded", {"events": len(batch)})
            return 0
        cid = self._seg.channel_id(ch.EVENTS_TOPIC)
        for part in split_for_codec(batch):
            self._seg.add(cid, log_time_ns(part.t_begin_us), encode_array(part).data, wall_ns,
                          "events", len(part))
        return len(batch)

    def _write_frame(self, t_us: int, image: bytes | np.ndarray, fmt: str,
                     wall_ns: int) -> None:
        if isinstance(image, np.ndarray) and fmt == FrameFormat.RAW.value:
            schema, msg = ch.RAW_IMAGE_SCHEMA, fx.raw_image(t_us, image, ch.CAMERA_FRAME_ID)
        else:
            data = image if isinstance(image, bytes) else fx.encode_image(
                image, fmt, self.cfg.frame_jpeg_quality)
            schema = ch.COMPRESSED_IMAGE_SCHEMA
            msg = fx.compressed_image(t_us, data, fmt, ch.CAMERA_FRAME_ID)
        self._json(ch.FRAME_TOPIC, schema, t_us, self._dumps(msg, compact=False), wall_ns,
                   drop_kind(ch.FRAME_TOPIC))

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
            seg.finish()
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
