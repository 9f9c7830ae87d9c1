"""`payload convert --partial`: a damaged input (a timestamp reset, a cut file) converts up to
the damage instead of failing whole; without the flag nothing is written."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from payload.cli import main
from payload.events import EVENT_DTYPE, concat_events
from payload.sources.registry import open_file
from tests.conftest import cut_real_recording


def _reset_npz(path: Path) -> np.ndarray:
    """1 s of events, then the camera's clock reset: 0.5 s more from t = 0. Returns the first
    recording's events (the ones before the reset)."""
    rng = np.random.default_rng(7)
    parts = []
    for n, span_us in ((60_000, 1_000_000), (30_000, 500_000)):
        ev = np.zeros(n, EVENT_DTYPE)
        ev["t"] = np.sort(rng.integers(0, span_us, n))
        ev["x"] = rng.integers(0, 346, n)
        ev["y"] = rng.integers(0, 260, n)
        ev["p"] = rng.integers(0, 2, n)
        parts.append(ev)
    np.savez(path, events=np.concatenate(parts), width=346, height=260)
    return parts[0]


def _read(path: Path) -> np.ndarray:
    return concat_events([b.events for b in open_file(path)])


def test_a_timestamp_reset_fails_the_conversion_unless_partial(tmp_path: Path,
                                                               capsys: pytest.CaptureFixture[str]
                                                               ) -> None:
    src = tmp_path / "reset.npz"
    before = _reset_npz(src)
    out = tmp_path / "out.h5"
    # without --partial: the reset is an error naming it, and no file is left
    assert main(["convert", str(src), str(out)]) == 2
    assert "timestamp reset" in capsys.readouterr().err
    assert not out.exists()
    # with it: exactly the events before the reset, and the reset reported
    assert main(["convert", str(src), str(out), "--partial"]) == 0
    o, err = capsys.readouterr()
    assert f"wrote {len(before):,} events" in o and "before the damage" in o
    assert "warning: input damaged" in err and "timestamp reset" in err
    got = _read(out)
    for f in ("t", "x", "y", "p"):
        assert np.array_equal(got[f], before[f]), f


def test_a_cut_real_recording_converts_every_event_before_the_cut(tmp_path: Path,
                                                                  capsys: pytest.CaptureFixture[str]
                                                                  ) -> None:
    cut, want = cut_real_recording(tmp_path / "cut.aedat4")
    out = tmp_path / "cut.h5"
    assert main(["convert", str(cut), str(out), "--partial"]) == 0
    assert "corrupt or truncated at byte" in capsys.readouterr().err
    got = _read(out)
    assert len(got) == len(want) > 0 and np.array_equal(got["t"], want["t"])
    assert np.array_equal(got["x"], want["x"]) and np.array_equal(got["p"], want["p"])


def test_an_input_named_as_the_outputs_temporary_file_is_refused_and_kept(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    # GIVEN an input that carries the hidden name `payload convert` writes out.npz through
    src = tmp_path / ".out.converting.npz"
    _reset_npz(src)
    size = src.stat().st_size
    # THEN converting it to out.npz refuses and keeps it (before: truncated, then deleted)
    assert main(["convert", str(src), str(tmp_path / "out.npz"), "--partial"]) == 2
    assert "temporary file" in capsys.readouterr().err
    assert src.stat().st_size == size and not (tmp_path / "out.npz").exists()


@pytest.mark.parametrize("as_json", [False, True])
def test_info_of_a_file_refused_at_open_is_a_damaged_summary(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], as_json: bool) -> None:
    # GIVEN an NPZ cut in half: nothing of it can be read (numpy refuses it at open)
    src = tmp_path / "cut.npz"
    _reset_npz(src)
    src.write_bytes(src.read_bytes()[: src.stat().st_size // 2])
    # THEN info prints what precedes the damage (nothing) and a DAMAGED line, exit 1, as
    # for damage found later (before: an error line, exit 2)
    assert main(["info", str(src), *(["--json"] if as_json else [])]) == 1
    out = capsys.readouterr().out
    if as_json:
        doc = json.loads(out)
        assert doc["events"] == 0 and "cut.npz" in doc["damage"]
    else:
        assert "DAMAGED" in out and "cut.npz" in out
