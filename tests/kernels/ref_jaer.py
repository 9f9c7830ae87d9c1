"""Plain-Python twins of ``payload.sources.formats._jaer_kernels``."""

from __future__ import annotations

import struct


def ref_aedat2(buf: bytes, layout: int, width: int, height: int, strict: bool):
    """Returns (events, counts dict, bad record index or -1)."""
    events = []
    counts = {"aps": 0, "imu": 0, "special": 0, "out": 0, "nonmono": 0}
    base, last, have = 0, 0, False
    for i in range(len(buf) // 8):
        a, ts = struct.unpack_from(">II", buf, 8 * i)
        if have and ts < last:
            if last - ts > 1 << 31:
                base += 1 << 32
            else:
                counts["nonmono"] += 1
        last, have = ts, True
        if layout == 0:
            if a >> 16 and strict:
                return events, counts, i
            if (a >> 15) & 1:
                counts["special"] += 1
                continue
            x, y, p = width - 1 - ((a >> 1) & 0x7F), height - 1 - ((a >> 8) & 0x7F), 1 - (a & 1)
        else:
            if a >> 31:
                counts["imu" if (a & 0xC00) == 0xC00 else "aps"] += 1
                continue
            if (a >> 10) & 1:
                counts["special"] += 1
                continue
            x = width - 1 - ((a >> 12) & 0x3FF)
            y = height - 1 - ((a >> 22) & 0x1FF)
            p = (a >> 11) & 1
        if x < 0 or y < 0:
            if strict:
                return events, counts, i
            counts["out"] += 1
            continue
        events.append((base + ts, x, y, p))
    return events, counts, -1


def ref_aedat31(buf: bytes, width: int, height: int):
    """Returns (events, polarity packets, other packets, invalid events, bad offset or -1,
    next offset)."""
    events = []
    pol = other = invalid = 0
    pos = 0
    while pos + 28 <= len(buf):
        typ = struct.unpack_from("<H", buf, pos)[0]
        size, _off, ovf, cap, num, valid = struct.unpack_from("<IIIIII", buf, pos + 4)
        if (size < 1 or size > 1 << 20 or num > cap or valid > num or cap > 1 << 28
                or ovf >= 1 << 31 or (typ == 1 and size != 8)):
            return events, pol, other, invalid, pos, pos
        end = pos + 28 + num * size
        if end > len(buf):
            break
        if typ != 1:
            other += 1
            pos = end
            continue
        for k in range(num):
            e = pos + 28 + 8 * k
            data, ts = struct.unpack_from("<Ii", buf, e)
            if not data & 1:
                invalid += 1
                continue
            x, y = (data >> 17) & 0x7FFF, (data >> 2) & 0x7FFF
            if x >= width or y >= height:
                return events, pol, other, invalid, e, pos
            events.append(((ovf << 31) + (ts & 0x7FFFFFFF), x, y, (data >> 1) & 1))
        pol += 1
        pos = end
    return events, pol, other, invalid, -1, pos
