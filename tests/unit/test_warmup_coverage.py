"""The flight warm-up compiles (or loads) the kernels a flight first needs after arming."""

from __future__ import annotations

import subprocess
import sys

import pytest

_PROBE = """
from payload.config import PayloadConfig
from payload.events import Sensor
from payload.tracking import _kernels as K
from payload.warmup import warm_up
warm_up(PayloadConfig(), Sensor(346, 260))
print(len(K.count_in_boxes.signatures), len(K.mask_in_boxes.signatures))
"""


@pytest.mark.timeout(240)
def test_warm_up_readies_the_tracking_kernels_of_the_first_confirmed_track() -> None:
    # the warm-up scene confirms no track: the checker's and track mode's kernels were
    # compiled at a flight's first intruder (0.5-0.9 s each, inside its first alert)
    r = subprocess.run([sys.executable, "-c", _PROBE], capture_output=True, text=True,
                       timeout=230)
    assert r.returncode == 0, r.stderr
    assert r.stdout.split() == ["1", "1"], r.stdout


@pytest.mark.parametrize("size", [(1, 1), (4, 3), (5, 5), (346, 2)])
def test_the_warm_up_scene_stays_on_a_small_sensor(size: tuple[int, int]) -> None:
    from payload.events import Sensor
    from payload.warmup import synthetic_scene

    # GIVEN a recording of a tiny sensor (its file states the size: a crop, a test pattern)
    sensor = Sensor(*size)
    # THEN the warm-up scene is drawn on it (before: a 5 px wide sensor raised
    # ZeroDivisionError before arming, and narrower or lower ones put events outside the
    # sensor, into kernels that index per-pixel arrays unchecked)
    scene = synthetic_scene(sensor, duration_us=20_000)
    assert sum(len(b) for b in scene) > 0
    for batch in scene:
        batch.validate()
