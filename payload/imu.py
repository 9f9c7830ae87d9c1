"""The one IMU sample representation of the project (the event camera's inertial sensor).

Event cameras carry an IMU on the sensor board (DAVIS240/346: an InvenSense MPU-6x50 at
~1-2 kHz; DVXplorer: a Bosch BMI160), time-stamped by the camera's own clock, the clock of
its events. A drone flight's ego-rotation (yaw, the frame's vibration) is what that gyro
measures at the events' rate, where an autopilot's ATTITUDE at 50 Hz cannot follow a
10-25 Hz vibration. So the samples are decoded from every recording that has them, travel
with the events in :class:`payload.events.EventBatch` (``imu``), and are logged.

``IMU_DTYPE`` is a 40-byte structured dtype in SI units:

- ``t`` int64 µs, the stream clock of the events;
- ``ax``, ``ay``, ``az`` float32 m/s², the specific force (an IMU at rest reads +9.81
  upwards: gravity appears as an upward acceleration);
- ``gx``, ``gy``, ``gz`` float32 rad/s, the angular rate;
- ``temp_c`` float32 °C (NaN when the device does not report it);

in the IMU's own axes as the device reports them: no IMU-to-camera rotation is applied
(that is a calibration of the particular camera; the simulator's IMU is aligned with its
camera's axes, see ``docs/simulator.md``). Readers convert from their format's units (DV:
g and °/s; jAER: raw LSB at the configured full scale; ROS ``sensor_msgs/Imu``: SI).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import numpy.typing as npt

STANDARD_GRAVITY_MPS2 = 9.80665  # g0 (ISO 80000-3): DV and jAER report acceleration in g

IMU_DTYPE: np.dtype[Any] = np.dtype(
    {
        "names": ["t", "ax", "ay", "az", "gx", "gy", "gz", "temp_c"],
        "formats": ["<i8", "<f4", "<f4", "<f4", "<f4", "<f4", "<f4", "<f4"],
        "offsets": [0, 8, 12, 16, 20, 24, 28, 32],
        "itemsize": 40,
    }
)
"""Structured dtype of one IMU sample: t (µs), a* (m/s²), g* (rad/s), temp_c (°C)."""

ImuArray = npt.NDArray[np.void]

NO_IMU: ImuArray = np.empty(0, dtype=IMU_DTYPE)
NO_IMU.flags.writeable = False  # shared by every batch without IMU samples: never mutated


def empty_imu(n: int = 0) -> ImuArray:
    """An uninitialised (``n > 0``) or empty IMU array."""
    return np.empty(n, dtype=IMU_DTYPE)


def make_imu(t_us: npt.ArrayLike, accel_mps2: npt.ArrayLike, gyro_rad_s: npt.ArrayLike,
             temp_c: npt.ArrayLike | None = None) -> ImuArray:
    """Build an IMU array from the times (n,), accelerations (n, 3) m/s², angular rates
    (n, 3) rad/s and temperatures (n,) °C (None: unknown, NaN)."""
    t = np.asarray(t_us, dtype=np.int64).reshape(-1)
    a = np.asarray(accel_mps2, dtype=np.float64).reshape(-1, 3)
    g = np.asarray(gyro_rad_s, dtype=np.float64).reshape(-1, 3)
    if a.shape[0] != t.shape[0] or g.shape[0] != t.shape[0]:
        raise ValueError(f"IMU columns differ in length: t {t.shape[0]}, accel {a.shape[0]}, "
                         f"gyro {g.shape[0]}")
    out = np.zeros(t.shape[0], dtype=IMU_DTYPE)  # zeroed padding: logs and files reproduce
    out["t"] = t
    out["ax"], out["ay"], out["az"] = a[:, 0], a[:, 1], a[:, 2]
    out["gx"], out["gy"], out["gz"] = g[:, 0], g[:, 1], g[:, 2]
    out["temp_c"] = np.nan if temp_c is None else np.asarray(temp_c, dtype=np.float64)
    return out


def make_imu_g_dps(t_us: npt.ArrayLike, accel_g: npt.ArrayLike, gyro_dps: npt.ArrayLike,
                   temp_c: npt.ArrayLike | None = None) -> ImuArray:
    """As :func:`make_imu` from acceleration in g and angular rate in °/s (what DV, libcaer
    and dv-processing give), time-sorted."""
    return sort_imu(make_imu(t_us, np.asarray(accel_g, np.float64) * STANDARD_GRAVITY_MPS2,
                             np.deg2rad(np.asarray(gyro_dps, np.float64)), temp_c))


def concat_imu(parts: Sequence[ImuArray]) -> ImuArray:
    """Concatenate IMU arrays (an empty sequence or all-empty parts give ``NO_IMU``)."""
    parts = [p for p in parts if p.shape[0]]
    if not parts:
        return NO_IMU
    if len(parts) == 1:
        return parts[0]
    # whole records as bytes (``np.concatenate`` converts field by field and would leave
    # the padding uninitialised)
    out = np.zeros(sum(p.shape[0] for p in parts), dtype=IMU_DTYPE)
    raw = out.view(np.uint8)
    i = 0
    for p in parts:
        k = p.shape[0] * IMU_DTYPE.itemsize
        if p.dtype == IMU_DTYPE and p.flags.c_contiguous:
            raw[i:i + k] = p.view(np.uint8)
        else:
            out[i // IMU_DTYPE.itemsize:(i + k) // IMU_DTYPE.itemsize] = p
        i += k
    return out


def split_imu(imu: ImuArray, t_us: int) -> tuple[ImuArray, ImuArray]:
    """(samples with ``t < t_us``, the rest); ``imu`` sorted by ``t``."""
    if imu.shape[0] == 0:
        return NO_IMU, NO_IMU
    k = int(np.searchsorted(imu["t"], t_us, side="left"))
    return imu[:k], imu[k:]


def in_interval(imu: ImuArray, t_begin_us: int, t_end_us: int) -> ImuArray:
    """The samples with ``t_begin_us <= t < t_end_us`` (``imu`` sorted by ``t``)."""
    if imu.shape[0] == 0:
        return NO_IMU
    t = imu["t"]
    lo = int(np.searchsorted(t, t_begin_us, side="left"))
    hi = int(np.searchsorted(t, t_end_us, side="left"))
    return imu[lo:hi] if hi > lo else NO_IMU


def same_samples(a: ImuArray, b: ImuArray) -> bool:
    """Every field equal (NaN temperatures equal), padding ignored."""
    return a.shape == b.shape and all(
        np.array_equal(a[f], b[f], equal_nan=f != "t") for f in IMU_DTYPE.names or ())


def sort_imu(imu: ImuArray) -> ImuArray:
    """``imu`` in time order (stable: equal times keep file order), unchanged when sorted."""
    if imu.shape[0] < 2 or bool(np.all(np.diff(imu["t"]) >= 0)):
        return imu
    return imu[np.argsort(imu["t"], kind="stable")]


def imu_to_json(imu: ImuArray) -> dict[str, Any]:
    """One log record of consecutive samples (``/imu``, schema ``uas_payload.ImuPacket``):
    columns per sample, plus the packet's mean angular velocity and acceleration under the
    names of ROS ``sensor_msgs/Imu`` so that a Plot panel (Foxglove) can draw them as
    ``/imu.angular_velocity.z``. Unknown temperatures are written as null."""
    # one tolist() and plain lists: a record holds a few samples, and numpy's per-call
    # overhead was most of its cost (the recorder thread writes one per batch)
    rows = imu.tolist()
    n = len(rows)
    acc = [[r[1], r[2], r[3]] for r in rows]
    gyr = [[r[4], r[5], r[6]] for r in rows]
    t0 = int(rows[0][0])
    return {
        "timestamp": {"sec": t0 // 1_000_000, "nsec": (t0 % 1_000_000) * 1000},
        "t_us": [r[0] for r in rows],
        "accel_mps2": acc,
        "gyro_rad_s": gyr,
        "temp_c": [None if r[7] != r[7] else r[7] for r in rows],
        "angular_velocity": {k: sum(g[i] for g in gyr) / n for i, k in enumerate("xyz")},
        "linear_acceleration": {k: sum(a[i] for a in acc) / n for i, k in enumerate("xyz")},
    }


def imu_from_json(d: dict[str, Any]) -> ImuArray:
    """The samples of one ``imu_to_json`` record (``ValueError`` / ``KeyError`` when it is
    not one)."""
    if not d["t_us"]:
        return NO_IMU

    def col(rows: list[Any]) -> np.ndarray:  # the log writes NaN as null (JSON has no NaN)
        return np.array([[np.nan if v is None else v for v in r] for r in rows], np.float64)

    temp = [np.nan if v is None else v for v in d["temp_c"]]
    return make_imu(d["t_us"], col(d["accel_mps2"]), col(d["gyro_rad_s"]), temp)


_AXES = {"x": 0, "y": 1, "z": 2}


def axes_matrix(spec: str) -> np.ndarray:
    """The rotation taking IMU (device) axes to camera axes (OpenCV: x right, y down, z
    forward) from a mapping like ``"x,-y,-z"``: camera axis i is the signed device axis named
    i-th (``"x,y,z"``: aligned, the simulator's). ``ValueError`` naming what is wrong."""
    parts = [p.strip() for p in spec.split(",")]
    if len(parts) != 3:
        raise ValueError(f"IMU axes {spec!r}: give three signed axes, e.g. 'x,-y,-z'")
    m = np.zeros((3, 3))
    for i, p in enumerate(parts):
        sign = -1.0 if p.startswith("-") else 1.0
        name = p[1:] if p[:1] in ("+", "-") else p  # one sign at most: "+-y" is no axis
        if name not in _AXES:
            raise ValueError(f"IMU axes {spec!r}: {p!r} is not x, y or z (with - or +)")
        m[i, _AXES[name]] = sign
    if sorted(int(np.flatnonzero(row)[0]) for row in m) != [0, 1, 2] or np.linalg.det(m) < 0:
        raise ValueError(f"IMU axes {spec!r}: each axis once, and a rotation (right-handed), "
                         "not a mirror")
    return m
