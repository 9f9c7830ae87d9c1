"""``gcs-ground``: the zenoh ground app from the command line.

    gcs-ground --connect tcp/127.0.0.1:7447 [--connect ...] [--vehicle uas1 ...]
               [--rules configs/gcs_rules.toml] [--journal logs/gcs_alerts.jsonl]
               [--http-port 8080] [--view on|off|auto] [--events]

stdin takes operator commands: ``ack <id>``, ``ack all``, ``quit``. ``--events`` prints one
JSON line per event on stdout (``ready`` with the view's URL, ``presence``, ``alert``,
``ack``), for scripts and tests.
"""

from __future__ import annotations

import argparse
import json
import logging
import signal
import sys
import threading
import time
from typing import Any

import zenoh

from gcs_plugin.ground import view
from gcs_plugin.ground.app import GroundApp
from gcs_plugin.ground.rules import RulesConfig, load_rules
from gcs_plugin.ground.web import WebView
from payload.errors import ConfigError

_out = threading.Lock()
log = logging.getLogger(__name__)


def _print(text: str) -> None:
    with _out:
        sys.stdout.write(text + "\n")
        sys.stdout.flush()


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(prog="gcs-ground", description=__doc__.splitlines()[0])
    ap.add_argument("--connect", action="append", default=[],
                    help="zenoh endpoint of a payload or router (repeatable)")
    ap.add_argument("--listen", action="append", default=[], help="endpoints to listen on")
    ap.add_argument("--vehicle", action="append", default=[],
                    help="vehicle name to follow (repeatable; default: all)")
    ap.add_argument("--prefix", default="uas", help="key prefix (zenoh.key_prefix)")
    ap.add_argument("--rules", default=None, help="alert rules TOML (configs/gcs_rules.toml)")
    ap.add_argument("--journal", default="logs/gcs_alerts.jsonl", help="alert journal file")
    ap.add_argument("--http-host", default="127.0.0.1")
    ap.add_argument("--http-port", type=int, default=8080, help="browser view port (0: any)")
    ap.add_argument("--no-http", action="store_true", help="no browser view")
    ap.add_argument("--view", choices=("auto", "on", "off"), default="auto",
                    help="terminal view (auto: when stdout is a terminal)")
    ap.add_argument("--view-period-s", type=float, default=1.0)
    ap.add_argument("--events", action="store_true", help="JSON event lines on stdout")
    ap.add_argument("--duration-s", type=float, default=0.0, help="stop after this (0: never)")
    a = ap.parse_args(argv)
    if not a.connect and not a.listen:
        a.connect = ["tcp/127.0.0.1:7447"]
    return a


def _commands(app: GroundApp, stop: threading.Event) -> None:
    for line in sys.stdin:
        words = line.split()
        if not words:
            continue
        if words[0] == "quit":
            stop.set()
            return
        if words[0] == "ack" and len(words) == 2 and (words[1] == "all" or words[1].isdigit()):
            done = app.ack(None if words[1] == "all" else int(words[1]), by="terminal")
            _print(f"acknowledged {[a.alert_id for a in done]}")
        else:
            _print("commands: ack <id> | ack all | quit")


def main(argv: list[str] | None = None) -> int:
    a = parse_args(argv)
    try:
        rules = load_rules(a.rules)
    except ConfigError as exc:
        print(f"gcs-ground: {exc}", file=sys.stderr)
        return 2
    stop = threading.Event()
    # SIGTERM/SIGINT stop the loop; the caller's handlers come back afterwards, since a stale
    # handler that only sets this dead Event would make that process ignore both for good
    prev: dict[signal.Signals, Any] = {}
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGTERM, signal.SIGINT):
            prev[sig] = signal.signal(sig, lambda *_: stop.set())
    try:
        return _serve(a, rules, stop)
    finally:
        for sig, handler in prev.items():
            signal.signal(sig, handler)


def _serve(a: argparse.Namespace, rules: RulesConfig, stop: threading.Event) -> int:
    on_event = (lambda obj: _print(json.dumps(obj))) if a.events else None
    try:
        app = GroundApp(a.connect, rules, a.journal, a.vehicle or ("*",), a.prefix, a.listen,
                        on_event)
    except (zenoh.ZError, OSError) as exc:
        print(f"gcs-ground: cannot start (connect {a.connect}, listen {a.listen}): {exc}",
              file=sys.stderr)
        return 2
    web = None
    try:
        if not a.no_http:
            try:
                web = WebView(app, a.http_host, a.http_port)
            except OSError as exc:
                print(f"gcs-ground: cannot serve the operator view on {a.http_host}:"
                      f"{a.http_port}: {exc} (another gcs-ground there? --http-port 0 takes "
                      "any free port, --no-http none)", file=sys.stderr)
                return 2
        ready: dict[str, Any] = {"event": "ready", "url": None if web is None else web.url,
                                 "journal": a.journal}
        if a.events:
            _print(json.dumps(ready))
        elif web is not None:
            print(f"gcs-ground: operator view at {web.url}; live map for Google Earth or QGIS: "
                  f"{web.url}live-link.kml", file=sys.stderr)
        threading.Thread(target=_commands, args=(app, stop), daemon=True).start()
        screen = _Screen(app)
        show = a.view == "on" or (a.view == "auto" and sys.stdout.isatty() and not a.events)
        t_end = time.monotonic() + a.duration_s if a.duration_s > 0 else float("inf")
        while not stop.wait(a.view_period_s) and time.monotonic() < t_end:
            if show:
                _print("\x1b[2J\x1b[H" + screen.text())
    finally:
        if web is not None:
            web.close()
        app.close()
    return 0


class _Screen:
    """The terminal view, or what stopped it: a message it could not draw must not stop the
    app (its alerts, journal and browser view go on), nor go unsaid. Logged once per error,
    not once a second."""

    def __init__(self, app: GroundApp) -> None:
        self.app = app
        self.last_error = ""
        self.failures = 0

    def text(self) -> str:
        try:
            out = view.render(self.app.state.snapshot())
        except Exception as exc:
            self.failures += 1
            why = f"{type(exc).__name__}: {exc}"
            if why != self.last_error:
                log.exception("terminal view failed")
            self.last_error = why
            return (f"== UAS payload ground view: cannot draw this screen ({why}); the app "
                    "goes on (alerts are journaled)")
        self.last_error = ""
        return out


if __name__ == "__main__":
    sys.exit(main())
