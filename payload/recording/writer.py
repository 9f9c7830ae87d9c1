"""MCAP recorder: the processing loop hands it batches and JSON records, a thread writes them.

The loop never waits on the disk: every ``write_*`` call puts one item on a bounded queue
(``RecorderConfig.queue_max_items``) and returns. When the queue is full the item is dropped
and counted in ``stats.dropped`` by kind (``queue_full_events`` counts events,
``queue_full_truth`` / ``queue_full_telemetry`` samples, ``queue_full_<topic>`` JSON records).
If the disk fails (``OSError``, e.g. ENOSPC) the recorder stops cleanly: ``state`` becomes
``FAILED``, ``error`` holds the reason and the file, the file is left unfinalised (readers
report the damage, ``payload recover`` keeps its whole chunks), and what did not reach a whole
chunk on disk is counted as ``recorder_failed_*`` drops (and taken out of ``events_out``), as
is every later item. A failed sync (below) takes the same path. A record that cannot be
encoded (a value JSON refuses), on the writer thread or in ``write_json`` / ``write_stats``
on the loop's, is not a disk error: it is dropped and counted as ``encode_error_<kind>`` and
the log goes on (``_items``). Nothing is ever raised into the loop after construction for
what a record holds (only a call that breaks its documented contract raises: ``write_frame``
given an image of the wrong dtype or shape); construction itself raises
:class:`~payload.errors.RecorderError`.

The run loop learns of a failure by polling: ``recorder.failed`` (bool) and
``recorder.error`` (text) at any time, or ``recorder.poll_failure()`` once per package, which
returns the error text exactly once so the loop raises one PAYLOAD_DEGRADED alert.

The writer thread takes everything queued at once, then sleeps ``drain_period_s`` (20 ms)
before looking again: a put then finds no waiting thread to wake (a hand-off and a GIL switch
per record cost the loop more than the record), and one flush serves the whole drain. It
closes the chunk being built at least every ``flush_period_s`` (wall time, also when no item
arrives), so a ``kill -9`` loses at most that much plus the queue. A power cut also loses
what the kernel had not written back yet (up to ~30 s by Linux's defaults): at least every
``fsync_period_s`` while records come, the thread writes the chunk being built and has a
syncer thread of the recorder fdatasync the file while it goes on writing (one sync at a
time), and it syncs each file itself as it finishes it (rotation, close, after a running
sync ended); the gauges ``fsyncs``, ``fsync_ms_total`` and ``fsync_ms_max`` show the cost. With
``rotate_bytes`` / ``rotate_s`` it finishes the current file and continues in
``<stem>_001.mcap``, ``<stem>_002.mcap`` ... (``paths`` lists them), each a complete log.
On a filesystem with a file-size limit (FAT32: 4 GiB) or under ``ulimit -f`` it rotates
below that limit even when ``rotate_bytes`` is off (``size_limit``, ``rotate_bytes``), instead
of failing at the limit for the rest of the flight (``_fs_limits``).
"""

from __future__ import annotations

import json
import queue
import secrets
import threading
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from enum import Enum
from pathlib import Path
from typing import IO, Any

import mcap.writer as _mcap_writer
import numpy as np
import zstandard

from payload._version import software
from payload.config.schema import RecorderConfig
from payload.errors import RecorderError
from payload.events import EventBatch, Sensor
from payload.recording import channels as ch
from payload.recording import foxglove as fx
from payload.recording._fs_limits import SizeLimit, effective_rotate_bytes, file_size_limit
from payload.recording._items import ItemWriter, drop_kind, log_time_ns
from payload.recording._segment import Segment
from payload.records import RecordingInfo
from payload.stage import StageStats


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


_STOP = object()
_WAKE = object()  # the syncer's nudge: a sync failed (never counted as an item)


class _Syncer:
    """The recorder's periodic fdatasync, on a thread of its own: on an SD card a sync of a
    second's data takes ~0.2-0.5 s, and a writer thread that waited for it let the queue
    fill and drop records. The writer thread flushes, then asks for a sync of what the file
    took so far (:meth:`request`); one asked for while one runs follows it (never two at once). The
    thread starts on the first request (``fsync_period_s = 0``: never). A failed sync is
    kept for the writer thread (:meth:`take_error`), which fails the recorder."""

    def __init__(self, sync: Callable[[Segment], None], wake: Callable[[], None]) -> None:
        self._sync = sync
        self._wake = wake
        self._cond = threading.Condition()
        self._wanted: Segment | None = None  # asked for, not started yet
        self._running = False
        self._error: Exception | None = None
        self._stop = False
        self._thread: threading.Thread | None = None

    def request(self, seg: Segment) -> None:
        """Sync ``seg``'s file (flushed by the caller) as soon as no other sync runs."""
        with self._cond:
            self._wanted = seg
            if self._thread is None:
                self._thread = threading.Thread(target=self._run, name="mcap-syncer",
                                                daemon=True)
                self._thread.start()
            self._cond.notify_all()

    def wait_idle(self) -> None:
        """Drop a sync not started yet and wait for the running one to end: the caller then
        syncs (or closes) the file itself."""
        with self._cond:
            self._wanted = None
            self._cond.wait_for(lambda: not self._running)

    def take_error(self) -> Exception | None:
        """The failure of a sync, once."""
        with self._cond:
            err, self._error = self._error, None
            return err

    def stop(self) -> None:
        with self._cond:
            self._stop = True
            self._wanted = None
            self._cond.notify_all()
        if self._thread is not None:
            self._thread.join()

    def _run(self) -> None:
        while True:
            with self._cond:
                self._cond.wait_for(lambda: self._wanted is not None or self._stop)
                seg = self._wanted
                if seg is None:  # stopped
                    return
                self._wanted, self._running = None, True
            err: Exception | None = None
            try:
                self._sync(seg)
            except Exception as exc:  # EIO from the card, or a bug: the writer fails the log
                err = exc
            with self._cond:
                self._running = False
                if err is not None:
                    self._error, self._wanted = err, None
                self._cond.notify_all()
            if err is not None:
                self._wake()


class McapRecorder(ItemWriter):
    """Write one flight's log. Use as a context manager or call :meth:`close`.

    :param path: output ``.mcap`` file (parent directories are created); rotated files go
        beside it as ``<stem>_001.mcap`` ...
    :param cfg: the ``[recorder]`` config section.
    :param sensor: sensor geometry (also written as metadata).
    :param info: recording description, written as metadata ``uas_payload.recording``; its
        ``origin_lat_deg/lon_deg`` place ground truth on the map (``/truth/location``).
    :param config_toml: the resolved config as TOML, stored as metadata ``uas_payload.config``.
    :param config_json: the same as JSON.
    :param block_when_full: wait for room instead of dropping (for offline conversion only;
        never in flight).
    :param _open: test hook, ``path -> binary file object`` used instead of ``open(path, "wb")``
        for every file of the log (with a ``fileno()`` to sync, unless ``fsync_period_s``
        is 0).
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
        self.info = info
        self.stats = StageStats(self.name)
        self._event_drops = 0  # events counted in any drop reason (for pending_events)
        self.state = RecorderState.OPEN
        self.error: str | None = None
        self.paths: list[Path] = []
        self.last_invalid: str | None = None
        self.thread_cpu_s: float | None = None  # CPU time of the writer thread, once it ended
        self._failure_reported = False
        self._encode_warned: set[str] = set()
        self._item_dropped: dict[str, int] = {}
        # the last sync's start (periodic ones: the syncer's) or end (a finished file's)
        self._synced_at_s = time.monotonic()
        self._syncer = _Syncer(self._sync_flushed, self._nudge)
        # present from the start: a log whose recorder never synced says so in its /stats
        self.stats.gauges.update(fsyncs=0.0, fsync_ms_total=0.0, fsync_ms_max=0.0)
        self._block = block_when_full
        self._lock = threading.Lock()
        self._last_t_us = 0
        self._closing = False
        self._opener = _open
        self._bytes_done = 0  # bytes of the files already finished
        self._writing = self.path
        self._log_id = secrets.token_hex(8)
        self._metadata = {
            ch.META_CONFIG: {"toml": config_toml, "json": config_json},
            ch.META_RECORDING: {
                "info": json.dumps(info.to_json()),
                "width_px": str(sensor.width_px),
                "height_px": str(sensor.height_px),
                "sensor_name": sensor.name,
            },
            ch.META_SOFTWARE: software(),
        }
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self.size_limit: SizeLimit | None = file_size_limit(self.path.parent)
            self.rotate_bytes = effective_rotate_bytes(cfg.rotate_bytes, cfg.chunk_size_bytes,
                                                       self.size_limit)
            self._seg = self._open_segment(0)
        except OSError as exc:
            raise RecorderError(f"{self.path}: cannot start the MCAP log: {exc}") from exc
        self._queue: queue.Queue[Any] = queue.Queue(maxsize=cfg.queue_max_items)
        self._thread = threading.Thread(target=self._run, name="mcap-recorder", daemon=True)
        self._thread.start()

    # ---- state, for the run loop --------------------------------------------------------

    @property
    def thread_id(self) -> int | None:
        """Native (OS) id of the writer thread, e.g. to lower its scheduling priority."""
        return self._thread.native_id

    @property
    def failed(self) -> bool:
        """True once the disk refused a write: logging has stopped for this run."""
        return self.state is RecorderState.FAILED

    def poll_failure(self) -> str | None:
        """The error text the first time it is called after a failure, else None: poll it
        once per package and raise one PAYLOAD_DEGRADED alert when it returns text."""
        if self.state is not RecorderState.FAILED or self._failure_reported:
            return None
        self._failure_reported = True
        return self.error

    @property
    def bytes_written(self) -> int:
        """Bytes on disk over all files of the log (approximate while the thread runs)."""
        with self._lock:
            return int(self.stats.gauges.get("bytes_written", 0.0))

    # ---- called from the processing loop -------------------------------------------------

    def write_batch(self, batch: EventBatch) -> None:
        """Queue the batch's events (if ``record_events``), truth, telemetry and IMU samples
        (``/imu``, one record per batch that has some). Truth also
        goes to ``/truth/location`` (foxglove LocationFix, for the map) when the recording
        has an origin; the vehicle's position is the caller's (``write_location`` on
        ``/vehicle/location``, as ``payload.sinks`` does)."""
        n = len(batch)
        with self._lock:
            self.stats.events_in += n
            self._last_t_us = batch.t_end_us
        self._put(("batch", batch, time.time_ns()), self._batch_drops(batch))

    def write_json(self, topic: str, schema_name: str, t_us: int, obj: Any) -> None:
        """Queue one JSON record on ``topic`` (channel created on first use) at stream time
        ``t_us``. ``obj`` is serialised here, so the caller may reuse it afterwards. A topic
        keeps the schema of its first record; a record with another schema name is dropped
        and counted as ``schema_conflict_<topic>``. One that JSON refuses (a numpy int64, a
        set) is dropped and counted as ``encode_error_<kind>`` (``_items``), never raised."""
        try:
            data = self._dumps(obj)
        except Exception as exc:  # a bad value of one record must not reach the loop
            self._encode_failed(topic, 1, exc)
            return
        self._put(("json", topic, schema_name, int(t_us), data, time.time_ns()),
                  {drop_kind(topic): 1})

    def write_json_deferred(self, topic: str, schema_name: str, t_us: int,
                            obj: Any | Callable[[], Any]) -> None:
        """As :meth:`write_json`, but serialised by the recorder thread: the JSON encoding
        (~0.1 ms per package of detections and tracks) leaves the processing loop. ``obj``
        is handed over (the caller never changes it afterwards) or is a zero-argument
        callable that builds it on the recorder thread. An object that does not serialise
        (or a builder that raises) is counted as ``invalid_<topic>`` with the text in
        ``last_invalid``; the log goes on."""
        self._put(("json_later", topic, schema_name, int(t_us), obj, time.time_ns()),
                  {drop_kind(topic): 1})

    def write_stats(self, snapshots: Sequence[Mapping[str, Any]], wall_time_s: float,
                    t_us: int | None = None) -> None:
        """Queue one ``/stats`` record: the stages' ``StageStats.snapshot()`` dicts. ``t_us``
        defaults to the end of the last batch written."""
        t = self._last_t_us if t_us is None else int(t_us)
        obj = {"t_us": t, "wall_time_s": float(wall_time_s), "stages": list(snapshots)}
        self.write_json(ch.STATS_TOPIC, ch.STATS_SCHEMA, t, obj)

    def write_frame(self, t_us: int, image: bytes | np.ndarray) -> None:
        """Queue one event frame on ``/camera/events_frame``: JPEG/PNG/WebP bytes are stored
        as they are (``foxglove.CompressedImage``); a uint8 ``(H, W, 3)`` RGB or ``(H, W)``
        array is copied here and encoded by the writer thread as ``recorder.frame_format``
        says (jpeg/png: CompressedImage, raw: RawImage). Use one kind per run: the topic
        keeps the schema of its first frame.

        :raises ValueError: bytes of an unknown image format, or an array of the wrong
            dtype/shape (a caller bug, caught at the call).
        """
        if isinstance(image, bytes | bytearray | memoryview):
            data = bytes(image)
            item: tuple[Any, ...] = ("frame", int(t_us), data, fx.image_format(data),
                                     time.time_ns())
        else:
            arr = np.array(fx.check_image(image), copy=True)
            item = ("frame", int(t_us), arr, self.cfg.frame_format.value, time.time_ns())
        self._put(item, {drop_kind(ch.FRAME_TOPIC): 1})

    def write_annotations(self, t_us: int, detections: Iterable[Any] = (),
                          tracks: Iterable[Any] = (), truth: Any = None,
                          scale_xy: tuple[float, float] = (1.0, 1.0)) -> None:
        """Queue one ``/camera/annotations`` (foxglove ImageAnnotations) at ``t_us``: boxes of
        ``detections`` and ``tracks`` with track ids, and ``truth`` boxes in another colour
        (see :func:`payload.recording.foxglove.image_annotations`). Give the frame they
        belong to the same ``t_us``: Foxglove pairs them by timestamp. Input that does not
        follow the contracts is counted as ``invalid_camera_annotations`` (text in
        ``last_invalid``), never raised: a drawing bug must not stop the log. ``scale_xy``:
        the frame's pixels per sensor pixel, when the frame is drawn smaller."""
        try:
            msg = fx.image_annotations(t_us, detections, tracks, truth, scale_xy)
        except (KeyError, TypeError, ValueError, IndexError) as exc:
            self.last_invalid = f"{ch.ANNOTATIONS_TOPIC}: {type(exc).__name__}: {exc}"
            self._count_drops("invalid", {drop_kind(ch.ANNOTATIONS_TOPIC): 1})
            return
        self.write_json(ch.ANNOTATIONS_TOPIC, ch.IMAGE_ANNOTATIONS_SCHEMA, t_us, msg)

    def write_location(self, topic: str, t_us: int, lat_deg: float, lon_deg: float,
                       alt_m: float, horizontal_accuracy_m: float | None = None,
                       frame_id: str = "") -> None:
        """Queue one foxglove LocationFix on ``topic`` (``/vehicle/location``,
        ``/targets/location`` ...); ``horizontal_accuracy_m`` is a 95 % radius. Built on the
        recorder thread: a value that is no number is counted as ``invalid_<topic>``."""
        self.write_json_deferred(topic, ch.LOCATION_FIX_SCHEMA, t_us, lambda: fx.location_fix(
            t_us, lat_deg, lon_deg, alt_m, horizontal_accuracy_m, frame_id))

    def write_track_locations(self, t_us: int, tracks: Iterable[Any]) -> int:
        """One ``/targets/location`` fix per track with a ``geo`` fix (``frame_id`` =
        ``track_<id>``), deleted tracks left out; returns how many were queued."""
        n = 0
        for tr in tracks:
            j = fx.as_json(tr)
            geo = j.get("geo")
            if geo is None or j.get("status") == "deleted":
                continue
            self.write_location(ch.TARGETS_LOCATION_TOPIC, t_us, geo["lat_deg"], geo["lon_deg"],
                                geo["alt_m"], geo.get("horizontal_accuracy_m"),
                                f"track_{j['track_id']}")
            n += 1
        return n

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

    # ---- internals: loop side -----------------------------------------------------------

    def _batch_drops(self, batch: EventBatch) -> dict[str, int]:
        return {"events": len(batch), "truth": len(batch.truth),
                "telemetry": len(batch.telemetry), "imu": len(batch.imu)}

    def _item_kinds(self, item: tuple[Any, ...]) -> dict[str, int]:
        """What a queued item counts as when dropped (the kinds of ``_put``)."""
        if item[0] == "batch":
            return self._batch_drops(item[1])
        topic = ch.FRAME_TOPIC if item[0] == "frame" else item[1]
        return {drop_kind(topic): 1}

    def _count_drops(self, prefix: str, kinds: Mapping[str, int]) -> None:
        with self._lock:
            for kind, n in kinds.items():
                self.stats.drop(f"{prefix}_{kind}", n)
            self._event_drops += kinds.get("events", 0)
            self._set_pending_locked()

    def _set_pending_locked(self) -> None:
        # events taken but still queued for the writer thread: a /stats record read while
        # it works has events_in = events_out + event drops + pending_events (caller holds
        # self._lock)
        self.stats.gauges["pending_events"] = float(
            self.stats.events_in - self.stats.events_out - self._event_drops)

    def _put(self, item: tuple[Any, ...], kinds: Mapping[str, int]) -> None:
        if self._closing or self.state is not RecorderState.OPEN:
            state = "closed" if self._closing and self.state is RecorderState.OPEN else self.state.value
            self._count_drops(f"recorder_{state}", kinds)
            return
        try:
            if self._block:
                # wait for room while the writer thread lives (it never waits on the caller)
                while True:
                    try:
                        self._queue.put(item, timeout=1.0)
                        break
                    except queue.Full:
                        if not self._thread.is_alive():
                            raise
            else:
                self._queue.put_nowait(item)
        except queue.Full:
            self._count_drops("queue_full", kinds)
        with self._lock:
            self.stats.gauges["queue_depth"] = float(self._queue.qsize())
            self._set_pending_locked()

    # ---- internals: writer thread -------------------------------------------------------

    def _handle_all(self, items: list[tuple[Any, ...]]) -> None:
        """Write what one wake-up took off the queue, then flush once (a kill -9 then loses
        at most the chunk being built in memory) and update the counters once: a ``tell``
        and a ``flush`` per item were each a system call that gave the GIL away."""
        t0 = time.perf_counter_ns()
        n_out = n_batches = 0
        failure: Exception | None = None
        for k, item in enumerate(items):
            self._seg.item = {}  # (a rotation inside _handle starts a new segment's count)
            self._item_dropped = {}
            try:
                n_out += self._handle(item)
                n_batches += item[0] == "batch"
            except Exception as exc:  # OSError from the disk, or a bug: never kill the loop
                # the item's records mcap took count as written, until _fail finds them
                # outside the chunks on disk; those dropped at encoding are counted; the
                # rest of the item never got that far
                taken, refused = self._seg.item, self._item_dropped
                n_out += taken.get("events", 0)
                self._count_drops("recorder_failed", {
                    kind: n - taken.get(kind, 0) - refused.get(kind, 0)
                    for kind, n in self._item_kinds(item).items()})
                for rest in items[k + 1:]:
                    self._drain_as_failed(rest)
                failure = exc
                break
        else:
            try:
                self._seg.fh.flush()
            except Exception as exc:
                failure = exc
        on_disk = self._bytes_done + self._seg.bytes_on_disk()
        with self._lock:
            self.stats.batches += n_batches
            self.stats.events_out += n_out
            self.stats.busy_ns += time.perf_counter_ns() - t0
            if failure is None:
                self.stats.gauges["bytes_written"] = float(on_disk)
            self.stats.gauges["files"] = float(len(self.paths))
            self._set_pending_locked()
        if failure is not None:
            self._fail(failure)

    def _sync_flushed(self, seg: Segment) -> None:
        """The syncer's sync of what the writer thread flushed, counted as ``_sync`` counts
        the writer thread's own."""
        t0 = time.perf_counter()
        seg.sync_flushed()
        self._count_sync((time.perf_counter() - t0) * 1e3)

    def _nudge(self) -> None:
        """Wake the writer thread (from the syncer: a sync failed). A full queue needs no
        nudge: the thread takes from it soon."""
        try:
            self._queue.put_nowait(_WAKE)
        except queue.Full:
            pass

    def _finish(self, seg: Segment) -> None:
        # the file's last sync is the writer thread's, and its fd is closed after it: not
        # while the syncer uses it. A periodic sync that failed fails the log here.
        self._syncer.wait_idle()
        err = self._syncer.take_error()
        if err is not None:
            raise err
        super()._finish(seg)

    def _drain_as_failed(self, item: tuple[Any, ...]) -> None:
        self._count_drops("recorder_failed", self._item_kinds(item))

    def _fail(self, exc: BaseException) -> None:
        if self.failed:
            return
        self.error = f"{type(exc).__name__}: {exc} (writing {self._writing})"
        self._syncer.wait_idle()  # abandon closes the fd: not under a running sync
        # left unfinalised: see Segment.abandon. What mcap took but no whole chunk on disk
        # holds was counted as logged: it moves to the drops.
        lost = self._seg.abandon()
        with self._lock:  # one step: a stats snapshot never sees an event in both counts
            self.stats.events_out -= lost.get("events", 0)
            for kind, n in lost.items():
                self.stats.drop(f"recorder_failed_{kind}", n)
            self._event_drops += lost.get("events", 0)
            self._set_pending_locked()
        self.state = RecorderState.FAILED  # last: see close()

    def _take(self, timeout_s: float | None) -> tuple[list[tuple[Any, ...]], bool]:
        """Everything queued (waiting up to ``timeout_s`` for the first item) and whether
        the stop mark came; items behind the mark (a write racing ``close``) are counted."""
        items: list[Any] = []
        try:
            items.append(self._queue.get(timeout=timeout_s))
            while True:
                items.append(self._queue.get_nowait())
        except queue.Empty:
            pass
        if any(item is _WAKE for item in items):
            items = [item for item in items if item is not _WAKE]
        for k, item in enumerate(items):
            if item is _STOP:
                for late in items[k + 1:]:
                    self._count_late(late)
                return items[:k], True
        return items, False

    def _count_late(self, item: tuple[Any, ...]) -> None:
        self._count_drops("recorder_closed", self._item_kinds(item))

    def _run(self) -> None:
        _ZSTD.level.value = self.cfg.zstd_level
        period_s = self.cfg.flush_period_s
        sync_s = self.cfg.fsync_period_s
        deadline: float | None = None  # when the chunk being built must be written out
        unsynced = False  # records went to the log since the last sync
        while True:
            if self.failed:
                # nothing is written any more: wait for items (to count) or the stop mark. A
                # deadline left from before the failure made every wait 0 s: the thread spun,
                # and its GIL hand-offs slowed the processing loop ~10x (0.1x real time)
                deadline, unsynced = None, False
            due = deadline
            if unsynced and sync_s > 0:
                sync_at = self._synced_at_s + sync_s
                due = sync_at if due is None else min(due, sync_at)
            timeout = None if due is None else max(due - time.monotonic(), 0.0)
            items, stop = self._take(timeout)
            sync_error = self._syncer.take_error()
            if sync_error is not None and not self.failed:
                self._fail(sync_error)  # a periodic sync failed: as a failed write
            if self.state is RecorderState.FAILED:
                for item in items:
                    self._drain_as_failed(item)
                items = []
            try:
                if items:
                    pos = self._seg.bytes_on_disk()
                    self._handle_all(items)
                    unsynced = True
                    if not self.failed and (deadline is None
                                            or self._seg.bytes_on_disk() != pos):
                        deadline = time.monotonic() + period_s  # a chunk (re)started here
                now = time.monotonic()
                if not self.failed and deadline is not None and now >= deadline:
                    self._seg.close_chunk()
                    deadline = None
                if (not self.failed and unsynced and sync_s > 0
                        and now >= self._synced_at_s + sync_s):
                    # the chunk being built first: the sync then holds all taken so far,
                    # and a power cut loses at most about sync_s plus the queue. The syncer
                    # syncs while this thread goes on writing; an EIO there stops the log
                    # as a failed write does, at this thread's next step.
                    self._seg.close_chunk()
                    deadline = None
                    self._syncer.request(self._seg)
                    self._synced_at_s = now
                    unsynced = False
            except Exception as exc:  # the disk, or a bug: stop logging, never the loop
                self._fail(exc)
            if stop:
                break
            if items and not self._block:
                # Let the queue fill for a while: a put finds no waiting thread (no wake-up,
                # no GIL hand-off), and one wake-up writes many items.
                time.sleep(self.cfg.drain_period_s)
        if self.state is RecorderState.OPEN:
            try:
                self._finish(self._seg)
                self.state = RecorderState.CLOSED
            except Exception as exc:
                self._fail(exc)
        self._syncer.stop()
        # for benchmarks: the thread's CPU (stats.busy_ns is wall time, GIL waits included)
        self.thread_cpu_s = time.thread_time()


__all__ = ["McapRecorder", "RecorderState", "log_time_ns"]
