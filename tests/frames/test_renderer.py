"""Event frames: known events give known colours, 33 ms cadence, gaps, boxes, JPEG."""

from __future__ import annotations

import cv2
import numpy as np

from payload.config.schema import FrameConfig
from payload.events import EventBatch, Sensor, make_events
from payload.frames import EventFrameRenderer
from payload.track import Track, TrackStatus

SENSOR = Sensor(64, 48, "test")
_COV = tuple(tuple(float(i == j) for j in range(4)) for i in range(4))


def _track(tid, box, status=TrackStatus.CONFIRMED):
    cx, cy = (box[0] + box[2]) / 2, (box[1] + box[3]) / 2
    return Track(tid, 0, (cx, cy, 0.0, 0.0), _COV, box, status, 5, 0)  # type: ignore[arg-type]


def _batch(t, x, y, p, t0, t1):
    return EventBatch(make_events(t, x, y, p), SENSOR, t0, t1)


def test_known_events_give_known_colours():
    # GIVEN ON x2 at (3,2), OFF x1 at (5,4), one of each at (1,1); saturation 2
    r = EventFrameRenderer(FrameConfig(period_us=10_000, saturation_events=2), SENSOR)
    b = _batch([100, 200, 300, 400, 500], [3, 3, 5, 1, 1], [2, 2, 4, 1, 1], [1, 1, 0, 1, 0],
               0, 10_000)
    # WHEN the batch completes the frame
    (f,) = r.process(b)
    # THEN the colours follow red = ON, blue = OFF, level = count * 255 // 2
    assert tuple(f.rgb[2, 3]) == (255, 0, 0)
    assert tuple(f.rgb[4, 5]) == (0, 0, 127)
    assert tuple(f.rgb[1, 1]) == (127, 0, 127)
    assert f.rgb.sum() == 255 + 127 + 254
    assert (f.n_on, f.n_off) == (3, 2)
    assert (f.t_begin_us, f.t_end_us, f.t_us) == (0, 10_000, 10_000)


def test_frames_follow_the_33ms_grid_across_batches():
    # GIVEN 10 ms batches and events on both sides of the first 33 333 µs boundary
    r = EventFrameRenderer(FrameConfig(), SENSOR)
    frames = []
    for a in range(0, 100_000, 10_000):
        t = [t for t in (33_332, 33_333, 66_665, 66_666) if a <= t < a + 10_000]
        frames += r.process(_batch(t, [1] * len(t), [1] * len(t), [1] * len(t), a, a + 10_000))
    # THEN three frames on the grid, each event in the frame that holds its time
    assert [(f.t_begin_us, f.t_end_us) for f in frames] == [
        (0, 33_333), (33_333, 66_666), (66_666, 99_999)]
    assert [f.n_on for f in frames] == [1, 2, 1]


def test_frame_is_held_until_the_stream_reaches_its_end():
    r = EventFrameRenderer(FrameConfig(period_us=10_000), SENSOR)
    assert r.process(_batch([5], [0], [0], [1], 0, 9_999)) == []
    (f,) = r.process(_batch([], [], [], [], 9_999, 10_000))
    assert f.n_on == 1


def test_gap_gives_empty_frames_then_skips_and_counts():
    # GIVEN an event, 2 s of silence, then an event (period 10 ms, at most 5 empty frames)
    r = EventFrameRenderer(FrameConfig(period_us=10_000, max_empty_frames=5), SENSOR)
    frames = r.process(_batch([1_000], [2], [2], [1], 0, 10_000))
    frames += r.process(_batch([], [], [], [], 10_000, 2_000_000))
    frames += r.process(_batch([2_005_000], [3], [3], [0], 2_000_000, 2_010_000))
    # THEN: the first frame, 5 empty ones, a jump (counted), and the next event's frame
    assert frames[0].n_on == 1
    assert [f.n_on + f.n_off for f in frames[1:6]] == [0] * 5
    assert frames[-1].n_off == 1 and (frames[-1].t_begin_us, frames[-1].t_end_us) == (
        2_000_000, 2_010_000)
    assert len(frames) == 7
    skipped = r.stats.dropped["gap_frames_skipped"]
    assert 1 + 5 + skipped + 1 == 201  # every 10 ms slot of [0, 2.01 s) is accounted for


def test_boxes_and_ids_are_drawn_on_the_view_only():
    # GIVEN a confirmed, a coasting and a tentative track
    r = EventFrameRenderer(FrameConfig(period_us=10_000), SENSOR)
    tracks = [_track(3, (10.0, 10.0, 20.0, 20.0)),
              _track(4, (30.0, 5.0, 40.0, 15.0), TrackStatus.COASTING),
              _track(5, (45.0, 30.0, 55.0, 40.0), TrackStatus.TENTATIVE)]
    (f,) = r.process(_batch([], [], [], [], 0, 10_000), tracks)
    # THEN confirmed is green, coasting yellow, x1/y1 exclusive; tentative not drawn
    assert tuple(f.view[10, 10]) == (0, 255, 0) and tuple(f.view[19, 19]) == (0, 255, 0)
    assert tuple(f.view[20, 20]) == (0, 0, 0) and tuple(f.view[15, 15]) == (0, 0, 0)
    assert tuple(f.view[5, 30]) == (255, 255, 0)
    assert f.view[30:41, 45:56].sum() == 0
    assert f.track_ids == (3, 4)
    assert f.rgb.sum() == 0  # the log's image has no overlays


def test_jpeg_is_the_downscaled_view():
    r = EventFrameRenderer(FrameConfig(period_us=10_000, jpeg_max_width_px=32, saturation_events=1), SENSOR)
    xs, ys = np.meshgrid(np.arange(50), np.arange(4, 12))  # an ON band, rows 4-11
    n = xs.size
    (f,) = r.process(_batch([10] * n, xs.ravel(), ys.ravel(), [1] * n, 0, 10_000))
    img = cv2.imdecode(np.frombuffer(f.jpeg, np.uint8), cv2.IMREAD_COLOR)
    assert img.shape == (24, 32, 3) and f.jpeg_shape == (24, 32)
    assert f.rgb.shape == (48, 64, 3)
    # the ON band (rows 2-5 after 2x downscaling) survives compression as red (BGR in cv2)
    assert img[3, 5, 2] > 200 and img[3, 5, 0] < 60 and img[20, 5].max() < 60


def test_flush_emits_the_last_partial_frame_once():
    # GIVEN a stream that ends 5 ms into its second 10 ms frame, with 2 events there
    r = EventFrameRenderer(FrameConfig(period_us=10_000), SENSOR)
    frames = r.process(_batch([5_000], [1], [1], [1], 0, 10_000))
    frames += r.process(_batch([11_000, 14_000], [2, 3], [2, 3], [1, 0], 10_000, 15_000))
    assert [(f.t_begin_us, f.t_end_us) for f in frames] == [(0, 10_000)]
    # WHEN the stream ends
    (last,) = r.flush()
    # THEN the tail is a frame of its own, up to the end of the stream, with every event
    assert (last.t_begin_us, last.t_end_us, last.n_on, last.n_off) == (10_000, 15_000, 1, 1)
    assert tuple(last.rgb[2, 2]) == (127, 0, 0) and tuple(last.rgb[3, 3]) == (0, 0, 127)
    assert r.flush() == []  # once
    assert r.stats.gauges["frames"] == 2


def test_flush_of_an_empty_tail_gives_no_frame():
    r = EventFrameRenderer(FrameConfig(period_us=10_000), SENSOR)
    assert len(r.process(_batch([5_000], [1], [1], [1], 0, 10_000))) == 1
    r.process(_batch([], [], [], [], 10_000, 15_000))
    assert r.flush() == []
    assert EventFrameRenderer(FrameConfig(), SENSOR).flush() == []  # nothing seen at all
