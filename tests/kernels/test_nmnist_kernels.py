"""The compiled N-MNIST decoder agrees with a plain-Python reference."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from payload.sources.formats import _nmnist_kernels as K


def ref_decode(raw: bytes, t_off: int, prev_t: int):
    out = []
    n = len(raw) // 5
    for i in range(n):
        r = raw[5 * i : 5 * i + 5]
        if r[1] == 240:
            t_off += 8192
            continue
        t = ((r[2] & 0x7F) << 16 | r[3] << 8 | r[4]) + t_off
        if t < prev_t:
            return out, i, t_off, prev_t
        out.append((t, r[0], r[1], r[2] >> 7))
        prev_t = t
    return out, n, t_off, prev_t


@st.composite
def records(draw):
    recs = bytearray()
    t = draw(st.integers(0, 1000))
    for _ in range(draw(st.integers(0, 60))):
        k = draw(st.integers(0, 15))
        if k == 0:
            recs += bytes([0, 240, 0, 0, 0])  # overflow marker
            continue
        t = t + draw(st.integers(0, 3000)) if k != 1 else draw(st.integers(0, 2**23 - 1))
        t &= 2**23 - 1
        p = draw(st.integers(0, 1))
        recs += bytes([draw(st.integers(0, 33)), draw(st.integers(0, 33)),
                       (p << 7) | (t >> 16), (t >> 8) & 255, t & 255])
    return bytes(recs)


@settings(max_examples=300, deadline=None)
@given(records(), st.sampled_from([0, 8192]), st.sampled_from([-1, 500]))
def test_decode_agrees_with_reference(raw: bytes, t_off: int, prev_t: int) -> None:
    n = len(raw) // 5
    t, x, y, p = (np.zeros(n, np.int64), np.zeros(n, np.int16), np.zeros(n, np.int16),
                  np.zeros(n, np.uint8))
    k, used, off2, last = K.decode_nmnist(np.frombuffer(raw, np.uint8), t_off, prev_t, t, x, y, p)
    ref, r_used, r_off, r_last = ref_decode(raw, t_off, prev_t)
    assert [(int(t[i]), int(x[i]), int(y[i]), int(p[i])) for i in range(k)] == ref
    assert (used, off2, last) == (r_used, r_off, r_last)
