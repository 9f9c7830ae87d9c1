"""The source protocol every input (simulator, file, camera) implements.

A source yields :class:`~payload.events.EventBatch` objects in stream order, in whatever
natural chunks suit it; :func:`payload.sources.slicing.slice_batches` re-cuts them by time,
count or both, and :class:`payload.sources.pacing.Pacer` paces them against the wall clock.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any, Protocol, Self, runtime_checkable

from payload.events import EventBatch, Sensor
from payload.records import RecordingInfo


@runtime_checkable
class Source(Protocol):
    """An event stream with its sensor geometry and recording description.

    ``sensor`` and ``info`` are known once the source is constructed (files read their
    header, the camera is opened), so that stages can allocate before the first batch.
    ``close`` releases files and devices; sources are also context managers.
    """

    @property
    def sensor(self) -> Sensor: ...

    @property
    def info(self) -> RecordingInfo: ...

    def __iter__(self) -> Iterator[EventBatch]: ...

    def close(self) -> None: ...


class SourceBase:
    """What every concrete source shares: ``sensor`` and ``info`` fixed at construction
    (subclasses set ``_sensor`` and ``_info``), ``close`` (a no-op unless the source holds a
    file or device) and the context manager that calls it."""

    _sensor: Sensor
    _info: RecordingInfo

    @property
    def sensor(self) -> Sensor:
        return self._sensor

    @property
    def info(self) -> RecordingInfo:
        return self._info

    def close(self) -> None:
        """Release files and devices (nothing to release here)."""

    @property
    def camera_state(self) -> str:
        """``ok`` | ``lost`` for a live camera, ``none`` for a file or the simulator: the
        health reports' ``camera_state`` (a lost camera is a degraded payload)."""
        return "none"

    def snapshot(self) -> dict[str, Any] | None:
        """The source's own counters as a stats record of stage ``source`` (``dropped``:
        events it dropped, by reason; ``gauges``: everything else), or ``None`` when it
        keeps none. The run loop logs it with the stages' counters."""
        return None

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
