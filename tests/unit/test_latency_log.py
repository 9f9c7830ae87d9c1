"""Package latencies in bounded memory (payload/_latency.py)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from payload._latency import LatencyLog


def test_exact_while_under_the_cap() -> None:
    rng = np.random.default_rng(0)
    v = rng.lognormal(0.0, 1.0, 5000)
    log = LatencyLog(exact_cap=10_000)
    for x in v:
        log.add(float(x))
    p = np.percentile(v, [50, 90, 99])
    assert log.percentiles() == {"p50": round(p[0], 3), "p90": round(p[1], 3),
                                 "p99": round(p[2], 3), "max": round(v.max(), 3)}
    assert np.array_equal(log.values(), v) and log.recent() == list(v[-1000:])


@settings(max_examples=30, deadline=None)
@given(st.integers(1, 2**31), st.floats(0.05, 3.0))
def test_beyond_the_cap_the_histogram_is_within_a_bin(seed: int, sigma: float) -> None:
    rng = np.random.default_rng(seed)
    v = rng.lognormal(0.0, sigma, 20_000)
    log = LatencyLog(exact_cap=1000)
    for x in v:
        log.add(float(x))
    assert not log.exact
    got = log.percentiles()
    for q in (50, 90, 99):
        # the bin holding the true percentile, 2.3 % wide: its geometric centre is within
        # 1.2 % of every value in it (plus the rounding to µs)
        assert got[f"p{q}"] == pytest.approx(np.percentile(v, q), rel=0.025, abs=2e-3)
    assert got["max"] == round(v.max(), 3)
    with pytest.raises(ValueError, match="exact_cap"):
        log.values()


def test_reset_and_empty() -> None:
    log = LatencyLog(exact_cap=10)
    assert log.percentiles() == {}
    for x in range(100):
        log.add(float(x))
    log.reset()
    log.add(2.0)
    assert log.exact and log.values().tolist() == [2.0]
    assert log.percentiles()["max"] == 2.0
