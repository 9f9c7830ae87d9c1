"""Which payload alerts the ground missed, so it can ask the payload for them.

zenoh delivers alerts reliably only while the link is up: one published during a radio
dropout, or before this ground station started, reached no one. The payload keeps its recent
alerts (``zenoh.alert_history``) and answers ``.../payload/alerts/history?since=<seq>``.
This tracker says when to ask (an alert seq that jumps; the payload's token coming back asks
for everything kept, ``since=-1``) and which replies are new (each alert is shown once,
whichever way it came first).

An alert is known by its ``(seq, wall_time_ns)``: a restarted payload counts its seqs from 0
again, so a seq alone could not tell its first alerts from copies of the old run's. The same
pair tells a restart: a seq already delivered with another wall time (a history reply, or a
live alert at or below the last seq) comes from a new run. The tracker only says so
(:meth:`AlertGaps.conflicts`, :meth:`AlertGaps.went_back`); the app handles the restart in
one place (``RuleEngine.payload_restarted``), which calls :meth:`AlertGaps.forget`.
"""

from __future__ import annotations

import threading
from collections import deque
from collections.abc import Iterable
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
        when some before it never came (-1: none of this run was delivered yet), else None.
        Ask :meth:`went_back` first: this only records."""
        with self._lock:
            v = self._v.setdefault(vehicle, _Vehicle())
            if v.delivered.get(seq) == wall_ns:
                return False, None
            if v.last is None:
                since = -1 if seq > 0 else None
            else:
                since = v.last if seq > v.last + 1 else None
            self._mark(v, seq, wall_ns)
            return True, since

    def went_back(self, vehicle: str, seq: int, wall_ns: int) -> bool:
        """A live alert at or below the last delivered seq that is not a copy of a delivered
        alert: the payload restarted (one run's alerts come in order on the subscription)."""
        with self._lock:
            v = self._v.get(vehicle)
            return (v is not None and v.last is not None and seq <= v.last
                    and v.delivered.get(seq) != wall_ns)

    def conflicts(self, vehicle: str, alerts: Iterable[tuple[int, int]]) -> bool:
        """Some of these ``(seq, wall_time_ns)`` (history replies) has a seq delivered with
        another wall time: they come from a run other than the one delivered."""
        with self._lock:
            v = self._v.get(vehicle)
            if v is None:
                return False
            return any(seq in v.delivered and v.delivered[seq] != wall for seq, wall in alerts)

    def forget(self, vehicle: str) -> None:
        """The payload restarted: what was delivered of its previous run is no guide to the
        new run's alerts."""
        with self._lock:
            self._v.pop(vehicle, None)

    def recovered(self, vehicle: str, seq: int, wall_ns: int) -> bool:
        """A history reply: True when this alert was not delivered yet."""
        with self._lock:
            return self._mark(self._v.setdefault(vehicle, _Vehicle()), seq, wall_ns)
