"""Which payload alerts the ground missed, so it can ask the payload for them.

zenoh delivers alerts reliably only while the link is up: one published during a radio
dropout, or before this ground station started, reached no one. The payload keeps its recent
alerts (``zenoh.alert_history``) and answers ``.../payload/alerts/history?since=<seq>``.
This tracker says when to ask (an alert seq that jumps, the payload's token coming back) and
which replies are new (each alert is shown once, whichever way it came first).

An alert is known by its ``(seq, wall_time_ns)``: a restarted payload counts its seqs from 0
again, so a seq alone could not tell its first alerts from copies of the old run's.
"""

from __future__ import annotations

import threading
from collections import deque
from dataclasses import dataclass, field

_KEEP = 4096  # delivered alerts remembered per vehicle: far more than the payload keeps


@dataclass
class _Vehicle:
    last: int | None = None  # the highest alert seq delivered
    delivered: dict[int, int] = field(default_factory=dict)  # seq -> wall_time_ns
    order: deque[int] = field(default_factory=deque)


class AlertGaps:
    """Thread-safe: zenoh callbacks and the fetch thread call it."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._v: dict[str, _Vehicle] = {}

    def _mark(self, v: _Vehicle, seq: int, wall_ns: int) -> bool:
        if v.delivered.get(seq) == wall_ns:
            return False
        if seq not in v.delivered:
            v.order.append(seq)
        v.delivered[seq] = wall_ns
        while len(v.order) > _KEEP:
            v.delivered.pop(v.order.popleft(), None)
        v.last = seq if v.last is None else max(v.last, seq)  # later gaps count from it
        return True

    def live(self, vehicle: str, seq: int, wall_ns: int) -> tuple[bool, int | None]:
        """An alert that came on the subscription: ``(new, fetch_since)``. ``new`` is False
        when a history reply already delivered it; ``fetch_since`` is the seq to ask from
        when some before it never came, else None. A seq at or below the last one that is
        not a copy of a delivered alert is a payload restart: what was delivered is
        forgotten."""
        with self._lock:
            v = self._v.setdefault(vehicle, _Vehicle())
            if v.delivered.get(seq) == wall_ns:
                return False, None
            if v.last is not None and seq <= v.last:
                v.delivered.clear()
                v.order.clear()
                v.last = None
            since = v.last if v.last is not None and seq > v.last + 1 else None
            self._mark(v, seq, wall_ns)
            return True, since

    def restarted(self, vehicle: str, newest_seq: int) -> bool:
        """The payload restarted (its history answered seqs at or below the one asked from,
        up to ``newest_seq``): forget what was delivered of its previous run, unless a live
        alert of the new run did that already. True when it forgot."""
        with self._lock:
            v = self._v.get(vehicle)
            if v is None or v.last is None or v.last <= newest_seq:
                return False
            del self._v[vehicle]
            return True

    def since_for_presence(self, vehicle: str) -> int:
        """The seq to ask from when the payload's token appears (link back, ground started
        late): the last delivered, or -1 (everything kept)."""
        with self._lock:
            v = self._v.get(vehicle)
            return -1 if v is None or v.last is None else v.last

    def recovered(self, vehicle: str, seq: int, wall_ns: int) -> bool:
        """A history reply: True when this alert was not delivered yet."""
        with self._lock:
            return self._mark(self._v.setdefault(vehicle, _Vehicle()), seq, wall_ns)
