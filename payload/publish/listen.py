"""A plain zenoh listener for the payload's keys: prints one JSON line per event.

Depends on zenoh and the standard library only (never on the payload's own code), so tests
use it as an independent ground-side peer and operators as a quick look at a live payload::

    python payload/publish/listen.py --connect tcp/127.0.0.1:7447 --get status --get config

Lines: ``{"event": "sample", "key", "recv_ns", "message" (parsed JSON), "attachment_len",
"attachment_head" (hex of the first 4 bytes)}``, ``{"event": "alive", "key", "kind":
"put"|"delete", "recv_ns"}``, ``{"event": "reply", "key", "message"}`` or
``{"event": "reply_error", "error"}``, and finally ``{"event": "end"}``.
"""

from __future__ import annotations

import argparse
import json
import sys
import threading
import time
from typing import Any

import zenoh

_out_lock = threading.Lock()


def emit(obj: dict[str, Any]) -> None:
    with _out_lock:
        sys.stdout.write(json.dumps(obj) + "\n")
        sys.stdout.flush()


# A ground side is started before the payload: retry every 0.1 s growing to 0.5 s, not
# zenoh's peer default of 1 s doubling to 4 s, which missed the payload's first seconds.
GROUND_CONNECT_RETRY = {"period_init_ms": 100, "period_max_ms": 500,
                        "period_increase_factor": 1.5}


def _parse(payload: bytes) -> Any:
    try:
        return json.loads(payload)
    except ValueError:
        return {"unparsed": payload[:64].hex()}


def main(connect: list[str], prefix: str, vehicle: str, gets: list[str], duration_s: float,
         get_delay_s: float) -> None:
    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("connect/endpoints", json.dumps(connect))
    conf.insert_json5("connect/retry", json.dumps(GROUND_CONNECT_RETRY))
    conf.insert_json5("listen/endpoints", "[]")
    conf.insert_json5("scouting/multicast/enabled", "false")
    base = f"{prefix}/{vehicle}/payload"

    def on_sample(s: zenoh.Sample) -> None:
        att = s.attachment.to_bytes() if s.attachment is not None else b""
        emit({"event": "sample", "key": str(s.key_expr), "recv_ns": time.time_ns(),
              "message": _parse(s.payload.to_bytes()), "attachment_len": len(att),
              "attachment_head": att[:4].hex()})

    def on_alive(s: zenoh.Sample) -> None:
        kind = "put" if s.kind == zenoh.SampleKind.PUT else "delete"
        emit({"event": "alive", "key": str(s.key_expr), "kind": kind, "recv_ns": time.time_ns()})

    with zenoh.open(conf) as session:
        session.declare_subscriber(f"{base}/**", on_sample)
        session.liveliness().declare_subscriber(f"{base}/alive", on_alive, history=True)
        emit({"event": "ready"})
        t_end = time.monotonic() + duration_s
        if gets:
            time.sleep(get_delay_s)
            for what in gets:
                # NONE: the alert history answers one reply per alert, all on one key, and
                # zenoh's default consolidation kept only one of them
                for reply in session.get(f"{base}/{what}", timeout=3.0,
                                         consolidation=zenoh.ConsolidationMode.NONE):
                    if reply.ok is not None:
                        emit({"event": "reply", "key": str(reply.ok.key_expr),
                              "message": _parse(reply.ok.payload.to_bytes())})
                    elif reply.err is not None:
                        emit({"event": "reply_error",
                              "error": reply.err.payload.to_bytes().decode(errors="replace")})
        while time.monotonic() < t_end:
            time.sleep(0.05)
    emit({"event": "end"})


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--connect", action="append", default=[],
                    help="endpoint of the payload, e.g. tcp/127.0.0.1:7447 (repeatable)")
    ap.add_argument("--prefix", default="uas")
    ap.add_argument("--vehicle", default="uas1")
    ap.add_argument("--get", action="append", default=[],
                    help="query status, config or alerts/history[?since=<seq>]")
    ap.add_argument("--duration", type=float, default=10.0, help="seconds to listen")
    ap.add_argument("--get-delay", type=float, default=0.5,
                    help="seconds to wait before querying (session establishment)")
    a = ap.parse_args()
    main(a.connect or ["tcp/127.0.0.1:7447"], a.prefix, a.vehicle, a.get, a.duration,
         a.get_delay)
