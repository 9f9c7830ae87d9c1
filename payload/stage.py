"""The one contract every pipeline stage follows, and the counters it keeps.

A stage is built from its frozen config section and the sensor geometry (it allocates its
state there, never per batch), then called once per batch with ``process``. It counts what
goes in, what comes out, the time it spent, and every drop by reason; the pipeline logs
``stats.snapshot()`` at 1 Hz.
"""

from __future__ import annotations

import time
from collections import Counter
from dataclasses import dataclass, field
from typing import Any, Protocol, TypeVar, runtime_checkable

In_contra = TypeVar("In_contra", contravariant=True)
Out_co = TypeVar("Out_co", covariant=True)


@dataclass
class StageStats:
    """Counters of one stage since it was built (monotonic; consumers take differences)."""

    name: str
    batches: int = 0
    events_in: int = 0
    events_out: int = 0
    busy_ns: int = 0
    dropped: Counter[str] = field(default_factory=Counter)
    gauges: dict[str, float] = field(default_factory=dict)

    def add(self, events_in: int, events_out: int, busy_ns: int) -> None:
        self.batches += 1
        self.events_in += events_in
        self.events_out += events_out
        self.busy_ns += busy_ns

    def drop(self, reason: str, n: int = 1) -> None:
        """Count ``n`` items dropped for ``reason`` (a short snake_case word)."""
        if n:
            self.dropped[reason] += n

    def timed(self) -> _Timed:
        """``with stats.timed() as io: ...; io[:] = [n_in, n_out]`` records one batch."""
        return _Timed(self)

    @property
    def ns_per_event(self) -> float:
        return self.busy_ns / self.events_in if self.events_in else 0.0

    def snapshot(self) -> dict[str, Any]:
        return {
            "stage": self.name,
            "batches": self.batches,
            "events_in": self.events_in,
            "events_out": self.events_out,
            "busy_ns": self.busy_ns,
            "ns_per_event": round(self.ns_per_event, 2),
            "dropped": dict(self.dropped),
            "gauges": dict(self.gauges),
        }


class _Timed:
    """The context manager of :meth:`StageStats.timed`: a plain class, not a generator
    (``contextlib.contextmanager`` costs ~2 µs per use; every stage enters one per package)."""

    __slots__ = ("_io", "_stats", "_t0")

    def __init__(self, stats: StageStats) -> None:
        self._stats = stats
        self._io = [0, 0]
        self._t0 = 0

    def __enter__(self) -> list[int]:
        self._t0 = time.perf_counter_ns()
        return self._io

    def __exit__(self, *exc: object) -> None:
        io = self._io
        self._stats.add(io[0], io[1], time.perf_counter_ns() - self._t0)


@runtime_checkable
class Stage(Protocol[In_contra, Out_co]):
    """``process(x) -> y`` once per batch, with ``stats`` kept by the stage itself."""

    name: str
    stats: StageStats

    def process(self, item: In_contra) -> Out_co: ...
