"""A bounded, per-kind priority queue between the processing loop and a sender thread.

Each kind has its own small bound; ``put`` never blocks: when a kind is full its *oldest*
item is dropped (for tracks, health and frames the newest supersedes it) and counted as
``queue_full_<kind>``. ``get`` serves kinds in priority order (alerts first, frames last), so
when the link is slow frames wait and are the first to be dropped.

A kind given a minimum interval (``min_interval_s``) is *coalesced*: it holds one pending
item, a newer one replaces it (``merge(old, new)`` when given, e.g. to keep the deletions the
older list reported) and the replaced one is counted in ``coalesced[kind]``; ``get`` serves
it at most once per interval. The first ``put`` after the interval has passed goes out at
once (with what it replaced merged in), so the message carries the package just handed over
and coalescing adds no latency while packages keep coming; an item nothing replaces goes out
by timer one interval after its slot opened (the end of a burst). A stream of ~300
packages/s then costs the sender (and the GIL) 30 messages/s instead of 300, and a ``put``
wakes the sender when its kind may go out, or once per slot for the first item held back
(so a sleeping sender arms the timer of that slot): the other coalesced puts cost no thread
hand-off.
"""

from __future__ import annotations

import threading
import time
from collections import Counter, deque
from collections.abc import Callable, Mapping, Sequence
from typing import Any

Merge = Callable[[Any, Any], Any]


class KindQueue:
    """:param bounds: ``(kind, max_items)`` in priority order, most important first.
    :param min_interval_s: kinds to coalesce, with the least wall time (s) between two of
        their items served; 0 serves every item (not coalesced).
    :param merge: per coalesced kind, ``(older, newer) -> item`` queued instead of ``newer``.
    :param clock: monotonic seconds (a test hook).
    """

    def __init__(self, bounds: Sequence[tuple[str, int]],
                 min_interval_s: Mapping[str, float] | None = None,
                 merge: Mapping[str, Merge] | None = None,
                 clock: Callable[[], float] = time.monotonic) -> None:
        if not bounds or any(n < 1 for _, n in bounds):
            raise ValueError(f"every kind needs a bound >= 1, got {list(bounds)}")
        self._order = [k for k, _ in bounds]
        self._q: dict[str, deque[Any]] = {k: deque() for k, _ in bounds}
        self._max = dict(bounds)
        self._interval = {k: float(v) for k, v in (min_interval_s or {}).items() if v > 0}
        unknown = set(self._interval) - set(self._order)
        if unknown or any(v < 0 for v in (min_interval_s or {}).values()):
            raise ValueError(f"min_interval_s must be >= 0 and name known kinds, got "
                             f"{dict(min_interval_s or {})}")
        self._merge = dict(merge or {})
        self._next_s = dict.fromkeys(self._interval, -float("inf"))  # earliest next serve
        self._ready = dict.fromkeys(self._interval, False)  # put while its slot was open
        self._clock = clock
        self._cv = threading.Condition()
        self._closed = False
        self.dropped: Counter[str] = Counter()
        self.coalesced: Counter[str] = Counter()
        self.put_count: Counter[str] = Counter()

    def put(self, kind: str, item: Any) -> bool:
        """Enqueue; ``False`` when the queue is closed (the item is counted as dropped)."""
        with self._cv:
            if self._closed:
                self.dropped[f"closed_{kind}"] += 1
                return False
            q = self._q[kind]
            self.put_count[kind] += 1
            if kind in self._interval:
                first = not q
                if q:
                    old = q.pop()
                    self.coalesced[kind] += 1
                    merge = self._merge.get(kind)
                    item = merge(old, item) if merge is not None else item
                q.append(item)
                if self._clock() >= self._next_s[kind]:
                    self._ready[kind] = True
                    self._cv.notify()
                elif first:
                    # a getter asleep on an empty queue must learn this item's due time
                    # (else it sleeps out its whole timeout: 0.5 s at the end of a burst)
                    self._cv.notify()
                return True
            if len(q) >= self._max[kind]:
                q.popleft()
                self.dropped[f"queue_full_{kind}"] += 1
            q.append(item)
            self._cv.notify()
            return True

    def get(self, timeout_s: float | None = None) -> tuple[str, Any] | None:
        """Highest-priority oldest item that may go out now, or ``None`` on timeout / when
        closed and empty (a closed queue serves coalesced kinds without waiting)."""
        deadline = None if timeout_s is None else self._clock() + timeout_s
        with self._cv:
            while True:
                now = self._clock()
                wait_until = deadline
                for kind in self._order:
                    q = self._q[kind]
                    if not q:
                        continue
                    if kind in self._interval and not self._closed:
                        # an item put once its slot was open goes now; one put before
                        # waits for a newer put (merged into it), or at most one more
                        # interval when none comes (the end of a burst)
                        due = self._next_s[kind] + (0.0 if self._ready[kind]
                                                    else self._interval[kind])
                        if now < due:
                            wait_until = due if wait_until is None else min(wait_until, due)
                            continue
                        self._next_s[kind] = now + self._interval[kind]
                        self._ready[kind] = False
                    return kind, q.popleft()
                if self._closed and not any(self._q.values()):
                    return None
                if deadline is not None and now >= deadline:
                    return None
                self._cv.wait(None if wait_until is None else max(wait_until - now, 0.0))

    def close(self) -> None:
        """Refuse further puts; ``get`` drains what is queued, then returns ``None``."""
        with self._cv:
            self._closed = True
            self._cv.notify_all()

    def drained(self) -> bool:
        """Closed and nothing left to serve: a getter may stop."""
        with self._cv:
            return self._closed and not any(self._q.values())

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

    def coalesced_counts(self) -> dict[str, int]:
        with self._cv:
            return dict(self.coalesced)
