"""A bounded, per-kind priority queue between the processing loop and a sender thread.

Each kind has its own small bound; ``put`` never blocks: when a kind is full its *oldest*
item is dropped (for tracks, health and frames the newest supersedes it) and counted as
``queue_full_<kind>``. ``get`` serves kinds in priority order (alerts first, frames last), so
when the link is slow frames wait and are the first to be dropped.
"""

from __future__ import annotations

import threading
import time
from collections import Counter, deque
from collections.abc import Sequence
from typing import Any


class KindQueue:
    """:param bounds: ``(kind, max_items)`` in priority order, most important first."""

    def __init__(self, bounds: Sequence[tuple[str, int]]) -> None:
        if not bounds or any(n < 1 for _, n in bounds):
            raise ValueError(f"every kind needs a bound >= 1, got {list(bounds)}")
        self._order = [k for k, _ in bounds]
        self._q: dict[str, deque[Any]] = {k: deque() for k, _ in bounds}
        self._max = dict(bounds)
        self._cv = threading.Condition()
        self._closed = False
        self.dropped: Counter[str] = Counter()
        self.put_count: Counter[str] = Counter()

    def put(self, kind: str, item: Any) -> bool:
        """Enqueue; ``False`` when the queue is closed (the item is counted as dropped)."""
        with self._cv:
            if self._closed:
                self.dropped[f"closed_{kind}"] += 1
                return False
            q = self._q[kind]
            if len(q) >= self._max[kind]:
                q.popleft()
                self.dropped[f"queue_full_{kind}"] += 1
            q.append(item)
            self.put_count[kind] += 1
            self._cv.notify()
            return True

    def get(self, timeout_s: float | None = None) -> tuple[str, Any] | None:
        """Highest-priority oldest item, or ``None`` on timeout / when closed and empty."""
        deadline = None if timeout_s is None else time.monotonic() + timeout_s
        with self._cv:
            while True:
                for kind in self._order:
                    q = self._q[kind]
                    if q:
                        return kind, q.popleft()
                if self._closed:
                    return None
                remaining = None if deadline is None else deadline - time.monotonic()
                if remaining is not None and remaining <= 0:
                    return None
                self._cv.wait(remaining)

    def close(self) -> None:
        """Refuse further puts; ``get`` drains what is queued, then returns ``None``."""
        with self._cv:
            self._closed = True
            self._cv.notify_all()

    def discard_all(self) -> int:
        """Drop everything still queued (counted as ``unsent_<kind>``); returns how many."""
        with self._cv:
            n = 0
            for kind, q in self._q.items():
                if q:
                    self.dropped[f"unsent_{kind}"] += len(q)
                    n += len(q)
                    q.clear()
            return n

    def depth(self) -> dict[str, int]:
        with self._cv:
            return {k: len(q) for k, q in self._q.items()}

    def drops(self) -> dict[str, int]:
        with self._cv:
            return dict(self.dropped)
