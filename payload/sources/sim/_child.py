"""The simulator's child process (``payload.sources.sim.process``): reads a pickled
``SimConfig`` on stdin and writes the stream to the pipe whose fd is its argument, as pickled
``(kind, item)`` records: ``("batch", EventBatch)`` per batch, then ``("end", None)``, or
``("error", text)``.

Run as ``python -m payload.sources.sim._child FD``; never by hand.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import pickle
import signal
import sys
import traceback


def main() -> int:
    # the terminal's Ctrl-C and hang-up reach the whole process group: the run loop decides
    # when the stream stops (it closes the pipe or sends SIGTERM; run.on_hangup may fly on);
    # and no orphan outlives the loop
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGHUP, signal.SIG_IGN)
    with contextlib.suppress(Exception):
        ctypes.CDLL(None).prctl(1, int(signal.SIGTERM))  # PR_SET_PDEATHSIG (Linux)
    cfg = pickle.load(sys.stdin.buffer)
    # the records go to their own pipe (fd in argv), not stdout: anything printed (a
    # library's notice, a sitecustomize) cannot corrupt the stream
    out = os.fdopen(int(sys.argv[1]), "wb", buffering=1 << 20)
    try:
        from payload.sources.sim.source import SimSource

        for batch in SimSource(cfg):
            pickle.dump(("batch", batch), out, protocol=pickle.HIGHEST_PROTOCOL)
            out.flush()  # the loop gets each batch as it is made (a paced run waits on it)
        pickle.dump(("end", None), out, protocol=pickle.HIGHEST_PROTOCOL)
    except (BrokenPipeError, KeyboardInterrupt):
        return 0  # the loop stopped reading: its run is over
    except Exception as exc:  # the loop names it in its SourceError
        with contextlib.suppress(BrokenPipeError):
            text = f"{type(exc).__name__}: {exc}\n{traceback.format_exc(limit=4)}"
            pickle.dump(("error", text), out, protocol=pickle.HIGHEST_PROTOCOL)
        return 1
    with contextlib.suppress(BrokenPipeError):
        out.flush()
    return 0


if __name__ == "__main__":
    sys.exit(main())
