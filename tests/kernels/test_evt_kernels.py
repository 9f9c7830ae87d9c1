"""The compiled EVT2/EVT3 kernels agree with their plain-Python twins on random words."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from payload.events import EVENT_DTYPE, concat_events
from payload.sources.formats import _evt_kernels as k
from payload.sources.formats.evt import Evt2Decoder, Evt3Decoder, EvtDecodeError
from tests.kernels.ref_evt import RefResult, ref_evt2, ref_evt3

EVT3_TYPES = [0x8, 0x8, 0x6, 0x6, 0x0, 0x2, 0x2, 0x3, 0x4, 0x5, 0xA, 0xE, 0x7, 0xF, 0x1, 0x9]
EVT2_TYPES = [0x8, 0x0, 0x1, 0x0, 0x1, 0xA, 0xE, 0xF, 0x2, 0xB]

evt3_words = st.lists(
    st.tuples(st.sampled_from(EVT3_TYPES), st.integers(0, 0xFFF)).map(lambda tw: (tw[0] << 12) | tw[1]),
    max_size=300,
)
evt2_words = st.lists(
    st.tuples(st.sampled_from(EVT2_TYPES), st.integers(0, (1 << 28) - 1)).map(
        lambda tw: (tw[0] << 28) | tw[1]
    ),
    max_size=300,
)
sizes = st.sampled_from([(2048, 2048), (1280, 720), (64, 48)])


def _as_tuples(ev: np.ndarray) -> list[tuple[int, int, int, int]]:
    return [(int(e["t"]), int(e["x"]), int(e["y"]), int(e["p"])) for e in ev]


def _run_kernel(kernel, words: np.ndarray, w: int, h: int, strict: bool, cap: int):
    """Drive the kernel with a tiny output buffer so the stop-and-resume path runs."""
    state = k.new_state()
    parts = []
    i = 0
    while True:
        out = np.empty(cap, dtype=EVENT_DTYPE)
        i, n = kernel(words, i, state, out, 0, w, h, int(strict))
        parts.append(out[:n])
        if state[k.S_BAD_AT] >= 0 or i >= len(words):
            break
    return concat_events(parts), state


def _check(ref: RefResult, ev: np.ndarray, state: np.ndarray, strict: bool) -> None:
    assert _as_tuples(ev) == ref.events
    assert int(state[k.S_BAD_AT]) == ref.bad_at
    if ref.bad_at < 0:
        assert int(state[k.S_TRIGGERS]) == ref.triggers
        assert int(state[k.S_OTHERS]) == ref.others
        assert int(state[k.S_UNKNOWN]) == ref.unknown
        assert int(state[k.S_OUT_OF_RANGE]) == ref.out_of_range
        assert int(state[k.S_NO_TIME]) == ref.no_time


@settings(max_examples=300, deadline=None)
@given(evt3_words, sizes, st.booleans(), st.sampled_from([13, 40, 5000]))
def test_evt3_kernel_matches_reference(words, size, strict, cap) -> None:
    arr = np.array(words, dtype=np.uint16)
    ev, state = _run_kernel(k.decode_evt3, arr, *size, strict, cap)
    _check(ref_evt3(words, *size, strict), ev, state, strict)


@settings(max_examples=300, deadline=None)
@given(evt2_words, sizes, st.booleans(), st.sampled_from([1, 7, 5000]))
def test_evt2_kernel_matches_reference(words, size, strict, cap) -> None:
    arr = np.array(words, dtype=np.uint32)
    ev, state = _run_kernel(k.decode_evt2, arr, *size, strict, cap)
    _check(ref_evt2(words, *size, strict), ev, state, strict)


@settings(max_examples=100, deadline=None)
@given(evt3_words, st.lists(st.integers(0, 700), max_size=8))
def test_evt3_decoder_split_anywhere(words, cuts) -> None:
    data = np.array(words, dtype="<u2").tobytes()
    whole = Evt3Decoder().decode(data)
    dec = Evt3Decoder()
    bounds = [*sorted({min(c, len(data)) for c in cuts}), len(data)]
    parts, prev = [], 0
    for c in bounds:
        parts.append(dec.decode(data[prev:c]))
        prev = c
    assert _as_tuples(concat_events(parts)) == _as_tuples(whole)
    assert dec.pending_bytes == 0


@settings(max_examples=100, deadline=None)
@given(evt2_words, st.lists(st.integers(0, 1300), max_size=8))
def test_evt2_decoder_split_anywhere(words, cuts) -> None:
    data = np.array(words, dtype="<u4").tobytes()
    whole = Evt2Decoder().decode(data)
    dec = Evt2Decoder()
    bounds = [*sorted({min(c, len(data)) for c in cuts}), len(data)]
    parts, prev = [], 0
    for c in bounds:
        parts.append(dec.decode(np.frombuffer(data[prev:c], dtype=np.uint8)))
        prev = c
    assert _as_tuples(concat_events(parts)) == _as_tuples(whole)


def test_evt3_known_answer_with_rollover_and_vectors() -> None:
    words = [
        0x2005,              # ADDR_X before any time: skipped
        0x8FFF, 0x6FF0,      # t = 0xFFFFF0
        0x0007,              # y = 7
        0x2803,              # ON event at x=3
        0x3810, 0x4005,      # base x 16, ON; bits 0 and 2 -> x 16, 18; base -> 28
        0x5001,              # bit 0 -> x 28
        0xA001,              # trigger: skipped, counted
        0x8000, 0x6002,      # rollover: t = 2**24 + 2
        0x2004,              # OFF event at x=4
        0x6001,              # time-low steps back: clock holds at 2**24 + 2
        0x2006,
    ]
    dec = Evt3Decoder()
    ev = dec.decode(np.array(words, dtype="<u2").tobytes())
    t1 = 0xFFFFF0
    t2 = (1 << 24) + 2
    assert _as_tuples(ev) == [(t1, 3, 7, 1), (t1, 16, 7, 1), (t1, 18, 7, 1), (t1, 28, 7, 1),
                              (t2, 4, 7, 0), (t2, 6, 7, 0)]
    assert dec.counters["ext_trigger_words"] == 1
    assert dec.counters["words_before_time"] == 1


def test_strict_decoder_reports_offset_and_keeps_earlier_events() -> None:
    words = [0x8001, 0x0002, 0x2001, 0x2002, 0x27FF, 0x2003]  # x=2047 outside 640
    dec = Evt3Decoder(640, 480, strict=True)
    with pytest.raises(EvtDecodeError) as ei:
        dec.decode(np.array(words, dtype="<u2").tobytes())
    assert ei.value.offset == 8
    assert [int(x) for x in ei.value.events["x"]] == [1, 2]
    assert "outside the 640x480" in ei.value.reason
