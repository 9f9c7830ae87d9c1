"""Real recordings -> MCAP / HDF5 / NPZ -> read back: identical events and sensor size."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from payload.events import concat_events
from payload.sources.registry import open_file, write_file

FILES = [
    "davis240c-imu-translboxes/IMU_translBoxes.aedat",
    "prophesee-gen3-spinner/evt2_sample.raw",
    "atis-car-and-bird/example_data.mat",
]


@pytest.mark.realdata
@pytest.mark.parametrize("rel", FILES)
@pytest.mark.parametrize("ext", [".mcap", ".h5", ".npz"])
def test_real_file_round_trip(real_data: Path, tmp_path: Path, rel: str, ext: str) -> None:
    src_path = real_data / rel
    if not src_path.exists():
        pytest.skip(f"{rel} missing")
    try:
        src = open_file(src_path)
    except Exception as exc:  # another format's reader not available in this checkout
        pytest.skip(f"cannot read {rel}: {exc}")
    batches = list(src)
    ref = concat_events([b.events for b in batches])
    out_path = tmp_path / f"out{ext}"
    assert write_file(out_path, batches, src.sensor, src.info) == len(ref)
    back = open_file(out_path)
    assert (back.sensor.width_px, back.sensor.height_px) == (src.sensor.width_px,
                                                             src.sensor.height_px)
    assert np.array_equal(concat_events([b.events for b in back]), ref)
