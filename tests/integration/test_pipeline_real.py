"""The whole detection pipeline on every real recording, at its own resolution.

No recording has intruder ground truth, so the checks are: it runs without error, every
event reaches the pipeline, boxes lie on the sensor; and on the two static scenes (sensor
noise only; 100 Hz mains flicker) it reports (almost) nothing; on the roadside ATIS
recording it finds the passing car and the bird.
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


CAR_AND_BIRD = "atis-car-and-bird"


def test_car_and_bird_are_detected_on_the_real_atis_recording() -> None:
    # GIVEN the real ATIS recording of a static roadside camera: a car drives left to right
    # through the lower half (~0.5-2.7 s) while a bird crosses the upper part. The camera is
    # metres from the road, not 20 m above it: the default 6 m size bar converts to 97 px at
    # the mission altitude and the car spans up to 140 px, so the bar is off for this scene.
    (exp,) = [e for e in CASES if e.folder == CAR_AND_BIRD]
    _, dets = run_file(str(exp.file), ["detection.max_size_m=0"])
    by_id: dict[int, list] = {}
    for d in dets:
        by_id.setdefault(d.cluster_id, []).append(d)
    # THEN the car is one object, reported from its entry to the end of its pass, crossing
    # the view left to right in the lower half
    car = max(by_id.values(), key=len)
    xs = [d.centroid_px[0] for d in car]
    assert car[0].t_us <= 1.1e6 and car[-1].t_us >= 2.6e6
    assert xs[0] < 60 and xs[-1] > 250
    assert min(d.centroid_px[1] for d in car) > 120
    # ... and the bird is another object in the upper part, while the car is mid-view
    birds = [ds for ds in by_id.values() if ds is not car
             and max(d.centroid_px[1] for d in ds) < 80]
    assert birds and all(1.3e6 <= d.t_us <= 2.1e6 for ds in birds for d in ds)
    # ... and nothing else
    assert len(by_id) == 1 + len(birds)
