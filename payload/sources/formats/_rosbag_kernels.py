"""Compiled decoders for event payloads found in ROS bags.

- ``libcaer`` (``event_camera_msgs/EventPacket``, iniVation via libcaer_driver): 8 bytes per
  event, uint32 data (bit 0 valid, bit 1 polarity, y = bits 2..16, x = bits 17..31) and an
  int32 µs timestamp; event time in ns = ``time_base + ts * 1000``, plus 2**31 µs each time
  ``ts`` goes backwards inside one packet (event_camera_codecs' rule).
- ``mono`` (EventPacket): one uint64 per event, bits 0..31 = ns since ``time_base``,
  x = bits 32..47, y = bits 48..62, polarity = bit 63.
- ``dvs_msgs/EventArray`` and ``prophesee_event_msgs/EventArray``: arrays of
  ``{uint16 x, uint16 y, time ts, bool polarity}``, ROS 1 packed (13 bytes each) or CDR
  (ROS 2: every field aligned to its size, counted from the end of the 4-byte
  encapsulation header, so the stride alternates 14/16 bytes).
- ``sensor_msgs/Imu``: std_msgs/Header, then float64 fields only (orientation quaternion 4,
  its covariance 9, angular_velocity 3, covariance 9, linear_acceleration 3, covariance 9:
  296 bytes), ROS 1 packed right after the header, CDR aligned to 8 (from the CDR origin).
"""

from __future__ import annotations

import numpy as np

from payload._numba import njit

LIBCAER_ROLLOVER_NS = (1 << 31) * 1000


@njit
def decode_libcaer(
    raw: np.ndarray, time_base_ns: int, out_t: np.ndarray, out_x: np.ndarray,
    out_y: np.ndarray, out_p: np.ndarray,
) -> tuple[int, int]:
    """Decode ``len(raw) // 8`` libcaer polarity events; returns ``(n_events, n_invalid)``.
    Events with the valid bit clear are skipped and counted."""
    n = raw.shape[0] // 8
    high = time_base_ns
    last_low = np.int64(0)
    k = 0
    invalid = 0
    for i in range(n):
        b = i * 8
        data = (np.int64(raw[b]) | (np.int64(raw[b + 1]) << 8) | (np.int64(raw[b + 2]) << 16)
                | (np.int64(raw[b + 3]) << 24))
        ts = (np.int64(raw[b + 4]) | (np.int64(raw[b + 5]) << 8) | (np.int64(raw[b + 6]) << 16)
              | (np.int64(raw[b + 7]) << 24))
        if ts >= 1 << 31:
            ts -= 1 << 32  # int32
        if ts < last_low:
            high += LIBCAER_ROLLOVER_NS
        last_low = ts
        if (data & 1) == 0:
            invalid += 1
            continue
        out_t[k] = (high + ts * 1000) // 1000
        out_x[k] = (data >> 17) & 0x7FFF
        out_y[k] = (data >> 2) & 0x7FFF
        out_p[k] = (data >> 1) & 1
        k += 1
    return k, invalid


@njit
def decode_mono(
    raw: np.ndarray, time_base_ns: int, out_t: np.ndarray, out_x: np.ndarray,
    out_y: np.ndarray, out_p: np.ndarray,
) -> int:
    """Decode ``len(raw) // 8`` mono words (little-endian uint64); returns the count."""
    n = raw.shape[0] // 8
    for i in range(n):
        b = i * 8
        lo = (np.int64(raw[b]) | (np.int64(raw[b + 1]) << 8) | (np.int64(raw[b + 2]) << 16)
              | (np.int64(raw[b + 3]) << 24))
        x = np.int64(raw[b + 4]) | (np.int64(raw[b + 5]) << 8)
        hi = np.int64(raw[b + 6]) | (np.int64(raw[b + 7]) << 8)
        out_t[i] = (time_base_ns + lo) // 1000
        out_x[i] = x
        out_y[i] = hi & 0x7FFF
        out_p[i] = hi >> 15
    return n


@njit
def _u16(raw: np.ndarray, b: int) -> np.int64:
    return np.int64(raw[b]) | (np.int64(raw[b + 1]) << 8)


@njit
def _u32(raw: np.ndarray, b: int) -> np.int64:
    return (np.int64(raw[b]) | (np.int64(raw[b + 1]) << 8) | (np.int64(raw[b + 2]) << 16)
            | (np.int64(raw[b + 3]) << 24))


@njit
def _dvs_fit(n_bytes: int, start: int, count: int, cdr: bool) -> int:
    """How many of ``count`` events starting at ``start`` lie inside ``n_bytes``."""
    pos = start
    for i in range(count):
        if cdr:
            pos += (pos - 4) & 1
            pos += 4
            pos += (4 - (pos - 4) % 4) % 4
            pos += 9
        else:
            pos += 13
        if pos > n_bytes:
            return i
    return count


@njit
def decode_dvs_array(
    raw: np.ndarray, start: int, count: int, cdr: bool, out_t: np.ndarray, out_x: np.ndarray,
    out_y: np.ndarray, out_p: np.ndarray,
) -> int:
    """Decode ``count`` dvs/prophesee events starting at byte ``start`` of a serialized
    message. Returns the number decoded: less than ``count`` when the buffer ends early."""
    # Bounds are found first, in a loop of their own: numba 0.68 / LLVM miscompiles (segfault
    # at -O3) the single loop that both exits early on the buffer end and writes the outputs.
    m = _dvs_fit(raw.shape[0], start, count, cdr)
    pos = start
    for i in range(m):
        if cdr:
            pos += (pos - 4) & 1  # x: align 2 (relative to the CDR origin at byte 4)
            x = _u16(raw, pos)
            y = _u16(raw, pos + 2)
            pos += 4
            pos += (4 - (pos - 4) % 4) % 4  # ts.sec: align 4
            sec = _u32(raw, pos)
            if sec >= 1 << 31:
                sec -= 1 << 32  # builtin_interfaces/Time.sec is int32
            nsec = _u32(raw, pos + 4)
            pol = raw[pos + 8]
            pos += 9
        else:
            x = _u16(raw, pos)
            y = _u16(raw, pos + 2)
            sec = _u32(raw, pos + 4)
            nsec = _u32(raw, pos + 8)
            pol = raw[pos + 12]
            pos += 13
        out_t[i] = sec * 1_000_000 + nsec // 1000
        out_x[i] = x
        out_y[i] = y
        out_p[i] = 1 if pol else 0
    return m


IMU_BODY_BYTES = 296  # sensor_msgs/Imu after its header: 37 float64
_IMU_GYRO = 104  # angular_velocity after orientation (4) and its covariance (9)
_IMU_GYRO_COV = 128
_IMU_ACCEL = 200  # linear_acceleration after angular_velocity (3) and its covariance (9)
_IMU_ACCEL_COV = 224


@njit
def _f64(raw: np.ndarray, b: int) -> float:
    return raw[b : b + 8].copy().view(np.float64)[0]


@njit
def decode_imu(
    raw: np.ndarray, starts: np.ndarray, ends: np.ndarray, cdr: bool, out_t: np.ndarray,
    out_a: np.ndarray, out_g: np.ndarray, out_ok: np.ndarray,
) -> int:
    """Decode the serialized ``sensor_msgs/Imu`` messages ``raw[starts[i]:ends[i]]`` into
    ``out_t`` (header.stamp, µs: ``sec * 10**6 + nanosec // 1000``), ``out_a`` (n, 3)
    linear_acceleration and ``out_g`` (n, 3) angular_velocity (NaN when the message's
    covariance element 0 is -1: "no estimate", by the message's definition). A message too
    short for an Imu, or CDR that is not little-endian, gets ``out_ok[i] = False``. Returns
    the number of such messages."""
    n = starts.shape[0]
    bad = 0
    for i in range(n):
        b = starts[i]
        size = ends[i] - b
        out_ok[i] = False
        if size < 16:
            bad += 1
            continue
        if cdr and (raw[b] != 0 or raw[b + 1] != 1):
            bad += 1  # not CDR_LE
            continue
        sec = _u32(raw, b + 4)
        if cdr and sec >= 1 << 31:
            sec -= 1 << 32  # builtin_interfaces/Time.sec is int32 (ROS 1 time is uint32)
        nsec = _u32(raw, b + 8)
        pos = 16 + _u32(raw, b + 12)
        if cdr:
            pos += (8 - (pos - 4) % 8) % 8
        if pos + IMU_BODY_BYTES > size:
            bad += 1
            continue
        pos += b
        out_t[i] = sec * 1_000_000 + nsec // 1000
        no_gyro = _f64(raw, pos + _IMU_GYRO_COV) == -1.0
        no_accel = _f64(raw, pos + _IMU_ACCEL_COV) == -1.0
        for k in range(3):
            out_g[i, k] = np.nan if no_gyro else _f64(raw, pos + _IMU_GYRO + 8 * k)
            out_a[i, k] = np.nan if no_accel else _f64(raw, pos + _IMU_ACCEL + 8 * k)
        out_ok[i] = True
    return bad
