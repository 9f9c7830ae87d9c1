"""The compiled jAER AEDAT 2.0 / 3.1 kernels agree with their plain-Python twins."""

from __future__ import annotations

import struct

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from payload.events import EVENT_DTYPE
from payload.sources.formats import _jaer_kernels as k
from tests.kernels.ref_jaer import ref_aedat2, ref_aedat31


def _tuples(out: np.ndarray, n: int) -> list[tuple[int, int, int, int]]:
    return [(int(e["t"]), int(e["x"]), int(e["y"]), int(e["p"])) for e in out[:n]]


addresses = st.one_of(
    st.integers(0, 0xFFFF),                       # DVS128-sized
    st.integers(0, 0x7FFFFFFF),                   # DAVIS DVS range
    st.integers(0, 0xFFFFFFFF),                   # anything (APS / IMU / damage)
    st.sampled_from([0x80000C00, 0x80000000, 0x400, 0x8000]),
)
stamps = st.one_of(st.integers(0, 0xFFFFFFFF), st.sampled_from([0, 5, 0xFFFFFFF0, 0x80000000]))


@settings(max_examples=300, deadline=None)
@given(st.lists(st.tuples(addresses, stamps), max_size=200),
       st.sampled_from([(0, 128, 128), (1, 240, 180), (1, 346, 260)]), st.booleans())
def test_aedat2_kernel_matches_reference(records, chip, strict) -> None:
    layout, w, h = chip
    buf = b"".join(struct.pack(">II", a, t) for a, t in records)
    state = k.new_aedat2_state()
    out = np.empty(len(records), dtype=EVENT_DTYPE)
    n = k.decode_aedat2(np.frombuffer(buf, np.uint8), len(records), layout, w, h, int(strict),
                        state, out)
    events, counts, bad = ref_aedat2(buf, layout, w, h, strict)
    assert _tuples(out, n) == events
    assert int(state[k.J_BAD_AT]) == bad
    assert int(state[k.J_IMU]) == counts["imu"]
    assert int(state[k.J_APS]) == counts["aps"]
    assert int(state[k.J_SPECIAL]) == counts["special"]
    if bad < 0:
        assert int(state[k.J_OUT]) == counts["out"]
        assert int(state[k.J_NONMONO]) == counts["nonmono"]


@st.composite
def packets(draw):
    """A byte stream of mostly well-formed AEDAT 3.1 packets, sometimes damaged or cut."""
    out = b""
    for _ in range(draw(st.integers(0, 5))):
        typ = draw(st.sampled_from([1, 1, 1, 2, 3]))
        n = draw(st.integers(0, 30))
        if typ == 1:
            body = b"".join(struct.pack("<Ii", draw(st.integers(0, 0xFFFFFFFF)) & ~(
                draw(st.sampled_from([0, 0xFFFE0000])) if draw(st.booleans()) else 0),
                draw(st.integers(0, 0x7FFFFFFF))) for _ in range(n))
            size = 8
        else:
            size = draw(st.sampled_from([16, 36]))
            body = bytes(size * n)
        ovf = draw(st.sampled_from([0, 1, 7]))
        out += struct.pack("<HHiiiiii", typ, 1, size, 4, ovf, n, n, n) + body
    if draw(st.booleans()):
        out = out[: draw(st.integers(0, len(out)))]
    if draw(st.booleans()) and out:
        i = draw(st.integers(0, len(out) - 1))
        out = out[:i] + bytes([draw(st.integers(0, 255))]) + out[i + 1:]
    return out


@settings(max_examples=300, deadline=None)
@given(packets(), st.sampled_from([(346, 260), (32768, 32768), (128, 128)]))
def test_aedat31_kernel_matches_reference(buf, size) -> None:
    w, h = size
    state = k.new_aedat31_state()
    out = np.empty(len(buf) // 8 + 1, dtype=EVENT_DTYPE)
    pos, n = k.decode_aedat31(np.frombuffer(buf, np.uint8), 0, w, h, state, out, 0)
    events, pol, other, invalid, bad, ref_pos = ref_aedat31(buf, w, h)
    assert _tuples(out, n) == events
    assert int(state[k.P_BAD_AT]) == bad
    assert int(state[k.P_POLARITY_PACKETS]) == pol
    assert int(state[k.P_OTHER_PACKETS]) == other
    assert int(state[k.P_INVALID]) == invalid
    assert pos == ref_pos
