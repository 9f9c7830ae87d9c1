"""Compiled word decoders for Prophesee EVT 2.0 (32-bit words) and EVT 3.0 (16-bit words).

Both kernels are resumable: every piece of decoder state lives in the ``state`` int64 array
the caller owns, so a stream may be cut anywhere between words and fed in pieces. They write
``EVENT_DTYPE`` records into ``out`` from ``n_out`` on and stop early (returning the index of
the first word not consumed) when fewer than ``_MAX_EVENTS_PER_WORD`` slots remain, so that a
buffer of ``len(words) + 16`` records always suffices for one call without a vector word.

Decoding follows the Prophesee format specification (as OpenEB implements it): time stamps
are ``time_base + (time_high << k) + time_low``; the time-high counter rolls over and each
rollover adds one full period to ``time_base``. Time-low values are never "unwrapped" on
their own, because a TIME_HIGH word is emitted every time the high bits change (counting
time-low wrap-arounds on top of that is the expelliarmus bug that stretches time 2-6x).
Words before the first TIME_HIGH carry no usable time and are skipped (counted). Event time
never decreases: a time word that steps back (sensors send an early time-low now and then)
holds the clock instead, which is what faery does and keeps the stream sorted.

Damage handling: a word of an undefined type, or an event outside ``width x height``, is
either counted and skipped (``strict == 0``) or stops decoding with ``state[S_BAD_AT]`` set
to the word's index (``strict == 1``), so that the caller can name the byte offset.
"""

from __future__ import annotations

import numpy as np

from payload._numba import njit

# Indices into the int64 state array (shared by both kernels; unused slots stay zero).
S_TIME_HIGH = 0      # last TIME_HIGH payload (raw counter, not shifted)
S_TIME_LOW = 1       # EVT3: last TIME_LOW payload
S_TIME_BASE = 2      # µs added by time-high rollovers so far
S_Y = 3              # EVT3: current row (ADDR_Y)
S_BASE_X = 4         # EVT3: vector base column (VECT_BASE_X, advanced by VECT_12/VECT_8)
S_POL = 5            # EVT3: vector polarity
S_HAVE_TIME = 6      # 1 once a TIME_HIGH has been seen
S_TRIGGERS = 7       # EXT_TRIGGER words seen (skipped: not pixel events)
S_OTHERS = 8         # OTHERS + CONTINUED words seen (skipped)
S_UNKNOWN = 9        # words of an undefined type (skipped when not strict)
S_OUT_OF_RANGE = 10  # events outside the sensor (skipped when not strict)
S_NO_TIME = 11       # words skipped before the first TIME_HIGH
S_BAD_AT = 12        # strict mode: index of the offending word, else -1
S_BAD_KIND = 13      # 1 = undefined word type, 2 = event outside the sensor
S_HAVE_Y = 14        # EVT3: 1 once an ADDR_Y has been seen
S_T = 15             # current event time (µs), never decreasing
STATE_LEN = 16

BAD_UNKNOWN_TYPE = 1
BAD_OUT_OF_RANGE = 2

_MAX_EVENTS_PER_WORD = 12  # a VECT_12 word

# EVT3 rollover: the 24-bit time (12 high + 12 low bits) wraps every 2**24 µs. A TIME_HIGH
# that goes *down* by nearly the whole range is a rollover; a small step back is jitter or
# damage and must not add 16.7 s (OpenEB uses the same 10-step margin).
EVT3_PERIOD_US = 1 << 24
EVT3_TH_MAX = (1 << 12) - 1
EVT3_LOOP_MARGIN = 10
# EVT2: 28 high bits (x 64 µs) + 6 low bits: period 2**34 µs (4.8 h).
EVT2_PERIOD_US = 1 << 34
EVT2_TH_MAX = (1 << 28) - 1
EVT2_LOOP_MARGIN = 10


def new_state() -> np.ndarray:
    """A fresh decoder state (shared layout for both kernels)."""
    s = np.zeros(STATE_LEN, dtype=np.int64)
    s[S_BAD_AT] = -1
    return s


@njit
def decode_evt3(words, start, state, out, n_out, width, height, strict):  # pragma: no cover
    """Decode EVT3 ``words[start:]`` (uint16) into ``out[n_out:]``.

    Returns ``(next_word, n_out)``. Stops early when ``out`` is nearly full, or in strict
    mode at a bad word (``state[S_BAD_AT]`` then holds its index).
    """
    cap = out.shape[0]
    th = state[S_TIME_HIGH]
    tl = state[S_TIME_LOW]
    base = state[S_TIME_BASE]
    y = state[S_Y]
    bx = state[S_BASE_X]
    pol = state[S_POL]
    have_t = state[S_HAVE_TIME]
    have_y = state[S_HAVE_Y]
    t = state[S_T]
    i = start
    n_words = words.shape[0]
    while i < n_words:
        if cap - n_out < _MAX_EVENTS_PER_WORD:
            break
        w = np.int64(words[i])
        typ = w >> 12
        if typ == 0x8:  # TIME_HIGH
            new_th = w & 0xFFF
            if have_t == 1 and new_th < th and th - new_th >= EVT3_TH_MAX - EVT3_LOOP_MARGIN:
                base += EVT3_PERIOD_US
            if new_th != th:
                tl = 0  # the stale time-low belongs to the previous period
            th = new_th
            have_t = 1
            t = max(t, base + (th << 12) + tl)
            i += 1
            continue
        if have_t == 0:
            state[S_NO_TIME] += 1
            i += 1
            continue
        if typ == 0x6:  # TIME_LOW
            tl = w & 0xFFF
            # Sensors occasionally send a time-low a few µs ahead and then step back; time
            # is kept monotonic (as faery does) instead of letting events go backwards.
            t = max(t, base + (th << 12) + tl)
        elif typ == 0x0:  # ADDR_Y
            y = w & 0x7FF
            have_y = 1
        elif typ == 0x2:  # ADDR_X: one event
            x = w & 0x7FF
            if x >= width or y >= height:
                if strict == 1:
                    state[S_BAD_AT] = i
                    state[S_BAD_KIND] = BAD_OUT_OF_RANGE
                    break
                state[S_OUT_OF_RANGE] += 1
            elif have_y == 0:
                state[S_NO_TIME] += 1
            else:
                out[n_out]["t"] = t
                out[n_out]["x"] = x
                out[n_out]["y"] = y
                out[n_out]["p"] = (w >> 11) & 1
                n_out += 1
        elif typ == 0x3:  # VECT_BASE_X
            bx = w & 0x7FF
            pol = (w >> 11) & 1
        elif typ == 0x4 or typ == 0x5:  # VECT_12 / VECT_8
            nbits = 12 if typ == 0x4 else 8
            mask = w & ((1 << nbits) - 1)
            if have_y == 0:
                state[S_NO_TIME] += 1
            else:
                if strict == 1:
                    # A vector may reach past the right edge; only a *set* bit there is bad.
                    bad = False
                    for b in range(nbits):
                        if (mask >> b) & 1 and (bx + b >= width or y >= height):
                            bad = True
                    if bad:
                        state[S_BAD_AT] = i
                        state[S_BAD_KIND] = BAD_OUT_OF_RANGE
                        break
                for b in range(nbits):
                    if (mask >> b) & 1:
                        xx = bx + b
                        if xx >= width or y >= height:
                            state[S_OUT_OF_RANGE] += 1
                        else:
                            out[n_out]["t"] = t
                            out[n_out]["x"] = xx
                            out[n_out]["y"] = y
                            out[n_out]["p"] = pol
                            n_out += 1
            bx += nbits
        elif typ == 0xA:  # EXT_TRIGGER
            state[S_TRIGGERS] += 1
        elif typ == 0xE or typ == 0x7 or typ == 0xF:  # OTHERS, CONTINUED_4, CONTINUED_12
            state[S_OTHERS] += 1
        else:
            if strict == 1:
                state[S_BAD_AT] = i
                state[S_BAD_KIND] = BAD_UNKNOWN_TYPE
                break
            state[S_UNKNOWN] += 1
        i += 1
    state[S_TIME_HIGH] = th
    state[S_TIME_LOW] = tl
    state[S_TIME_BASE] = base
    state[S_Y] = y
    state[S_BASE_X] = bx
    state[S_POL] = pol
    state[S_HAVE_TIME] = have_t
    state[S_HAVE_Y] = have_y
    state[S_T] = t
    return i, n_out


@njit
def decode_evt2(words, start, state, out, n_out, width, height, strict):  # pragma: no cover
    """Decode EVT2 ``words[start:]`` (uint32) into ``out[n_out:]``; see :func:`decode_evt3`."""
    cap = out.shape[0]
    th = state[S_TIME_HIGH]
    base = state[S_TIME_BASE]
    have_t = state[S_HAVE_TIME]
    t = state[S_T]
    i = start
    n_words = words.shape[0]
    while i < n_words:
        if cap - n_out < 1:
            break
        w = np.int64(words[i])
        typ = w >> 28
        if typ == 0x8:  # EVT_TIME_HIGH
            new_th = w & 0x0FFFFFFF
            if have_t == 1 and new_th < th and th - new_th >= EVT2_TH_MAX - EVT2_LOOP_MARGIN:
                base += EVT2_PERIOD_US
            th = new_th
            have_t = 1
        elif typ == 0x0 or typ == 0x1:  # CD_OFF / CD_ON
            if have_t == 0:
                state[S_NO_TIME] += 1
            else:
                x = (w >> 11) & 0x7FF
                y = w & 0x7FF
                if x >= width or y >= height:
                    if strict == 1:
                        state[S_BAD_AT] = i
                        state[S_BAD_KIND] = BAD_OUT_OF_RANGE
                        break
                    state[S_OUT_OF_RANGE] += 1
                else:
                    t = max(t, base + (th << 6) + ((w >> 22) & 0x3F))  # monotonic, as EVT3
                    out[n_out]["t"] = t
                    out[n_out]["x"] = x
                    out[n_out]["y"] = y
                    out[n_out]["p"] = typ
                    n_out += 1
        elif typ == 0xA:  # EXT_TRIGGER
            state[S_TRIGGERS] += 1
        elif typ == 0xE or typ == 0xF:  # OTHERS / CONTINUED
            state[S_OTHERS] += 1
        else:
            if strict == 1:
                state[S_BAD_AT] = i
                state[S_BAD_KIND] = BAD_UNKNOWN_TYPE
                break
            state[S_UNKNOWN] += 1
        i += 1
    state[S_TIME_HIGH] = th
    state[S_TIME_BASE] = base
    state[S_HAVE_TIME] = have_t
    state[S_T] = t
    return i, n_out
