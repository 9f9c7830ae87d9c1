"""Compiled parser and formatter for text event files (one event per line).

The parser reads decimal numbers straight from bytes into scaled int64 values (a timestamp
in seconds with ``dec = 6`` becomes exact integer µs: no float rounding, so 1.7e9 s epoch
times keep their microseconds). It stops at the first malformed line and reports where.
"""

from __future__ import annotations

import numpy as np

from payload._numba import njit

# Error codes returned by parse_text_block (the wrapper turns them into messages).
ERR_NONE = 0
ERR_SYNTAX = 1  # a token is not a number
ERR_FEW_COLUMNS = 2
ERR_MANY_COLUMNS = 3
ERR_NOT_INTEGER = 4  # pixel or polarity with a fractional part
ERR_RANGE = 5  # x/y outside [0, 32767], polarity not in {-1, 0, 1}, scaled value overflows
ERR_BACKWARDS = 6  # timestamp smaller than the previous one

ROLE_IGNORE = -1
ROLE_T = 0
ROLE_X = 1
ROLE_Y = 2
ROLE_P = 3

_MAX_DIGITS = 18  # int64 holds 18 decimal digits safely


@njit
def _is_space(c: int) -> bool:
    return c == 32 or c == 9 or c == 13  # ' ', '\t', '\r'


@njit
def parse_text_block(
    buf: np.ndarray,
    col_role: np.ndarray,
    col_dec: np.ndarray,
    col_exact: np.ndarray,
    prev_t: int,
    out_t: np.ndarray,
    out_x: np.ndarray,
    out_y: np.ndarray,
    out_p: np.ndarray,
) -> tuple[int, int, int, int, int]:
    """Parse whole lines of ``buf`` (uint8) into the ``out_*`` arrays.

    Each line holds ``len(col_role)`` numbers separated by blanks and/or one comma; blank
    lines and lines starting with ``#`` or ``%`` are skipped, and ``#`` ends a data line.
    Column ``c`` is scaled by ``10**col_dec[c]`` and rounded half away from zero; with
    ``col_exact[c]`` a non-zero fractional part is an error.

    Returns ``(n_events, n_lines, err_code, err_byte, last_t)``: on error, ``n_lines`` is
    the 0-based index of the bad line in ``buf`` and ``err_byte`` its first byte.
    """
    n = buf.shape[0]
    n_cols = col_role.shape[0]
    vals = np.zeros(n_cols, dtype=np.int64)
    pos = 0
    n_ev = 0
    n_lines = 0
    last_t = prev_t
    while pos < n:
        line_start = pos
        while pos < n and _is_space(buf[pos]):
            pos += 1
        if pos >= n:
            break
        c = buf[pos]
        if c == 10 or c == 35 or c == 37:  # '\n', '#', '%': blank or comment line
            while pos < n and buf[pos] != 10:
                pos += 1
            pos += 1
            n_lines += 1
            continue
        col = 0
        err = ERR_NONE
        while True:
            # one token
            if col >= n_cols:
                err = ERR_MANY_COLUMNS
                break
            neg = False
            if pos < n and (buf[pos] == 45 or buf[pos] == 43):  # '-', '+'
                neg = buf[pos] == 45
                pos += 1
            mant = np.int64(0)
            ndig = 0
            frac = 0
            drop = 0  # integer digits dropped beyond _MAX_DIGITS (value x 10**drop)
            frac_nonzero_dropped = False
            seen_dot = False
            any_digit = False
            while pos < n:
                d = np.int64(buf[pos])  # signed: uint8 arithmetic would wrap (no-JIT mode)
                if d == 46:  # '.'
                    if seen_dot:
                        break
                    seen_dot = True
                elif 48 <= d <= 57:
                    any_digit = True
                    if ndig < _MAX_DIGITS:
                        mant = mant * 10 + (d - 48)
                        if mant > 0:
                            ndig += 1
                        if seen_dot:
                            frac += 1
                    elif seen_dot:
                        if d != 48:
                            frac_nonzero_dropped = True
                    else:
                        drop += 1
                else:
                    break
                pos += 1
            if not any_digit:
                err = ERR_SYNTAX
                break
            e = np.int64(0)
            if pos < n and (buf[pos] == 101 or buf[pos] == 69):  # 'e', 'E'
                pos += 1
                eneg = False
                if pos < n and (buf[pos] == 45 or buf[pos] == 43):
                    eneg = buf[pos] == 45
                    pos += 1
                edig = 0
                while pos < n and 48 <= buf[pos] <= 57:
                    if e < 1000:
                        e = e * 10 + (np.int64(buf[pos]) - 48)
                    pos += 1
                    edig += 1
                if edig == 0:
                    err = ERR_SYNTAX
                    break
                if eneg:
                    e = -e
            # the token must end here
            if pos < n and not (_is_space(buf[pos]) or buf[pos] == 44 or buf[pos] == 10
                                or buf[pos] == 35):
                err = ERR_SYNTAX
                break
            k = col_dec[col] - frac + e + drop
            if mant == 0:
                v = np.int64(0)
            elif k >= 0:
                if k > _MAX_DIGITS - ndig:
                    err = ERR_RANGE
                    break
                v = mant
                for _ in range(k):
                    v *= 10
            else:
                if -k > _MAX_DIGITS:
                    div = 0
                else:
                    div = 1
                    for _ in range(-k):
                        div *= 10
                if div == 0:
                    rem_nonzero = True
                    v = np.int64(0)
                else:
                    rem_nonzero = mant % div != 0
                    v = (mant + div // 2) // div
                if col_exact[col] and rem_nonzero:
                    err = ERR_NOT_INTEGER
                    break
            if col_exact[col] and frac_nonzero_dropped:
                err = ERR_NOT_INTEGER
                break
            vals[col] = -v if neg else v
            col += 1
            # separator: blanks, at most one comma, blanks
            while pos < n and _is_space(buf[pos]):
                pos += 1
            if pos < n and buf[pos] == 44:
                pos += 1
                while pos < n and _is_space(buf[pos]):
                    pos += 1
                if pos >= n or buf[pos] == 10 or buf[pos] == 35:
                    err = ERR_SYNTAX  # trailing comma: an empty column
                    break
            if pos >= n or buf[pos] == 10 or buf[pos] == 35:
                break
        if err == ERR_NONE and col < n_cols:
            err = ERR_FEW_COLUMNS
        if err == ERR_NONE:
            t = 0
            x = 0
            y = 0
            p = 0
            for j in range(n_cols):
                r = col_role[j]
                if r == ROLE_T:
                    t = vals[j]
                elif r == ROLE_X:
                    x = vals[j]
                elif r == ROLE_Y:
                    y = vals[j]
                elif r == ROLE_P:
                    p = vals[j]
            if x < 0 or x > 32767 or y < 0 or y > 32767 or p < -1 or p > 1:
                err = ERR_RANGE
            elif t < last_t:
                err = ERR_BACKWARDS
        if err != ERR_NONE:
            return n_ev, n_lines, err, line_start, last_t
        out_t[n_ev] = t
        out_x[n_ev] = x
        out_y[n_ev] = y
        out_p[n_ev] = 1 if p > 0 else 0
        last_t = t
        n_ev += 1
        n_lines += 1
        while pos < n and buf[pos] != 10:  # rest of line is a '#' comment
            pos += 1
        pos += 1
    return n_ev, n_lines, ERR_NONE, n, last_t


@njit
def _put_int(out: np.ndarray, pos: int, v: int, tmp: np.ndarray) -> int:
    if v < 0:
        out[pos] = 45
        pos += 1
        v = -v
    k = 0
    while True:
        tmp[k] = 48 + v % 10
        v //= 10
        k += 1
        if v == 0:
            break
    for i in range(k):
        out[pos + i] = tmp[k - 1 - i]
    return pos + k


@njit
def format_text_block(
    t: np.ndarray, x: np.ndarray, y: np.ndarray, p: np.ndarray, out: np.ndarray
) -> int:
    """Write ``"t x y p\\n"`` per event (t integer µs) into ``out`` (uint8, at least
    ``MAX_LINE_BYTES * len(t)`` long); return the number of bytes written."""
    tmp = np.empty(24, dtype=np.uint8)
    pos = 0
    for i in range(t.shape[0]):
        pos = _put_int(out, pos, t[i], tmp)
        out[pos] = 32
        pos = _put_int(out, pos + 1, x[i], tmp)
        out[pos] = 32
        pos = _put_int(out, pos + 1, y[i], tmp)
        out[pos] = 32
        out[pos + 1] = 49 if p[i] else 48
        out[pos + 2] = 10
        pos += 3
    return pos


MAX_LINE_BYTES = 20 + 1 + 6 + 1 + 6 + 1 + 1 + 1  # int64 t, two int16, p, newline
