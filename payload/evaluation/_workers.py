"""Worker processes of a campaign, one forked child per case, and a clean Ctrl-C.

``multiprocessing.Pool`` could not be stopped cleanly: Ctrl-C reached the parent and every
worker at once, the pool's shutdown signalled them again, and a worker that went back for a
task blocked on a queue lock the stopping parent held. The campaign hung until a second or
third Ctrl-C (reproduced 2 of 2 times on 2026-12-24 with ``payload evaluate --quick``).

Here each child runs in its own process group, so the terminal's Ctrl-C reaches the parent
only. The parent stops launching, sends each running child one SIGTERM (the runner stops
its flight at the next slice and finalises the log), waits up to ``grace_s`` for them, kills
what is left, and re-raises the KeyboardInterrupt. A second Ctrl-C while it waits sends a
second SIGTERM (the runner then interrupts at once, the log still finalised) and waits
``grace_s / 4`` more. Children also die with the parent (Linux PR_SET_PDEATHSIG). Results come
back over a pipe per child; a child that exits without one gives an error outcome.
"""

from __future__ import annotations

import contextlib
import os
import signal
import time
from collections.abc import Callable, Sequence
from multiprocessing import get_context
from multiprocessing.connection import Connection, wait
from typing import Any, TypeVar, cast

J = TypeVar("J")
R = TypeVar("R")


def _child(fn: Callable[[Any], Any], job: Any, conn: Connection,
           init: Callable[[], None]) -> None:
    os.setpgrp()  # the terminal's Ctrl-C goes to the parent, which stops each flight once
    init()
    result = fn(job)
    conn.send(result)
    conn.close()


def run_parallel(fn: Callable[[J], R], jobs: Sequence[J], n_procs: int,
                 init: Callable[[], None], on_result: Callable[[R], None],
                 on_lost: Callable[[J, int | None], R], grace_s: float = 30.0) -> None:
    """Run ``fn(job)`` for every job on up to ``n_procs`` forked children; ``on_result`` gets
    each result as it arrives (any order). ``on_lost(job, exitcode)`` makes the result of a
    child that died without one. Ctrl-C: see the module docstring.

    :raises KeyboardInterrupt: after the running children have stopped.
    """
    ctx = get_context("fork")
    pending = list(jobs)
    running: dict[Connection, tuple[Any, J]] = {}
    try:
        while pending or running:
            while pending and len(running) < n_procs:
                job = pending.pop(0)
                r, w = ctx.Pipe(duplex=False)
                proc = ctx.Process(target=_child, args=(fn, job, w, init), daemon=False)
                proc.start()
                w.close()  # the child's copy is the only writer: EOF when it exits
                running[r] = (proc, job)
            for ready in wait(list(running), timeout=1.0):
                conn = cast(Connection, ready)
                proc, job = running.pop(conn)
                try:
                    result = conn.recv()
                except EOFError:
                    result = None
                conn.close()
                proc.join()
                on_result(result if result is not None else on_lost(job, proc.exitcode))
    except KeyboardInterrupt:
        _stop([p for p, _ in running.values()], grace_s)
        raise


def _stop(procs: list[Any], grace_s: float) -> None:
    """SIGTERM each child once, wait, a second round on a second Ctrl-C, then kill."""
    for rounds, wait_s in ((1, grace_s), (2, grace_s / 4)):
        for p in procs:
            if p.is_alive():
                with contextlib.suppress(ProcessLookupError):
                    os.kill(p.pid, signal.SIGTERM)
        try:
            _join_all(procs, wait_s)
            break
        except KeyboardInterrupt:
            if rounds == 2:
                break
    for p in procs:
        if p.is_alive():
            p.kill()
        p.join(5.0)


def _join_all(procs: list[Any], timeout_s: float) -> None:
    end = time.monotonic() + timeout_s
    for p in procs:
        p.join(max(0.0, end - time.monotonic()))
