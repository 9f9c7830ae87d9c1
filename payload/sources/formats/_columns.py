"""Shared conversion of column arrays (HDF5, NPZ, NPY) into ``EVENT_DTYPE``.

Time units: a unit named in the file wins (``s``, ``ms``, ``us``, ``ns``); otherwise floating
timestamps are seconds and integers are microseconds. Polarity: any value > 0 is ON, so both
0/1 and -1/+1 conventions work.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from payload.events import EVENT_DTYPE, EventArray

UNIT_TO_US = {"s": 1e6, "ms": 1e3, "us": 1.0, "ns": 1e-3}
_UNIT_ALIASES = {"sec": "s", "seconds": "s", "second": "s", "microseconds": "us", "µs": "us",
                 "usec": "us", "milliseconds": "ms", "nanoseconds": "ns", "nsec": "ns"}

# Column names seen in the wild, per role (first match wins).
T_NAMES = ("t", "ts", "timestamp", "timestamps", "time", "t_us")
X_NAMES = ("x", "xs")
Y_NAMES = ("y", "ys")
P_NAMES = ("p", "ps", "polarity", "pol", "polarities")


def pick(names: Any, candidates: tuple[str, ...]) -> str | None:
    present = set(names)
    return next((c for c in candidates if c in present), None)


def normalise_unit(raw: Any) -> str | None:
    """A unit attribute/array value (bytes, str, 0-d array) as one of ``UNIT_TO_US``."""
    if raw is None:
        return None
    if isinstance(raw, np.ndarray):
        raw = raw.item() if raw.shape == () else raw.tolist()
    if isinstance(raw, bytes):
        raw = raw.decode(errors="replace")
    u = str(raw).strip().lower()
    u = _UNIT_ALIASES.get(u, u)
    if u not in UNIT_TO_US:
        raise ValueError(f"unknown time unit {raw!r}; expected one of {sorted(UNIT_TO_US)}")
    return u


def time_unit_for(dtype: np.dtype[Any], declared: str | None) -> tuple[str, bool]:
    """``(unit, inferred)`` for a timestamp column."""
    if declared is not None:
        return declared, False
    return ("s" if np.issubdtype(dtype, np.floating) else "us"), True


def to_events(t: np.ndarray, x: np.ndarray, y: np.ndarray, p: np.ndarray, unit: str,
              t_offset_us: int = 0) -> EventArray:
    """Columns -> ``EVENT_DTYPE`` (vectorised). Times are rounded to whole µs."""
    out: EventArray = np.empty(t.shape[0], dtype=EVENT_DTYPE)
    scale = UNIT_TO_US[unit]
    if np.issubdtype(t.dtype, np.floating) or scale < 1.0:
        out["t"] = np.rint(t.astype(np.float64) * scale).astype(np.int64)
    elif scale == 1.0:
        out["t"] = t
    else:
        out["t"] = t.astype(np.int64) * int(scale)
    if t_offset_us:
        out["t"] += t_offset_us
    for name, col in (("x", x), ("y", y)):
        out[name] = col
        if col.dtype.kind not in "iu" or col.dtype.itemsize > 2:
            # the int16 field wraps a wider value into range (x = 65541 became 5, a valid
            # pixel): one no int16 holds is made -1, outside every sensor, so the range check
            # reports it as damage (NaN too)
            wide = ~((col >= 0) & (col <= np.iinfo(np.int16).max))
            if wide.any():
                out[name][wide] = -1
    out["p"] = p > 0
    return out


def first_out_of_range(ev: EventArray, width: int, height: int) -> int | None:
    """Index of the first event outside the sensor, or None."""
    bad = (ev["x"] < 0) | (ev["x"] >= width) | (ev["y"] < 0) | (ev["y"] >= height)
    if not bad.any():
        return None
    return int(np.argmax(bad))


def attr(mappings: tuple[Mapping[str, Any], ...], *names: str) -> Any:
    """The first attribute among ``names`` found in any of ``mappings`` (in order)."""
    for m in mappings:
        for n in names:
            if n in m:
                return m[n]
    return None
