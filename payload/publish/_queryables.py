"""The zenoh publisher's queryables: ``.../status``, ``.../config`` and the alert history
(``docs/zenoh_schema.md``).

A mixin of :class:`payload.publish.zenoh_pub.ZenohPublisher`, as the MAVLink component's
``_commands`` and ``_streams`` are: the callbacks run on zenoh's threads and read, under the
publisher's lock, the state it owns (declared below).
"""

from __future__ import annotations

import itertools
import json
import logging
import threading
from collections import deque
from collections.abc import Callable, Mapping
from typing import Any

import zenoh

from payload._version import software
from payload.publish import messages as m
from payload.stage import StageStats

log = logging.getLogger("payload.publish.zenoh_pub")


class Queryables:
    """Answers ``z_get`` on the status, config and alert-history keys."""

    vehicle: str
    run_id: str
    keys: dict[m.Kind, str]
    key_alert_history: str
    _lock: threading.Lock
    _stats: StageStats
    _seq: dict[m.Kind, itertools.count[int]]
    _last_t_us: int
    _status: dict[str, Any]
    _config_json: Any
    _alert_history: deque[tuple[int, bytes]]
    _counters: Callable[[], dict[str, Any]]  # the publisher's own counters

    def set_status(self, status: Mapping[str, Any]) -> None:
        """What ``.../payload/status`` answers (plus the publisher's own counters)."""
        # serialised now, not inside a zenoh callback; a NaN gauge becomes null (raising here
        # disabled the whole zenoh sink for the rest of the flight)
        clean = json.loads(m.encode(dict(status)))
        with self._lock:
            self._status = clean

    def set_config_json(self, config: str | Mapping[str, Any]) -> None:
        """The resolved config ``.../payload/config`` answers (JSON text or a mapping)."""
        obj = json.loads(config) if isinstance(config, str) else dict(config)
        obj = json.loads(m.encode(obj))
        with self._lock:
            self._config_json = obj

    def _on_status_query(self, query: zenoh.Query) -> None:
        # zenoh prints and swallows callback exceptions: catch, count, answer with an error.
        try:
            # not under the lock: its first call runs git (the loop and the sender take it)
            sw = software()
            with self._lock:
                body = {"status": dict(self._status), "publisher": self._counters(),
                        "software": sw}
            self._reply(query, m.Kind.STATUS, body)
        except Exception as exc:
            self._query_failed(query, "status", exc)

    def _on_config_query(self, query: zenoh.Query) -> None:
        try:
            with self._lock:
                cfg = self._config_json
            self._reply(query, m.Kind.CONFIG, {"config": cfg})
        except Exception as exc:
            self._query_failed(query, "config", exc)

    def _on_history_query(self, query: zenoh.Query) -> None:
        """Every kept alert envelope with a seq above ``since`` (default: all), oldest first,
        as published, one reply each; all of them when ``since`` is above this run's newest
        seq (a ground that heard the payload before it restarted). An alert sent while the
        link was down reached no one; ``docs/zenoh_schema.md``, "Alert history"."""
        try:
            raw = query.parameters.get("since")
            since = int(raw) if raw not in (None, "") else -1
        except (TypeError, ValueError):
            with self._lock:
                self._stats.drop("query_error_history")
            query.reply_err(f"since must be an integer seq, got {raw!r}".encode())
            return
        try:
            with self._lock:
                newest = self._alert_history[-1][0] if self._alert_history else -1
                if since > newest:  # the querier counts a previous run's alerts: all of ours
                    since = -1
                kept = [data for seq, data in self._alert_history if seq > since]
                self._stats.gauges["history_replies"] = (
                    int(self._stats.gauges.get("history_replies", 0)) + len(kept))
            for data in kept:
                query.reply(self.key_alert_history, data,
                            encoding=zenoh.Encoding.APPLICATION_JSON)
        except Exception as exc:
            self._query_failed(query, "history", exc)

    def _reply(self, query: zenoh.Query, kind: m.Kind, body: dict[str, Any]) -> None:
        env = m.envelope(kind, self.vehicle, self._last_t_us, body, seq=next(self._seq[kind]),
                         run_id=self.run_id)
        query.reply(self.keys[kind], m.encode(env), encoding=zenoh.Encoding.APPLICATION_JSON)

    def _query_failed(self, query: zenoh.Query, what: str, exc: Exception) -> None:
        log.exception("zenoh %s query failed", what)
        with self._lock:
            self._stats.drop(f"query_error_{what}")
        try:
            query.reply_err(f"{type(exc).__name__}: {exc}".encode())
        except Exception:
            pass  # the querier is gone; already counted
