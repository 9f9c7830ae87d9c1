"""Compiled decoders for jAER AEDAT 2.0 (8-byte big-endian records) and AEDAT 3.1 packets.

AEDAT 2.0 addresses (jAER bit layouts):

- DVS128 / eDVS128: x = (a >> 1) & 0x7F, y = (a >> 8) & 0x7F, bit 0 = 0 for ON, bit 15 marks
  a special (external) event.
- DAVIS (240/346/640): bit 31 = 0 for DVS: y = (a >> 22) & 0x1FF, x = (a >> 12) & 0x3FF,
  p = (a >> 11) & 1, bit 10 marks a special event; bit 31 = 1 is APS, or IMU when bits 10-11
  are both set.

jAER's origin is the bottom-left corner with x mirrored, so image coordinates are
``x = W-1-x_raw``, ``y = H-1-y_raw``. Time stamps are 32-bit µs; a drop by more than half the
range is a wrap (every 71.6 min) and adds 2**32.

AEDAT 3.1 (libcaer) is a sequence of packets, each a 28-byte little-endian header (type,
source, event size, ts offset, ts overflow, capacity, number, valid) and ``number`` events.
Polarity events (type 1, 8 bytes): ``data`` bit 0 valid, bit 1 polarity, bits 2-16 y, bits
17-31 x (image convention already); time = ``overflow << 31 | ts``.
"""

from __future__ import annotations

import numpy as np

from payload._numba import njit

LAYOUT_DVS128 = 0
LAYOUT_DAVIS = 1

# AEDAT 2.0 state slots.
J_BASE = 0        # µs added by 32-bit wraps
J_LAST = 1        # last raw time stamp (uint32 value)
J_HAVE = 2        # 1 once a record was seen
J_APS = 3         # APS words skipped
J_IMU = 4         # IMU words skipped
J_SPECIAL = 5     # special / external events skipped
J_OUT = 6         # DVS events outside the sensor (non-strict)
J_BAD_AT = 7      # strict: index of the bad record, else -1
J_NONMONO = 8     # time steps backwards (not wraps) seen
J_STATE_LEN = 10

# AEDAT 3.1 state slots.
P_POLARITY_PACKETS = 0
P_OTHER_PACKETS = 1    # packets of other types (frames, IMU, special...) skipped
P_OTHER_EVENTS = 2     # events in those packets
P_INVALID = 3          # polarity events with the valid bit clear
P_BAD_AT = 4           # byte offset of a malformed packet header, else -1
P_BAD_KIND = 5         # 1 bad header, 2 bad coordinates
P_STATE_LEN = 8

PACKET_HEADER_BYTES = 28
_MAX_PACKET_EVENTS = 1 << 28


def new_aedat2_state() -> np.ndarray:
    s = np.zeros(J_STATE_LEN, dtype=np.int64)
    s[J_BAD_AT] = -1
    return s


def new_aedat31_state() -> np.ndarray:
    s = np.zeros(P_STATE_LEN, dtype=np.int64)
    s[P_BAD_AT] = -1
    return s


@njit
def _be32(buf, i):  # pragma: no cover
    return (np.int64(buf[i]) << 24) | (np.int64(buf[i + 1]) << 16) | \
        (np.int64(buf[i + 2]) << 8) | np.int64(buf[i + 3])


@njit
def _le32(buf, i):  # pragma: no cover
    return np.int64(buf[i]) | (np.int64(buf[i + 1]) << 8) | \
        (np.int64(buf[i + 2]) << 16) | (np.int64(buf[i + 3]) << 24)


@njit
def decode_aedat2(buf, n_rec, layout, width, height, strict, state, out):  # pragma: no cover
    """Decode ``n_rec`` 8-byte records of ``buf`` (uint8) into ``out``; returns events
    written. ``out`` must hold ``n_rec`` records. Strict mode stops at the first DVS event
    outside the sensor (or a DVS128 address above 16 bits) with ``state[J_BAD_AT]`` = its
    record index."""
    base = state[J_BASE]
    last = state[J_LAST]
    have = state[J_HAVE]
    n = 0
    for i in range(n_rec):
        a = _be32(buf, 8 * i)
        ts = _be32(buf, 8 * i + 4)
        if have == 1 and ts < last:
            if last - ts > (1 << 31):
                base += 1 << 32
            else:
                state[J_NONMONO] += 1
        last = ts
        have = 1
        if layout == LAYOUT_DVS128:
            if a >> 16 and strict == 1:
                # DVS128 addresses use 16 bits; anything above is damage, not an event.
                state[J_BAD_AT] = i
                break
            if (a >> 15) & 1:
                state[J_SPECIAL] += 1
                continue
            x = width - 1 - ((a >> 1) & 0x7F)
            y = height - 1 - ((a >> 8) & 0x7F)
            p = 1 - (a & 1)
        else:
            if (a >> 31) & 1:
                if (a & 0xC00) == 0xC00:
                    state[J_IMU] += 1
                else:
                    state[J_APS] += 1
                continue
            if (a >> 10) & 1:
                state[J_SPECIAL] += 1
                continue
            x = width - 1 - ((a >> 12) & 0x3FF)
            y = height - 1 - ((a >> 22) & 0x1FF)
            p = (a >> 11) & 1
        if x < 0 or y < 0:
            if strict == 1:
                state[J_BAD_AT] = i
                break
            state[J_OUT] += 1
            continue
        out[n]["t"] = base + ts
        out[n]["x"] = x
        out[n]["y"] = y
        out[n]["p"] = p
        n += 1
    state[J_BASE] = base
    state[J_LAST] = last
    state[J_HAVE] = have
    return n


@njit
def decode_aedat31(buf, start, width, height, state, out, n_out):  # pragma: no cover
    """Decode whole packets of ``buf[start:]`` into ``out[n_out:]``.

    Returns ``(next_byte, n_out)``: stops before a packet that is not complete in ``buf``
    (the caller supplies more bytes, or reports truncation), before a polarity packet that
    does not fit in ``out``, or at a malformed header / out-of-sensor event (``state[P_BAD_AT]`` = its byte offset).
    """
    pos = start
    size = buf.shape[0]
    cap = out.shape[0]
    while pos + PACKET_HEADER_BYTES <= size:
        typ = np.int64(buf[pos]) | (np.int64(buf[pos + 1]) << 8)
        ev_size = _le32(buf, pos + 4)
        overflow = _le32(buf, pos + 12)
        capacity = _le32(buf, pos + 16)
        number = _le32(buf, pos + 20)
        valid = _le32(buf, pos + 24)
        if (ev_size < 1 or ev_size > 1 << 20 or number > capacity or valid > number
                or capacity > _MAX_PACKET_EVENTS or overflow >= 1 << 31
                or (typ == 1 and ev_size != 8)):
            state[P_BAD_AT] = pos
            state[P_BAD_KIND] = 1
            break
        # libcaer writes only the used part of a packet (``number`` events) to files.
        end = pos + PACKET_HEADER_BYTES + number * ev_size
        if end > size:
            break
        if typ != 1:
            state[P_OTHER_PACKETS] += 1
            state[P_OTHER_EVENTS] += number
            pos = end
            continue
        if cap - n_out < number:
            break
        tbase = overflow << 31
        bad_at = -1
        n = n_out
        for k in range(number):
            e = pos + PACKET_HEADER_BYTES + 8 * k
            data = _le32(buf, e)
            if (data & 1) == 0:
                state[P_INVALID] += 1
                continue
            x = (data >> 17) & 0x7FFF
            y = (data >> 2) & 0x7FFF
            if x >= width or y >= height:
                bad_at = e
                break
            out[n]["t"] = tbase + (_le32(buf, e + 4) & 0x7FFFFFFF)
            out[n]["x"] = x
            out[n]["y"] = y
            out[n]["p"] = (data >> 1) & 1
            n += 1
        n_out = n  # events before a bad one in the same packet are kept
        if bad_at >= 0:
            state[P_BAD_AT] = bad_at
            state[P_BAD_KIND] = 2
            break
        state[P_POLARITY_PACKETS] += 1
        pos = end
    return pos, n_out
