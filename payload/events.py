"""The one event representation of the project.

``EVENT_DTYPE`` is a 16-byte structured dtype: ``t`` int64 µs at offset 0, ``x`` int16 at 8,
``y`` int16 at 10, ``p`` uint8 at 12 (1 = ON, 0 = OFF), 3 bytes of padding. It is laid out
like dv-processing's and expelliarmus' event arrays so buffers can be shared without copies.

An :class:`EventBatch` is a time-ordered slice of events that knows the sensor size and the
stream-time interval ``[t_begin_us, t_end_us)`` it covers (an interval can be empty of
events: silence is information too). Side records that fall in the interval (ground truth,
telemetry, the camera's IMU) travel with the batch so that every consumer sees them in stream
order.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from payload.imu import NO_IMU, ImuArray

EVENT_DTYPE: np.dtype[Any] = np.dtype(
    {
        "names": ["t", "x", "y", "p"],
        "formats": ["<i8", "<i2", "<i2", "u1"],
        "offsets": [0, 8, 10, 12],
        "itemsize": 16,
    }
)
"""Structured dtype of one event: t (µs), x, y (px), p (1 ON / 0 OFF)."""

EventArray = npt.NDArray[np.void]

MAX_WIDTH_PX = 4096
MAX_HEIGHT_PX = 4096


def empty_events(n: int = 0) -> EventArray:
    """Return an uninitialised (``n > 0``) or empty event array."""
    return np.empty(n, dtype=EVENT_DTYPE)


def make_events(
    t: npt.ArrayLike, x: npt.ArrayLike, y: npt.ArrayLike, p: npt.ArrayLike
) -> EventArray:
    """Build an event array from four columns (converted and bounds-checked by numpy)."""
    t_arr = np.asarray(t, dtype=np.int64)
    out = np.empty(t_arr.shape[0], dtype=EVENT_DTYPE)
    out["t"] = t_arr
    out["x"] = np.asarray(x)
    out["y"] = np.asarray(y)
    out["p"] = np.asarray(p) != 0
    return out


def concat_events(parts: Sequence[EventArray]) -> EventArray:
    """Concatenate event arrays keeping ``EVENT_DTYPE`` (``np.concatenate`` would promote
    the structured dtype to a packed one without padding)."""
    n = sum(int(p.shape[0]) for p in parts)
    out = np.empty(n, dtype=EVENT_DTYPE)
    raw = out.view(np.uint8)
    size = EVENT_DTYPE.itemsize
    i = 0
    for part in parts:
        k = int(part.shape[0])
        if part.dtype == EVENT_DTYPE and part.flags.c_contiguous:
            # whole records as bytes: a structured slice assignment converts field by
            # field (~15 ns an event, the packager's whole cost at 12 Mev/s)
            raw[i * size:(i + k) * size] = part.view(np.uint8)
        else:
            out[i : i + k] = part
        i += k
    return out


def as_events(arr: np.ndarray) -> EventArray:
    """Return ``arr`` as ``EVENT_DTYPE`` (a copy only when the layout differs)."""
    if arr.dtype == EVENT_DTYPE:
        return arr
    names = arr.dtype.names or ()
    missing = [n for n in ("t", "x", "y", "p") if n not in names]
    if missing:
        raise ValueError(f"event array lacks fields {missing}; has {list(names)}")
    return make_events(arr["t"], arr["x"], arr["y"], arr["p"])


@dataclass(frozen=True, slots=True)
class Sensor:
    """Geometry of the sensor that produced a stream."""

    width_px: int
    height_px: int
    name: str = "unknown"

    def __post_init__(self) -> None:
        if not 1 <= self.width_px <= MAX_WIDTH_PX:
            raise ValueError(f"width_px must be in [1, {MAX_WIDTH_PX}], got {self.width_px}")
        if not 1 <= self.height_px <= MAX_HEIGHT_PX:
            raise ValueError(f"height_px must be in [1, {MAX_HEIGHT_PX}], got {self.height_px}")


@dataclass(frozen=True, slots=True)
class EventBatch:
    """Events of the interval ``[t_begin_us, t_end_us)`` plus the side records inside it.

    :param events: ``EVENT_DTYPE`` array sorted by ``t`` (non-decreasing).
    :param sensor: the sensor geometry; every event has ``0 <= x < width``, ``0 <= y < height``.
    :param t_begin_us: start of the covered stream-time interval (inclusive).
    :param t_end_us: end of the covered interval (exclusive), ``>= t_begin_us``.
    :param truth: ground-truth samples (``payload.truth.TruthSample``) with time in the interval.
    :param telemetry: vehicle telemetry samples (``payload.truth.TelemetrySample``) likewise.
    :param imu: the camera's IMU samples (``payload.imu.IMU_DTYPE``, sorted by ``t``) likewise
        (a stream's first batch also holds those from before it, as with truth); ``NO_IMU``
        (empty, shared) when the source has none.
    """

    events: EventArray
    sensor: Sensor
    t_begin_us: int
    t_end_us: int
    truth: Sequence[Any] = field(default=())
    telemetry: Sequence[Any] = field(default=())
    imu: ImuArray = field(default_factory=lambda: NO_IMU)

    def __len__(self) -> int:
        return int(self.events.shape[0])

    @property
    def span_us(self) -> int:
        return self.t_end_us - self.t_begin_us

    def with_events(self, events: EventArray) -> EventBatch:
        """Same interval and side records, other events (the output of a filter stage)."""
        return EventBatch(events, self.sensor, self.t_begin_us, self.t_end_us,
                          self.truth, self.telemetry, self.imu)

    def validate(self) -> None:
        """Raise ``ValueError`` naming the first broken invariant (for sources and tests)."""
        ev = self.events
        if ev.dtype != EVENT_DTYPE:
            raise ValueError(f"events dtype is {ev.dtype}, expected EVENT_DTYPE")
        if self.t_end_us < self.t_begin_us:
            raise ValueError(f"t_end_us {self.t_end_us} < t_begin_us {self.t_begin_us}")
        imu_t = self.imu["t"]
        # no lower bound: as with truth, a stream's first batch also takes the side records
        # from before its first event
        if len(imu_t) and (np.any(np.diff(imu_t) < 0) or imu_t[-1] >= self.t_end_us):
            raise ValueError(f"IMU samples unsorted or not before t_end_us {self.t_end_us}")
        if len(ev) == 0:
            return
        t = ev["t"]
        if np.any(np.diff(t) < 0):
            raise ValueError("event timestamps are not sorted")
        if t[0] < self.t_begin_us or t[-1] >= self.t_end_us:
            raise ValueError(
                f"events span [{t[0]}, {t[-1]}] outside [{self.t_begin_us}, {self.t_end_us})"
            )
        if ev["x"].min() < 0 or ev["x"].max() >= self.sensor.width_px:
            raise ValueError(f"x outside [0, {self.sensor.width_px})")
        if ev["y"].min() < 0 or ev["y"].max() >= self.sensor.height_px:
            raise ValueError(f"y outside [0, {self.sensor.height_px})")
