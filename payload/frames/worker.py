"""Event frames rendered on their own thread, off the processing loop.

Accumulating every event into the frame counters costs a few ns per event and each frame a
resize and a JPEG encode; on the loop thread that is throughput the pipeline loses. The
loop hands each package (with the detections, tracks and truth of that package, all
immutable) to :class:`FrameWorker` with :meth:`FrameWorker.put`, which never blocks: a full
queue drops the package for the frames only (its events are missing from the picture) and
counts its events as ``queue_full_events`` in the worker's :class:`StageStats` (stage
``frame_worker``). The worker runs :class:`EventFrameRenderer` (its kernels release the GIL,
so they use another core) and hands each finished frame to ``on_frame`` (log + zenoh);
:meth:`FrameWorker.close` renders what is queued and then the last, partial frame
(:meth:`EventFrameRenderer.flush`, with the last package's side data).
A renderer error disables the worker (``failed`` holds the text; later packages are
counted as ``frames_failed_events``): a drawing bug must not stop detection.
"""

from __future__ import annotations

import dataclasses
import queue
import threading
import time
from collections.abc import Callable, Sequence
from typing import Any

from payload.detection import Detection
from payload.events import EventBatch
from payload.frames.renderer import EventFrameRenderer, Frame
from payload.stage import StageStats
from payload.track import Track

OnFrame = Callable[[Frame, Sequence[Detection], Sequence[Track], tuple[Any, ...]], None]
_STOP = object()


class FrameWorker:
    """:param renderer: the frame renderer (only this worker's thread touches it after
        :meth:`start`).
    :param on_frame: ``(frame, detections, tracks, truth)``, called on the worker thread.
    :param queue_packages: packages waiting at most (``frames.queue_packages``).
    :param drain_period_s: after rendering what was queued, sleep this long (s) before
        looking again (``frames.drain_period_s``): fewer wake-ups of the thread.
    """

    name = "frame_worker"

    def __init__(self, renderer: EventFrameRenderer, on_frame: OnFrame,
                 queue_packages: int, drain_period_s: float = 0.0) -> None:
        if queue_packages < 1:
            raise ValueError(f"queue_packages must be >= 1, got {queue_packages}")
        if not 0.0 <= drain_period_s <= 1.0:
            raise ValueError(f"drain_period_s must be in [0, 1], got {drain_period_s}")
        self._drain_s = drain_period_s
        self.renderer = renderer
        self.on_frame = on_frame
        self.failed: str | None = None
        self.thread_cpu_s: float | None = None  # CPU time of the worker thread, once it ended
        self._stats = StageStats(self.name)
        self._lock = threading.Lock()
        self._queue: queue.Queue[Any] = queue.Queue(maxsize=queue_packages)
        self._closed = False
        self._last: tuple[Sequence[Detection], Sequence[Track], tuple[Any, ...]] = ((), (), ())
        self._renderer_snap = renderer.stats.snapshot()
        self._thread = threading.Thread(target=self._run, name="frame-worker", daemon=True)
        self._thread.start()

    def put(self, package: EventBatch, detections: Sequence[Detection],
            tracks: Sequence[Track], truth: tuple[Any, ...]) -> bool:
        """Queue one package for the frames; False (counted) when it is dropped."""
        n = len(package)
        reason = ("closed" if self._closed else "frames_failed" if self.failed is not None
                  else None)
        if reason is None:
            try:
                self._queue.put_nowait((package, tuple(detections), tuple(tracks), truth))
                with self._lock:
                    self._stats.events_in += n
                return True
            except queue.Full:
                reason = "queue_full"
        with self._lock:
            self._stats.drop(f"{reason}_events", n)
            self._stats.drop(f"{reason}_packages")
        return False

    def _take(self) -> list[Any]:
        """The next item (waiting for it) and whatever else is queued behind it."""
        items = [self._queue.get()]
        try:
            while True:
                items.append(self._queue.get_nowait())
        except queue.Empty:
            return items

    def _run(self) -> None:
        try:
            while True:
                for item in self._take():
                    if item is _STOP:
                        self._flush()
                        return
                    self._render(*item)
                # Let packages gather: a put then finds no waiting thread (no wake-up, no
                # GIL hand-off on the loop's side), and one wake-up renders several packages.
                time.sleep(self._drain_s)
        finally:  # for benchmarks: the thread's CPU (busy_ns is wall time, waits included)
            self.thread_cpu_s = time.thread_time()

    def _render(self, package: EventBatch, detections: Sequence[Detection],
                tracks: Sequence[Track], truth: tuple[Any, ...]) -> None:
        if self.failed is not None:
            with self._lock:
                self._stats.drop("frames_failed_events", len(package))
                self._stats.drop("frames_failed_packages")
            return
        t0 = time.perf_counter_ns()
        self._last = (detections, tracks, truth)
        try:
            for frame in self.renderer.process(package, tracks):
                self.on_frame(frame, detections, tracks, truth)
            snap = self.renderer.stats.snapshot()  # taken here: this thread mutates it
            with self._lock:  # events_in was counted by put()
                self._stats.add(0, len(package), time.perf_counter_ns() - t0)
                self._renderer_snap = snap
        except Exception as exc:  # never let a drawing bug pass silently
            self.failed = f"{type(exc).__name__}: {exc}"
            with self._lock:
                self._stats.drop("frames_failed_events", len(package))
                self._stats.drop("frames_failed_packages")

    def _flush(self) -> None:
        """The renderer's last, partial frame, with the last package's side data."""
        if self.failed is not None:
            return
        detections, tracks, truth = self._last
        try:
            for frame in self.renderer.flush(tracks):
                self.on_frame(frame, detections, tracks, truth)
            snap = self.renderer.stats.snapshot()
            with self._lock:
                self._renderer_snap = snap
        except Exception as exc:
            self.failed = f"{type(exc).__name__}: {exc}"

    @property
    def thread_id(self) -> int | None:
        """Native (OS) id of the worker thread, e.g. to lower its scheduling priority."""
        return self._thread.native_id

    @property
    def stats(self) -> StageStats:
        """Packages rendered (``batches``), events queued (``events_in``) and rendered
        (``events_out``), busy time of the thread, drops, queue depth (gauge): a copy taken
        under the lock, since the worker thread updates the counters while the loop reads."""
        with self._lock:
            self._stats.gauges["queued_packages"] = float(self._queue.qsize())
            return dataclasses.replace(self._stats, dropped=self._stats.dropped.copy(),
                                       gauges=dict(self._stats.gauges))

    def renderer_snapshot(self) -> dict[str, Any]:
        """The renderer's ``StageStats.snapshot()`` as of its last package (the renderer's
        counters belong to the worker thread; reading them live could race)."""
        with self._lock:
            return dict(self._renderer_snap)

    def close(self, timeout_s: float = 10.0) -> None:
        """Render what is queued and the last, partial frame, then stop the thread; returns
        after ``timeout_s`` at most (a thread stalled in ``on_frame`` is left behind)."""
        if self._closed:
            return
        self._closed = True
        deadline = time.monotonic() + timeout_s
        try:  # waits only for the worker to make room, within the time given
            self._queue.put(_STOP, timeout=max(0.0, timeout_s))
        except queue.Full:
            return
        self._thread.join(max(0.0, deadline - time.monotonic()))
