"""Signals and screen output of ``payload run`` (a private helper of :mod:`payload.runner`).

SIGTERM / SIGINT stop the run cleanly (links closed, log finalised); a second one leaves at
once. SIGHUP follows ``run.on_hangup``. The screen output survives a lost terminal.
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Callable
from types import FrameType
from typing import Any

from payload.config.schema import HangupAction


class StopSignalError(KeyboardInterrupt):
    """A second SIGTERM/SIGINT: leave the loop now.

    A ``KeyboardInterrupt``, not an ``Exception``: the handlers that keep a fault from
    stopping the loop (``except Exception`` around a sink, a camera read, a log record) took
    it for one of theirs (a Ctrl-C inside the sinks' guard disabled the recorder sink as
    failed, and the run went on), and code that lets Ctrl-C through lets this through too."""


class RunSignals:
    """SIGTERM/SIGINT -> ``stop`` flag (checked per slice); a second one raises. SIGHUP (the
    terminal or SSH session went away) used to kill the process before the log was
    finalised; it now stops the run the same way, or with ``run.on_hangup = continue`` is
    counted and flown through with the terminal output switched off (``echo``)."""

    def __init__(self, on_hangup: HangupAction = HangupAction.STOP,
                 echo: SafeEcho | None = None) -> None:
        self.stop = threading.Event()
        self.hangups = 0
        self._on_hangup = on_hangup
        self._echo = echo
        self._prev: dict[int, Any] = {}
        self._finalising = False

    def finalising(self) -> None:
        """The loop is over, only closing is left: a further signal no longer raises. Raised
        inside the links' or the recorder's close, it left the log without its footer."""
        self._finalising = True

    def _handler(self, signum: int, frame: FrameType | None) -> None:
        if self.stop.is_set() and not self._finalising:
            raise StopSignalError(signal.Signals(signum).name)
        self.stop.set()

    def _hangup(self, signum: int, frame: FrameType | None) -> None:
        if self._on_hangup is HangupAction.STOP:
            self._handler(signum, frame)
            return
        self.hangups += 1
        if self._echo is not None:
            self._echo.off()  # the terminal is gone: writing to it would fail (EIO)

    def __enter__(self) -> RunSignals:
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGTERM, signal.SIGINT):
                self._prev[sig] = signal.signal(sig, self._handler)
            # started under nohup (SIGHUP ignored): the user asked to fly through hang-ups
            if hasattr(signal, "SIGHUP") and signal.getsignal(signal.SIGHUP) is not signal.SIG_IGN:
                self._prev[signal.SIGHUP] = signal.signal(signal.SIGHUP, self._hangup)
        return self

    def __exit__(self, *exc: object) -> None:
        for sig, prev in self._prev.items():
            signal.signal(sig, prev)


class SafeEcho:
    """The run's screen output; a write that fails (the terminal hung up: EIO, EPIPE) or
    :meth:`off` silences it for the rest of the run instead of failing the loop."""

    def __init__(self, echo: Callable[[str], None]) -> None:
        self._echo = echo
        self.on = True

    def off(self) -> None:
        self.on = False

    def __call__(self, text: str) -> None:
        if not self.on:
            return
        try:
            self._echo(text)
        except OSError:
            self.on = False
