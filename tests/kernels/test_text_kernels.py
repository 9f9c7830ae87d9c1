"""The compiled text parser/formatter agree with the plain-Python reference."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from payload.sources.formats import _text_kernels as K
from tests.kernels.ref_text import ref_format, ref_parse

ROLES = [K.ROLE_T, K.ROLE_X, K.ROLE_Y, K.ROLE_P]


def run_kernel(buf: bytes, roles: list[int], decs: list[int], prev_t: int):
    exact = [r in (K.ROLE_X, K.ROLE_Y, K.ROLE_P) for r in roles]
    arr = np.frombuffer(buf, dtype=np.uint8)
    n = arr.size + 1
    t, x, y, p = (np.zeros(n, np.int64), np.zeros(n, np.int16), np.zeros(n, np.int16),
                  np.zeros(n, np.uint8))
    k, lines, err, at, last = K.parse_text_block(
        arr, np.asarray(roles, np.int64), np.asarray(decs, np.int64),
        np.asarray(exact, np.uint8), prev_t, t, x, y, p)
    evs = [(int(t[i]), int(x[i]), int(y[i]), int(p[i])) for i in range(k)]
    ref = ref_parse(buf, roles, decs, exact, prev_t)
    return (evs, lines, err, at, last), ref


def num_token(draw, integer: bool) -> str:
    if integer or draw(st.booleans()):
        return str(draw(st.integers(-5, 400)))
    ip = draw(st.integers(0, 10**9))
    fp = draw(st.text("0123456789", min_size=1, max_size=6))
    s = f"{ip}.{fp}"
    if draw(st.integers(0, 5)) == 0:
        s += f"e{draw(st.integers(-3, 3))}"
    return s


@st.composite
def text_blocks(draw):
    lines = []
    t = 0
    for _ in range(draw(st.integers(0, 30))):
        kind = draw(st.integers(0, 20))
        if kind == 0:
            lines.append("# comment 1 2 3")
        elif kind == 1:
            lines.append(draw(st.sampled_from(["", "   ", "\r", "% x"])))
        elif kind == 2:  # damage of some sort
            lines.append(draw(st.sampled_from(
                ["1 2 3", "1 2 3 4 5", "1 2 x 4", "1,,2,3", "1 2.5 3 1", "1e 2 3 1",
                 "5 -1 3 1", "5 2 3 2", "1 2 3 4,", "0.1.2 1 1 1", "-9 1 1 1"])))
        else:
            t += draw(st.integers(0, 1000))
            tt = num_token(draw, integer=False) if kind == 3 else str(t)
            sep = draw(st.sampled_from([" ", "\t", ",", ", ", "  "]))
            row = sep.join([tt, str(draw(st.integers(0, 345))), str(draw(st.integers(0, 259))),
                            draw(st.sampled_from(["0", "1", "-1", "+1"]))])
            if draw(st.integers(0, 10)) == 0:
                row += " # trailing"
            lines.append(row)
    text = "\n".join(lines)
    if draw(st.booleans()):
        text += "\n"
    return text.encode()


@settings(max_examples=300, deadline=None)
@given(text_blocks(), st.sampled_from([0, 6, -3, 3]), st.sampled_from([-(2**62), 0, 500]))
def test_parse_agrees_with_reference(buf: bytes, dec: int, prev_t: int) -> None:
    got, ref = run_kernel(buf, ROLES, [dec, 0, 0, 0], prev_t)
    assert got == ref


@settings(max_examples=100, deadline=None)
@given(text_blocks())
def test_parse_reordered_columns_agrees(buf: bytes) -> None:
    roles = [K.ROLE_X, K.ROLE_Y, K.ROLE_T, K.ROLE_P]
    got, ref = run_kernel(buf, roles, [0, 0, 0, 0], -(2**62))
    assert got == ref


def test_parse_known_answers() -> None:
    buf = b"# hdr\n1702309120.7622365 1 2 1\n1702309120.762237 3 4 -1\n"
    (evs, lines, err, _, _), _ = run_kernel(buf, ROLES, [6, 0, 0, 0], -(2**62))
    # exact µs from a 16-digit seconds value (float64 would lose the last digit)
    assert evs == [(1702309120762237, 1, 2, 1), (1702309120762237, 3, 4, 0)]
    assert (lines, err) == (3, K.ERR_NONE)
    (evs, lines, err, at, _), _ = run_kernel(b"1 2 3 1\n2 2 3\n", ROLES, [0, 0, 0, 0], 0)
    assert (len(evs), lines, err, at) == (1, 1, K.ERR_FEW_COLUMNS, 8)


@settings(max_examples=100, deadline=None)
@given(st.lists(st.tuples(st.integers(-(2**62), 2**62), st.integers(0, 32767),
                          st.integers(0, 32767), st.integers(0, 1)), max_size=50))
def test_format_agrees_with_reference(events) -> None:
    n = len(events)
    cols = list(zip(*events, strict=True)) if events else [(), (), (), ()]
    t = np.asarray(cols[0], np.int64)
    x = np.asarray(cols[1], np.int16)
    y = np.asarray(cols[2], np.int16)
    p = np.asarray(cols[3], np.uint8)
    out = np.empty(K.MAX_LINE_BYTES * n + 1, np.uint8)
    nb = K.format_text_block(t, x, y, p, out)
    assert out[:nb].tobytes() == ref_format(events)
