"""Plain-Python reference of ``payload.sources.formats._text_kernels`` (regex + Decimal)."""

from __future__ import annotations

import re
from decimal import ROUND_HALF_UP, Decimal

ERR_NONE, ERR_SYNTAX, ERR_FEW, ERR_MANY, ERR_NOT_INT, ERR_RANGE, ERR_BACK = range(7)
_NUM = re.compile(rb"^[+-]?(?=\d|\.\d)\d*\.?\d*(?:[eE][+-]?\d+)?$")
_SPLIT = re.compile(rb"[ \t\r]*,[ \t\r]*|[ \t\r]+")


def ref_parse(buf: bytes, roles: list[int], decs: list[int], exact: list[bool], prev_t: int):
    """Returns (events as list of (t, x, y, p), n_lines, err, err_byte, last_t)."""
    events: list[tuple[int, int, int, int]] = []
    n_lines = 0
    last_t = prev_t
    pieces = buf.split(b"\n")
    off = 0
    for i, line in enumerate(pieces):
        start = off
        off += len(line) + 1
        s = line.strip(b" \t\r")
        is_last = i == len(pieces) - 1
        if not s:
            if not is_last:
                n_lines += 1
            continue
        if s[:1] in (b"#", b"%"):
            n_lines += 1
            continue
        data = s.split(b"#")[0].strip(b" \t\r")
        tokens = _SPLIT.split(data)
        err = ERR_NONE
        vals = []
        for j, tok in enumerate(tokens):
            if tok == b"":  # an empty column between or after commas
                err = ERR_SYNTAX
                break
            if j >= len(roles):
                err = ERR_MANY
                break
            if not _NUM.match(tok):
                err = ERR_SYNTAX
                break
            v = Decimal(tok.decode()).scaleb(decs[j])
            r = v.quantize(Decimal(1), rounding=ROUND_HALF_UP)
            if abs(v) >= 10**18:
                err = ERR_RANGE
                break
            if exact[j] and r != v:
                err = ERR_NOT_INT
                break
            vals.append(int(r))
        if err == ERR_NONE and len(vals) < len(roles):
            err = ERR_FEW
        if err == ERR_NONE:
            d = {roles[j]: vals[j] for j in range(len(roles)) if roles[j] >= 0}
            t, x, y, p = d[0], d[1], d[2], d[3]
            if not (0 <= x <= 32767 and 0 <= y <= 32767 and -1 <= p <= 1):
                err = ERR_RANGE
            elif t < last_t:
                err = ERR_BACK
        if err != ERR_NONE:
            return events, n_lines, err, start, last_t
        events.append((t, x, y, 1 if p > 0 else 0))
        last_t = t
        n_lines += 1
    return events, n_lines, ERR_NONE, len(buf), last_t


def ref_format(events: list[tuple[int, int, int, int]]) -> bytes:
    return b"".join(f"{t} {x} {y} {1 if p else 0}\n".encode() for t, x, y, p in events)
