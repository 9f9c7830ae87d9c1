"""The whole detection pipeline on every real recording, at its own resolution.

No recording has intruder ground truth, so the checks are: it runs without error, every
event reaches the pipeline, boxes lie on the sensor; and on the two static scenes (sensor
noise only; 100 Hz mains flicker) it reports (almost) nothing.
"""

from __future__ import annotations

import pytest

from payload.campaign import run_file
from payload.sources.registry import open_file
from tests.sources.test_real_data import CASES, _id

pytestmark = pytest.mark.realdata

STATIC_NOISE = "dvxplorer-vga-rosbag-static-noise"
FLICKER = "davis346-lab-robot-flicker"


@pytest.mark.parametrize("exp", CASES, ids=[_id(e) for e in CASES])
def test_pipeline_runs_on_real_recording(exp) -> None:
    src = open_file(exp.file)
    w, h = src.sensor.width_px, src.sensor.height_px
    src.close()
    n, dets = run_file(str(exp.file))
    assert n == exp.events
    for d in dets:
        assert 0 <= d.box_px[0] <= d.box_px[2] <= w and 0 <= d.box_px[1] <= d.box_px[3] <= h
    if exp.folder == STATIC_NOISE:
        # uniform sensor noise never beats the scene mean + floor of the APM
        assert dets == []
    if exp.folder == FLICKER:
        # 130 ms of 100 Hz flicker on a static bench: measured 6 detections of 2 objects on
        # the pegboard edges, all after the APM's per-cell slow average has seen only
        # 100-130 ms (its 2 s warm-up); bound it so a regression shows
        assert len({d.cluster_id for d in dets}) <= 2
