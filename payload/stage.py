"""The one contract every pipeline stage follows, and the counters it keeps.

A stage is built from its frozen config section and the sensor geometry (it allocates its
state there, never per batch), then called once per batch with ``process``. It counts what
goes in, what comes out, the time it spent, and every drop by reason; the pipeline logs
``stats.snapshot()`` at 1 Hz.
"""

from __future__ import annotations

import time
from collections import Counter
from collections.abc import Iterator
from contextlib import contextmanager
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

    @contextmanager
    def timed(self) -> Iterator[list[int]]:
        """``with stats.timed() as io: ...; io[:] = [n_in, n_out]`` records one batch."""
        io = [0, 0]
        t0 = time.perf_counter_ns()
        try:
            yield io
        finally:
            self.add(io[0], io[1], time.perf_counter_ns() - t0)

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


@runtime_checkable
class Stage(Protocol[In_contra, Out_co]):
    """``process(x) -> y`` once per batch, with ``stats`` kept by the stage itself."""

    name: str
    stats: StageStats

    def process(self, item: In_contra) -> Out_co: ...
