"""`payload convert` of every real recording to AEDAT4, HDF5 and MCAP reads back identical."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from payload.cli import main
from payload.events import concat_events
from payload.sources.registry import open_file
from tests.sources.test_real_data import CASES, _id

pytestmark = pytest.mark.realdata


def _events(path: Path) -> tuple[np.ndarray, tuple[int, int]]:
    src = open_file(path)
    try:
        ev = concat_events([b.events for b in src])
        return ev, (src.sensor.width_px, src.sensor.height_px)
    finally:
        src.close()


@pytest.mark.parametrize("exp", CASES, ids=[_id(e) for e in CASES])
def test_convert_to_aedat4_hdf5_mcap_round_trips(exp, tmp_path: Path, capsys) -> None:
    original, size = _events(exp.file)
    for ext in ("aedat4", "h5", "mcap"):
        out = tmp_path / f"converted.{ext}"
        assert main(["convert", str(exp.file), str(out)]) == 0, capsys.readouterr().err
        back, back_size = _events(out)
        assert back_size == size, ext
        assert len(back) == len(original) == exp.events, ext
        for field in ("t", "x", "y", "p"):
            assert np.array_equal(back[field], original[field]), (ext, field)
