"""MCAP recorder: the processing loop hands it batches and JSON records, a thread writes them.

The loop never waits on the disk: every ``write_*`` call puts one item on a bounded queue
(``RecorderConfig.queue_max_items``) and returns. When the queue is full the item is dropped
and counted in ``stats.dropped`` by kind (``queue_full_events`` counts events,
``queue_full_truth`` / ``queue_full_telemetry`` samples, ``queue_full_<topic>`` JSON records).
If the disk fails (``OSError``, e.g. ENOSPC) the recorder stops cleanly: ``state`` becomes
``FAILED``, ``error`` holds the reason, the file is finalised if the OS still lets us, and
later items are counted as ``recorder_failed_*`` drops. Nothing is ever raised into the loop
after construction; construction itself raises :class:`~payload.errors.RecorderError`.
"""

from __future__ import annotations

import io
import json
import queue
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from enum import Enum
from pathlib import Path
from typing import IO, Any

import mcap.writer as _mcap_writer
import zstandard
from mcap.writer import CompressionType, Writer

from payload.config.schema import Compression, RecorderConfig
from payload.errors import RecorderError
from payload.events import EventBatch, Sensor
from payload.recording import channels as ch
from payload.recording._event_codec import encode_batch, split_for_codec
from payload.records import RecordingInfo
from payload.stage import StageStats

_COMPRESSION = {
    Compression.NONE: CompressionType.NONE,
    Compression.LZ4: CompressionType.LZ4,
    Compression.ZSTD: CompressionType.ZSTD,
}
_U64_MAX = 2**64 - 1


class _ZstdAtThreadLevel:
    """Stands in for the ``zstandard`` module inside ``mcap.writer``, whose chunk compression
    always uses the library default (level 3, ~30 Mev/s here): each recorder thread sets its
    own level in ``level.value``; other threads (and other MCAP writers) keep level 3."""

    def __init__(self) -> None:
        self.level = threading.local()

    def compress(self, data: bytes) -> bytes:
        return zstandard.ZstdCompressor(level=getattr(self.level, "value", 3)).compress(data)


_ZSTD = _ZstdAtThreadLevel()
_mcap_writer.zstandard = _ZSTD  # type: ignore[assignment]


class RecorderState(str, Enum):
    OPEN = "open"
    FAILED = "failed"  # the disk refused a write; see ``McapRecorder.error``
    CLOSED = "closed"


def log_time_ns(t_us: int) -> int:
    """MCAP log_time (u64 ns) of a stream time; negative times clamp to 0 (the exact time is
    always inside the message too)."""
    return min(max(int(t_us), 0) * 1000, _U64_MAX)


_STOP = object()


class McapRecorder:
    """Write one flight's log. Use as a context manager or call :meth:`close`.

    :param path: output ``.mcap`` file (parent directories are created).
    :param cfg: the ``[recorder]`` config section.
    :param sensor: sensor geometry (also written as metadata).
    :param info: recording description, written as metadata ``uas_payload.recording``.
    :param config_toml: the resolved config as TOML, stored as metadata ``uas_payload.config``.
    :param config_json: the same as JSON.
    :param block_when_full: wait for room instead of dropping (for offline conversion only;
        never in flight).
    :param _open: test hook, ``path -> binary file object`` used instead of ``open(path, "wb")``
        (the disk-full test injects a file whose ``write`` raises ``OSError(ENOSPC)``).
    """

    name = "recorder"

    def __init__(
        self,
        path: str | Path,
        cfg: RecorderConfig,
        sensor: Sensor,
        info: RecordingInfo,
        config_toml: str = "",
        config_json: str = "{}",
        *,
        block_when_full: bool = False,
        _open: Callable[[Path], IO[bytes]] | None = None,
    ) -> None:
        self.path = Path(path)
        self.cfg = cfg
        self.sensor = sensor
        self.stats = StageStats(self.name)
        self.state = RecorderState.OPEN
        self.error: str | None = None
        self._block = block_when_full
        self._lock = threading.Lock()
        self._last_t_us = 0
        self._closing = False
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            fh: IO[bytes] = _open(self.path) if _open else open(self.path, "wb")  # noqa: SIM115
            # mcap would wrap a raw file in its own buffer, which our flush/close never reach
            self._fh = io.BufferedWriter(fh) if isinstance(fh, io.RawIOBase) else fh
            self._writer = Writer(self._fh, chunk_size=cfg.chunk_size_bytes,
                                  compression=_COMPRESSION[cfg.compression])
            self._writer.start(profile=ch.PROFILE, library=ch.LIBRARY)
            self._writer.add_metadata(ch.META_CONFIG, {"toml": config_toml, "json": config_json})
            self._writer.add_metadata(ch.META_RECORDING, {
                "info": json.dumps(info.to_json()),
                "width_px": str(sensor.width_px),
                "height_px": str(sensor.height_px),
                "sensor_name": sensor.name,
            })
            self._channels: dict[str, int] = {}
            ev_schema = self._writer.register_schema(
                ch.EVENTS_SCHEMA, ch.EVENTS_SCHEMA_ENCODING, ch.EVENTS_SCHEMA_TEXT)
            self._channels[ch.EVENTS_TOPIC] = self._writer.register_channel(
                ch.EVENTS_TOPIC, ch.EVENTS_ENCODING, ev_schema)
            for topic, schema in ((ch.TRUTH_TOPIC, ch.TRUTH_SCHEMA),
                                  (ch.TELEMETRY_TOPIC, ch.TELEMETRY_SCHEMA),
                                  (ch.STATS_TOPIC, ch.STATS_SCHEMA)):
                self._json_channel(topic, schema)
            self._fh.flush()
        except OSError as exc:
            raise RecorderError(f"{self.path}: cannot start the MCAP log: {exc}") from exc
        self._queue: queue.Queue[Any] = queue.Queue(maxsize=cfg.queue_max_items)
        self._thread = threading.Thread(target=self._run, name="mcap-recorder", daemon=True)
        self._thread.start()

    # ---- called from the processing loop -------------------------------------------------

    def write_batch(self, batch: EventBatch) -> None:
        """Queue the batch's events (if ``record_events``), truth and telemetry."""
        n = len(batch)
        with self._lock:
            self.stats.events_in += n
            self._last_t_us = batch.t_end_us
        self._put(("batch", batch, time.time_ns()), self._batch_drops(batch))

    def write_json(self, topic: str, schema_name: str, t_us: int, obj: Any) -> None:
        """Queue one JSON record on ``topic`` (channel created on first use) at stream time
        ``t_us``. ``obj`` is serialised here, so the caller may reuse it afterwards."""
        data = json.dumps(obj, separators=(",", ":")).encode()
        self._put(("json", topic, schema_name, int(t_us), data, time.time_ns()),
                  {f"{topic.strip('/').replace('/', '_')}": 1})

    def write_stats(self, snapshots: Sequence[Mapping[str, Any]], wall_time_s: float,
                    t_us: int | None = None) -> None:
        """Queue one ``/stats`` record: the stages' ``StageStats.snapshot()`` dicts. ``t_us``
        defaults to the end of the last batch written."""
        t = self._last_t_us if t_us is None else int(t_us)
        obj = {"t_us": t, "wall_time_s": float(wall_time_s), "stages": list(snapshots)}
        self.write_json(ch.STATS_TOPIC, ch.STATS_SCHEMA, t, obj)

    def close(self) -> None:
        """Flush everything queued and finalise the file (idempotent; never raises)."""
        if self._closing:
            return
        self._closing = True
        self._queue.put(_STOP)  # blocks only until the thread makes room
        self._thread.join()

    def __enter__(self) -> McapRecorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ---- internals ---------------------------------------------------------------------

    def _batch_drops(self, batch: EventBatch) -> dict[str, int]:
        return {"events": len(batch), "truth": len(batch.truth),
                "telemetry": len(batch.telemetry)}

    def _count_drops(self, prefix: str, kinds: Mapping[str, int]) -> None:
        with self._lock:
            for kind, n in kinds.items():
                self.stats.drop(f"{prefix}_{kind}", n)

    def _put(self, item: tuple[Any, ...], kinds: Mapping[str, int]) -> None:
        if self._closing or self.state is not RecorderState.OPEN:
            state = "closed" if self._closing and self.state is RecorderState.OPEN else self.state.value
            self._count_drops(f"recorder_{state}", kinds)
            return
        try:
            if self._block:
                self._queue.put(item)
            else:
                self._queue.put_nowait(item)
        except queue.Full:
            self._count_drops("queue_full", kinds)
        with self._lock:
            self.stats.gauges["queue_depth"] = float(self._queue.qsize())

    def _json_channel(self, topic: str, schema_name: str) -> int:
        cid = self._channels.get(topic)
        if cid is None:
            sid = self._writer.register_schema(schema_name, ch.JSON_SCHEMA_ENCODING,
                                               ch.json_schema_bytes(schema_name))
            cid = self._writer.register_channel(topic, ch.JSON_ENCODING, sid)
            self._channels[topic] = cid
        return cid

    def _write_batch(self, batch: EventBatch, wall_ns: int) -> int:
        w = self._writer
        for s in batch.truth:
            w.add_message(self._channels[ch.TRUTH_TOPIC], log_time_ns(s.t_us),
                          json.dumps(s.to_json(), separators=(",", ":")).encode(), wall_ns)
        for s in batch.telemetry:
            w.add_message(self._channels[ch.TELEMETRY_TOPIC], log_time_ns(s.t_us),
                          json.dumps(s.to_json(), separators=(",", ":")).encode(), wall_ns)
        if not self.cfg.record_events:
            self._count_drops("not_recorded", {"events": len(batch)})
            return 0
        cid = self._channels[ch.EVENTS_TOPIC]
        for part in split_for_codec(batch):
            w.add_message(cid, log_time_ns(part.t_begin_us), encode_batch(part), wall_ns)
        return len(batch)

    def _handle(self, item: tuple[Any, ...]) -> None:
        t0 = time.perf_counter_ns()
        n_out = 0
        if item[0] == "batch":
            n_out = self._write_batch(item[1], item[2])
        else:
            _, topic, schema_name, t_us, data, wall_ns = item
            self._writer.add_message(self._json_channel(topic, schema_name),
                                     log_time_ns(t_us), data, wall_ns)
        self._fh.flush()  # a kill -9 then loses at most the chunk being built in memory
        with self._lock:
            self.stats.batches += item[0] == "batch"
            self.stats.events_out += n_out
            self.stats.busy_ns += time.perf_counter_ns() - t0
            self.stats.gauges["bytes_written"] = float(self._fh.tell())

    def _drain_as_failed(self, item: tuple[Any, ...]) -> None:
        if item[0] == "batch":
            self._count_drops("recorder_failed", self._batch_drops(item[1]))
        else:
            self._count_drops("recorder_failed", {item[1].strip("/").replace("/", "_"): 1})

    def _fail(self, exc: BaseException) -> None:
        self.error = f"{type(exc).__name__}: {exc}"
        self.state = RecorderState.FAILED
        try:  # finalise if the OS still lets us (it may, once a failed write freed buffers)
            self._writer.finish()
        except Exception:
            pass
        try:
            self._fh.close()
        except Exception:
            pass

    def _run(self) -> None:
        _ZSTD.level.value = self.cfg.zstd_level
        while True:
            item = self._queue.get()
            if item is _STOP:
                break
            if self.state is RecorderState.FAILED:
                self._drain_as_failed(item)
                continue
            try:
                self._handle(item)
            except Exception as exc:  # OSError from the disk, or a bug: never kill the loop
                self._drain_as_failed(item)
                self._fail(exc)
        if self.state is RecorderState.OPEN:
            try:
                self._writer.finish()
                self._fh.close()
                self.state = RecorderState.CLOSED
            except Exception as exc:
                self._fail(exc)
