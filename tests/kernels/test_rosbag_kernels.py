"""The compiled ROS payload decoders agree with plain-Python references (and with the
``rosbags`` serializer for dvs arrays)."""

from __future__ import annotations

import struct

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from payload.sources.formats import _rosbag_kernels as K
from payload.sources.formats.rosbag import DVS_ARRAY, _align4, _header_end, typestore


def outs(n: int):
    return (np.zeros(n, np.int64), np.zeros(n, np.int16), np.zeros(n, np.int16),
            np.zeros(n, np.uint8))


def ref_libcaer(raw: bytes, time_base_ns: int):
    out, invalid = [], 0
    high, last = time_base_ns, 0
    for i in range(len(raw) // 8):
        data, ts = struct.unpack_from("<Ii", raw, 8 * i)
        if ts < last:
            high += (1 << 31) * 1000
        last = ts
        if not data & 1:
            invalid += 1
            continue
        out.append(((high + ts * 1000) // 1000, (data >> 17) & 0x7FFF, (data >> 2) & 0x7FFF,
                    (data >> 1) & 1))
    return out, invalid


def ref_mono(raw: bytes, time_base_ns: int):
    out = []
    for i in range(len(raw) // 8):
        (w,) = struct.unpack_from("<Q", raw, 8 * i)
        out.append(((time_base_ns + (w & 0xFFFFFFFF)) // 1000, (w >> 32) & 0xFFFF,
                    (w >> 48) & 0x7FFF, w >> 63))
    return out


@st.composite
def libcaer_packets(draw):
    n = draw(st.integers(0, 40))
    ts = draw(st.integers(0, 2**31 - 1))
    raw = b""
    for _ in range(n):
        ts = (ts + draw(st.integers(0, 5000))) % (2**31)  # may roll over
        data = (draw(st.integers(0, 639)) << 17) | (draw(st.integers(0, 479)) << 2) \
            | (draw(st.integers(0, 1)) << 1) | int(draw(st.integers(0, 9)) > 0)
        raw += struct.pack("<Ii", data, ts)
    return raw


def as_list(arrs, k: int):
    t, x, y, p = arrs
    return [(int(t[i]), int(x[i]), int(y[i]), int(p[i])) for i in range(k)]


@settings(max_examples=200, deadline=None)
@given(libcaer_packets(), st.integers(0, 2**60))
def test_libcaer_agrees(raw: bytes, tb: int) -> None:
    o = outs(len(raw) // 8)
    k, invalid = K.decode_libcaer(np.frombuffer(raw, np.uint8), tb, *o)
    assert (as_list(o, k), invalid) == ref_libcaer(raw, tb)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.integers(0, 2**64 - 1), max_size=40), st.integers(0, 2**60))
def test_mono_agrees(words: list[int], tb: int) -> None:
    # keep x, y inside int16 like a real sensor
    words = [w & ~(0x8000 << 32) for w in words]
    raw = struct.pack(f"<{len(words)}Q", *words)
    o = outs(len(words))
    k = K.decode_mono(np.frombuffer(raw, np.uint8), tb, *o)
    assert as_list(o, k) == ref_mono(raw, tb)


def test_libcaer_known_answer() -> None:
    # the first event of the real DVXplorer bag (README: first t = 1702309120762236 us)
    raw = struct.pack("<Ii", 30541175, 2146490012)
    o = outs(1)
    K.decode_libcaer(np.frombuffer(raw, np.uint8), 1702306974272224018, *o)
    assert as_list(o, 1) == [(1702309120762236, 233, 349, 1)]


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 345), st.integers(0, 259), st.integers(0, 2**31 - 1),
                          st.integers(0, 999_999_999), st.booleans()), max_size=30),
       st.text("abc", max_size=7), st.booleans())
def test_dvs_array_agrees_with_rosbags_serializer(events, frame_id: str, ros1: bool) -> None:
    store = typestore()
    Ev = store.types["dvs_msgs/msg/Event"]
    Arr = store.types[DVS_ARRAY]
    Time = store.types["builtin_interfaces/msg/Time"]
    Header = store.types["std_msgs/msg/Header"]
    msg = Arr(Header(Time(1, 2), frame_id), 260, 346,
              [Ev(x, y, Time(s, ns), pol) for x, y, s, ns, pol in events])
    raw = store.serialize_cdr(msg, DVS_ARRAY)
    if ros1:
        raw = store.cdr_to_ros1(raw, DVS_ARRAY)
    buf = np.frombuffer(bytes(raw), np.uint8)
    pos = _header_end(buf) if ros1 else _align4(_header_end(buf))
    h, w, n = struct.unpack_from("<III", bytes(raw), pos)
    assert (h, w, n) == (260, 346, len(events))
    o = outs(n)
    k = K.decode_dvs_array(buf, pos + 12, n, not ros1, *o)
    assert k == n
    assert as_list(o, k) == [(s * 1_000_000 + ns // 1000, x, y, int(pol))
                             for x, y, s, ns, pol in events]
    # a cut message decodes fewer events than announced
    if n:
        assert K.decode_dvs_array(buf[:-1], pos + 12, n, not ros1, *o) == n - 1
