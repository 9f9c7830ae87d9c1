"""Stream-time order of decoded file events: jitter sorted, resets and implausible gaps refused.

Every stage downstream assumes non-decreasing timestamps (the tracker refuses time going
back; packaging, the APM decay and the frames cut by time). A file can break that in two
ways no decoder notices:

- **time goes back**: a camera timestamp reset (DAVIS re-sync, a device re-plugged
  mid-recording) or two recordings joined end to end. A stable sort of such a chunk
  interleaves two time bases into one scene, so a step back of more than
  :data:`MAX_DISORDER_US` is reported as damage at that event (the run ends there with
  everything before it processed and logged) instead of being sorted;
- **time jumps ahead** by more than the source's ``max_gap_us`` (``source.max_gap_s``): a
  damaged timestamp or a paused recording. Replayed as it stands, a 3 h jump kept a fast
  replay busy with empty packages for ~35 min (5 s of stream per wall second) and a
  real-time replay silent for 3 h; it is reported the same way, naming the key that lets a
  user replay across it.

Smaller disorder is sensor jitter (USB packets, multi-source jAER files): sorted inside a
chunk, and an event of a later chunk that is a little older than the previous chunk's last
event is moved up to that time and counted (``late_events_clamped``). None of the
recordings in ``shared/data/real`` has any disorder or a gap above 61 ms.
"""

from __future__ import annotations

import numpy as np

from payload.errors import CorruptFileError
from payload.events import EventArray

# Larger than any USB packet or multi-source reordering (DAVIS/Prophesee packets are
# ordered; jAER's merged sources lag by < 1 ms), far smaller than a reset, which jumps back
# by the time recorded since the last one (seconds or more).
MAX_DISORDER_US = 10_000
DEFAULT_MAX_GAP_US = 60_000_000  # the default of source.max_gap_s


def max_step_back_us(t: np.ndarray) -> int:
    """Largest amount (µs) by which an event is older than an event before it."""
    if len(t) < 2:
        return 0
    return int((np.maximum.accumulate(t) - t).max())


def _duration(us: int) -> str:
    s = us / 1e6
    if s >= 3600:
        return f"{s / 3600:.1f} h"
    if s >= 1:
        return f"{s:.1f} s"
    return f"{us / 1e3:.1f} ms"


class TimeOrder:
    """Checks one stream's chunks in order (see the module docstring).

    :param path: the file, for error messages.
    :param max_gap_us: largest forward jump between consecutive events accepted (µs);
        0 = no limit.
    """

    def __init__(self, path: str, max_gap_us: int = DEFAULT_MAX_GAP_US) -> None:
        if max_gap_us < 0:
            raise ValueError(f"max_gap_us must be >= 0, got {max_gap_us}")
        self.path = path
        self.max_gap_us = max_gap_us
        self.last_t_us: int | None = None
        self.events_seen = 0
        self.late_events_clamped = 0

    def check(self, chunk: EventArray) -> tuple[EventArray, CorruptFileError | None]:
        """The chunk's events up to the first reset or gap, sorted and not older than the
        stream so far, and the error to raise after them (``None``: the whole chunk is fine)."""
        t = chunk["t"]
        floor = self.last_t_us
        run = np.maximum.accumulate(t)
        if floor is not None:
            run = np.maximum(run, floor)
        back = run - t
        n = len(t)
        found: list[tuple[int, str, str]] = []  # (event index, what, what to do): earliest wins
        over = np.flatnonzero(back > MAX_DISORDER_US)
        if len(over):
            i = int(over[0])
            found.append((i, f"event timestamps go back by {_duration(int(back[i]))} (to "
                             f"{int(t[i])} µs after {int(run[i])} µs): a camera timestamp reset "
                             "or two recordings joined end to end",
                          "split the file there to replay the rest"))
        if self.max_gap_us and n:
            prev = np.empty(n, np.int64)
            prev[0] = floor if floor is not None else t[0]
            prev[1:] = run[:-1]
            jumps = np.flatnonzero(run - prev > self.max_gap_us)
            if len(jumps):
                j = int(jumps[0])
                found.append((j, f"event timestamps jump ahead by "
                                 f"{_duration(int(run[j] - prev[j]))} (from {int(prev[j])} to "
                                 f"{int(t[j])} µs), more than source.max_gap_s = "
                                 f"{self.max_gap_us / 1e6:g} s: a damaged timestamp or a paused "
                                 "recording",
                          "set source.max_gap_s higher, or 0, to replay across it"))
        bad, err = n, None
        if found:
            bad, why, hint = min(found, key=lambda f: f[0])  # a tie: the reset, found first
            err = CorruptFileError(self.path, self.events_seen + bad,
                                   f"{why}; the events before it were read ({hint})", "event")
        good = chunk[:bad]
        if len(good) > 1 and bool(np.any(back[:bad] > 0)):  # disorder: the maximum run has it
            good = good[np.argsort(good["t"], kind="stable")]
        if floor is not None and len(good) and int(good["t"][0]) < floor:
            late = good["t"] < floor
            good = good.copy()
            good["t"][late] = floor
            self.late_events_clamped += int(late.sum())
        self.events_seen += bad
        if len(good):
            self.last_t_us = int(good["t"][-1])
        return good, err
