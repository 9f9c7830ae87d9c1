"""Shared fixtures: random event streams, the real-data folder, temporary log paths."""

from __future__ import annotations

import os
import signal
from pathlib import Path

import numpy as np
import pytest

from payload.events import EventArray, EventBatch, Sensor, make_events

REPO_ROOT = Path(__file__).resolve().parents[1]


def real_data_dir() -> Path:
    """``../shared/data/real`` beside the repo, or ``$PAYLOAD_REAL_DATA``."""
    env = os.environ.get("PAYLOAD_REAL_DATA")
    return Path(env) if env else REPO_ROOT.parent / "shared" / "data" / "real"


def random_events(
    n: int, width: int = 346, height: int = 260, t0_us: int = 0, span_us: int = 1_000_000,
    seed: int = 0,
) -> EventArray:
    """``n`` uniformly random events, sorted by time, in ``[t0_us, t0_us + span_us)``."""
    rng = np.random.default_rng(seed)
    t = np.sort(rng.integers(t0_us, t0_us + span_us, n))
    return make_events(t, rng.integers(0, width, n), rng.integers(0, height, n), rng.integers(0, 2, n))


def batches_of(ev: EventArray, sensor: Sensor, span_us: int) -> list[EventBatch]:
    """Cut ``ev`` into gap-free batches of ``span_us`` starting at its first timestamp."""
    if len(ev) == 0:
        return []
    t0 = int(ev["t"][0])
    t_last = int(ev["t"][-1])
    out = []
    for a in range(t0, t_last + 1, span_us):
        b = min(a + span_us, t_last + 1)
        sel = ev[(ev["t"] >= a) & (ev["t"] < b)]
        out.append(EventBatch(sel, sensor, a, b))
    return out


def cut_real_recording(dst: Path, fraction: float = 0.6) -> tuple[Path, EventArray]:
    """The real DAVIS346 recording cut at ``fraction`` of its bytes (inside an AEDAT4 packet),
    written to ``dst``, and every event its reader yields before the damage it then reports.
    Skips the test when the real recordings are absent."""
    from payload.errors import CorruptFileError
    from payload.events import concat_events
    from payload.sources.registry import open_file

    src = real_data_dir() / "davis346-lab-robot-flicker" / "davis.aedat4"
    if not src.exists():
        pytest.skip("real recordings not present")
    data = src.read_bytes()
    dst.write_bytes(data[: int(len(data) * fraction)])
    before: list[EventArray] = []
    with pytest.raises(CorruptFileError):
        for b in open_file(dst):
            before.append(b.events)
    return dst, concat_events(before)


@pytest.fixture
def real_data() -> Path:
    d = real_data_dir()
    if not d.is_dir():
        pytest.skip(f"real recordings not found at {d}")
    return d


_GUARDED_SIGNALS = [s for s in ("SIGTERM", "SIGINT", "SIGHUP") if hasattr(signal, s)]


@pytest.fixture(autouse=True)
def _signal_handlers_restored():  # type: ignore[no-untyped-def]
    """A test that leaves a signal handler of its own installed fails, and the handler is
    put back: a forked child inherits it. gcs-ground's ``main`` left lambdas that only set
    its finished Event on SIGTERM/SIGINT; the metric test's forked pool workers inherited
    them, ignored the pool's SIGTERM, and the suite hung at exit (CI, 2026-12-24)."""
    before = {name: signal.getsignal(getattr(signal, name)) for name in _GUARDED_SIGNALS}
    yield
    changed = []
    for name, handler in before.items():
        now = signal.getsignal(getattr(signal, name))
        if now is not handler and now != handler:
            changed.append(f"{name}: {now!r}")
            signal.signal(getattr(signal, name), handler)
    assert not changed, f"the test left signal handlers installed: {changed}"


def pytest_sessionfinish(session: pytest.Session, exitstatus: int) -> None:
    """Kill any multiprocessing child a test left behind: the interpreter's exit joins them,
    so one that ignores SIGTERM would hang the suite after its summary (and CI until its
    limit) instead of failing it."""
    import multiprocessing
    import sys

    for child in multiprocessing.active_children():
        sys.stderr.write(f"conftest: killing leftover child process {child.name} (pid {child.pid})\n")
        child.kill()
        child.join(5)
