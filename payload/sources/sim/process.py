"""The simulator in its own process, so that a second core renders while the run loop's
core detects, tracks and publishes.

In the loop's own thread the simulator's render and the pipeline add up (6 s of day hover
in 7.7 s wall with every sink on; the render alone is ~0.7 CPU-s per simulated second), and
a thread beside it does not help: both queue for the GIL between kernel calls
(docs/simulator.md, round 6). A child process does not share the GIL. It runs the same
:class:`SimSource` on the same config, so the stream is the same, batch for batch.

Lifecycle: the child (``python -m payload.sources.sim._child``, a fresh interpreter: forking
the run loop, with zenoh's and the recorder's threads, is not safe) starts when the stream
is first iterated, reads the config on stdin and writes pickled batches to a pipe of their own
(not its stdout) whose 1 MiB buffer is how far it renders ahead before it waits. It ignores the terminal's Ctrl-C and
hang-up (the run loop decides when to stop) and dies with the run loop's process (PR_SET_PDEATHSIG).
:meth:`close` stops it. A child that fails sends its error, which ends the stream with a
:class:`SourceError` naming it; one that dies (killed, out of memory) does too, with its
exit code.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import pickle
import subprocess
import sys
from collections.abc import Iterator
from typing import IO, Any

from payload.config.schema import SimConfig
from payload.errors import SourceError
from payload.events import EventBatch
from payload.sources.base import SourceBase
from payload.sources.sim.source import SimSource

_F_SETPIPE_SZ = 1031  # Linux fcntl: the pipe's buffer, how far the child renders ahead
_PIPE_BYTES = 1 << 20  # the unprivileged maximum (/proc/sys/fs/pipe-max-size): ~12 batches


class SimProcessSource(SourceBase):
    """:class:`SimSource` rendered in a child process; the same batches, in order.

    :param cfg: the simulator config.
    """

    def __init__(self, cfg: SimConfig) -> None:
        local = SimSource(cfg)  # cheap (plans the flight): the sensor and recording info
        self._sensor, self._info = local.sensor, local.info
        self.cfg = cfg
        self._proc: subprocess.Popen[bytes] | None = None
        self._out: IO[bytes] | None = None

    def __iter__(self) -> Iterator[EventBatch]:
        self.close()  # a second iteration replays the stream from a fresh child
        env = dict(os.environ)
        root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.dirname(
            os.path.abspath(__file__)))))
        env["PYTHONPATH"] = os.pathsep.join(p for p in (root, env.get("PYTHONPATH")) if p)
        r_fd, w_fd = os.pipe()  # the records' own pipe: the child's stdout stays the user's
        with contextlib.suppress(OSError):
            fcntl.fcntl(r_fd, _F_SETPIPE_SZ, _PIPE_BYTES)
        try:
            # -P: no working directory first on the child's sys.path, where a payload.py or
            # payload/ of the user's would be imported instead of the package (PYTHONPATH is)
            proc = self._proc = subprocess.Popen(
                [sys.executable, "-P", "-m", "payload.sources.sim._child", str(w_fd)],
                stdin=subprocess.PIPE, pass_fds=(w_fd,), env=env)
        except BaseException:
            os.close(r_fd)
            raise
        finally:
            os.close(w_fd)  # the child's copy is the only writer: EOF when it exits
        self._out = os.fdopen(r_fd, "rb")
        assert proc.stdin is not None
        try:
            pickle.dump(self.cfg, proc.stdin, protocol=pickle.HIGHEST_PROTOCOL)
        except BrokenPipeError:
            pass  # a child that died at start: its exit code is reported below
        finally:
            with contextlib.suppress(BrokenPipeError):
                proc.stdin.close()
        out: IO[bytes] = self._out
        try:
            while True:
                try:
                    kind, item = pickle.load(out)
                except EOFError:
                    code = proc.wait()
                    raise SourceError(f"the simulator process (pid {proc.pid}) ended without "
                                      f"finishing its stream, exit code {code}") from None
                except pickle.UnpicklingError as exc:
                    # cut short (truncated): a child killed while it wrote, the usual case
                    # when it waits on a full pipe; its exit code says why
                    with contextlib.suppress(subprocess.TimeoutExpired):
                        proc.wait(2.0)
                    if proc.returncode:
                        raise SourceError(f"the simulator process (pid {proc.pid}) ended "
                                          "without finishing its stream, exit code "
                                          f"{proc.returncode}") from None
                    raise SourceError(f"the simulator process (pid {proc.pid}) sent a "
                                      f"damaged record: {exc}") from None
                if kind == "batch":
                    yield item
                elif kind == "end":
                    return
                else:
                    raise SourceError(f"the simulator process failed: {item}")
        finally:
            if self._proc is proc:
                self.close()
            else:  # close() or a newer iteration took over: stop this stream's child only
                _stop(proc, out)

    def close(self) -> None:
        """Stop the child (if running)."""
        proc, self._proc = self._proc, None
        out, self._out = self._out, None
        _stop(proc, out)

    @property
    def child_pid(self) -> int | None:
        """The child's pid while it runs (tests, diagnostics)."""
        return None if self._proc is None else int(self._proc.pid)

    def snapshot(self) -> dict[str, Any] | None:
        return None


def _stop(proc: subprocess.Popen[bytes] | None, out: IO[bytes] | None) -> None:
    """Stop a child (terminate, then kill), reap it and close its records' pipe."""
    if proc is not None:
        if proc.poll() is None:
            proc.terminate()
            try:
                proc.wait(2.0)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(2.0)
    if out is not None:
        out.close()
