"""The camera component's command protocol against a raw pymavlink ground station on loopback:
one COMMAND_ACK per command addressed to it, none for broadcasts meant for another component,
the discovery requests QGroundControl and MAVSDK send, target camera ids, MESSAGE_INTERVAL by
MAV_CMD_REQUEST_MESSAGE."""

from __future__ import annotations

import contextlib
import math
import time
from collections.abc import Iterator
from typing import Any

import pytest

from payload.config.schema import KeepInViewConfig, MavlinkConfig
from payload.events import Sensor
from payload.publish.mavlink import MavlinkCamera
from payload.publish.mavlink._guidance import KEEP_IN_VIEW_CMD
from payload.publish.mavlink._mav import mavlink as mav
from tests.publish.mavlink_helpers import free_udp_port, heard_by_camera, track

SENSOR = Sensor(346, 260, "DAVIS346")
GCS = (255, 190)
ACCEPTED, DENIED, UNSUPPORTED = (mav.MAV_RESULT_ACCEPTED, mav.MAV_RESULT_DENIED,
                                 mav.MAV_RESULT_UNSUPPORTED)
# A (oldest: the automatic primary) in the middle, B top left
TRACK_A = track(3, 173.0, 130.0, age_us=900_000)
TRACK_B = track(7, 40.0, 30.0, half=8.0, age_us=300_000)


@contextlib.contextmanager
def _linked(**kw: Any) -> Iterator[tuple[MavlinkCamera, Any]]:
    port = free_udp_port()
    cam = MavlinkCamera(MavlinkConfig(enabled=True, connection=f"udpin:127.0.0.1:{port}",
                                      system_id=1, **kw), SENSOR,
                        keep_in_view=KeepInViewConfig(enabled=True))
    cam.update([TRACK_B, TRACK_A], 1_000_000)
    with heard_by_camera(cam, port) as peer:  # a peer at GCS = (255, 190)
        yield cam, peer


def _answers(peer: Any, seconds: float = 0.4) -> tuple[list[Any], dict[str, Any]]:
    """The COMMAND_ACKs from the camera within ``seconds``, and the last of each other message
    type it sent."""
    acks: list[Any] = []
    other: dict[str, Any] = {}
    t_end = time.monotonic() + seconds
    while time.monotonic() < t_end:
        m = peer.recv_match(blocking=True, timeout=0.05)
        if m is None or m.get_srcComponent() != 100:
            continue
        if m.get_type() == "COMMAND_ACK":
            acks.append(m)
        else:
            other[m.get_type()] = m
    return acks, other


def _long(peer: Any, command: int, *params: float, target: int = 100,
          confirmation: int = 0) -> tuple[list[Any], dict[str, Any]]:
    p = [*params, *[0.0] * (7 - len(params))]
    peer.mav.command_long_send(1, target, command, confirmation, *p)
    return _answers(peer)


def _one_ack(answers: tuple[list[Any], dict[str, Any]], command: int, result: int) -> None:
    acks, _ = answers
    assert [(a.command, a.result) for a in acks] == [(command, result)]
    # addressed to the requester (MAVSDK and QGroundControl match on it)
    assert (acks[0].target_system, acks[0].target_component) == GCS


def test_discovery_requests_each_get_one_ack_with_the_message_or_a_refusal() -> None:
    nan = math.nan
    with _linked() as (_cam, peer):
        # what MAVSDK 4.x sends on discovering the camera (seen on the wire), and QGC's
        # deprecated fallbacks (MAVSDK fills unused parameters with NaN)
        for msg_id, result, reply in ((259, ACCEPTED, "CAMERA_INFORMATION"),
                                      (260, DENIED, None), (261, DENIED, None),
                                      (262, DENIED, None), (269, DENIED, None),
                                      (270, DENIED, None), (271, DENIED, None),
                                      (390, ACCEPTED, "ONBOARD_COMPUTER_STATUS")):
            got = _long(peer, mav.MAV_CMD_REQUEST_MESSAGE, msg_id, nan, nan, nan, nan, nan, nan)
            _one_ack(got, mav.MAV_CMD_REQUEST_MESSAGE, result)
            if reply is not None:
                assert reply in got[1], msg_id
        for command, p1 in ((mav.MAV_CMD_REQUEST_CAMERA_INFORMATION, 1.0),
                            (mav.MAV_CMD_REQUEST_CAMERA_SETTINGS, 1.0),
                            (mav.MAV_CMD_REQUEST_STORAGE_INFORMATION, 0.0),
                            (mav.MAV_CMD_REQUEST_CAMERA_CAPTURE_STATUS, 1.0),
                            (mav.MAV_CMD_REQUEST_VIDEO_STREAM_STATUS, 0.0)):
            got = _long(peer, command, p1, 1.0)
            expected = ACCEPTED if command == mav.MAV_CMD_REQUEST_CAMERA_INFORMATION \
                else UNSUPPORTED
            _one_ack(got, command, expected)
        # a retransmission (confirmation 1) is answered again, once
        _one_ack(_long(peer, mav.MAV_CMD_REQUEST_MESSAGE, 259, confirmation=1),
                 mav.MAV_CMD_REQUEST_MESSAGE, ACCEPTED)


def test_broadcasts_for_another_component_are_left_to_it() -> None:
    # GIVEN a camera (with keep-in-view allowed) and a GCS that broadcasts to component 0,
    # as pymavlink scripts do before they know the autopilot's component id
    with _linked() as (cam, peer):
        # WHEN it asks for a stream or a message the camera does not have, aims a track
        # command at another camera (101), or sends a MAV_CMD_USER_1 for someone else
        for command, params in ((mav.MAV_CMD_SET_MESSAGE_INTERVAL, (33, 100_000)),
                                (mav.MAV_CMD_REQUEST_MESSAGE, (148,)),
                                (mav.MAV_CMD_GET_MESSAGE_INTERVAL, (33,)),
                                (mav.MAV_CMD_CAMERA_TRACK_POINT, (40 / 346, 30 / 260, 0, 101)),
                                (mav.MAV_CMD_CAMERA_STOP_TRACKING, (101,)),
                                (KEEP_IN_VIEW_CMD, (0,)), (KEEP_IN_VIEW_CMD, (1,))):
            acks, _ = _long(peer, command, *params, target=0)
            # THEN the camera stays silent (before: DENIED, which raced the autopilot's
            # ACCEPTED; and keep-in-view acted on another component's USER_1)
            assert acks == [], (command, [(a.command, a.result) for a in acks])
        assert cam.primary_track_id == 3
        assert not cam.guidance_snapshot()["engaged"]
        # and what is the camera's is still answered when broadcast
        got = _long(peer, mav.MAV_CMD_REQUEST_MESSAGE, 259, target=0)
        _one_ack(got, mav.MAV_CMD_REQUEST_MESSAGE, ACCEPTED)
        assert "CAMERA_INFORMATION" in got[1]
        _one_ack(_long(peer, mav.MAV_CMD_SET_MESSAGE_INTERVAL, 275, 200_000, target=0),
                 mav.MAV_CMD_SET_MESSAGE_INTERVAL, ACCEPTED)
        # addressed to the camera, the same requests are refused, once each
        _one_ack(_long(peer, mav.MAV_CMD_SET_MESSAGE_INTERVAL, 33, 100_000),
                 mav.MAV_CMD_SET_MESSAGE_INTERVAL, DENIED)
        _one_ack(_long(peer, mav.MAV_CMD_REQUEST_MESSAGE, 148), mav.MAV_CMD_REQUEST_MESSAGE,
                 DENIED)


def test_message_interval_answers_request_message_244() -> None:
    # common.xml: MESSAGE_INTERVAL "is sent in response to the MAV_CMD_REQUEST_MESSAGE
    # command with param1=244 (this message) and param2=message_id"
    with _linked() as (_cam, peer):
        _one_ack(_long(peer, mav.MAV_CMD_SET_MESSAGE_INTERVAL, 275, 50_000),
                 mav.MAV_CMD_SET_MESSAGE_INTERVAL, ACCEPTED)
        got = _long(peer, mav.MAV_CMD_REQUEST_MESSAGE, 244, 275)
        _one_ack(got, mav.MAV_CMD_REQUEST_MESSAGE, ACCEPTED)  # before: DENIED
        mi = got[1]["MESSAGE_INTERVAL"]
        assert (mi.message_id, mi.interval_us) == (275, 50_000)
        _one_ack(_long(peer, mav.MAV_CMD_SET_MESSAGE_INTERVAL, 276, -1),
                 mav.MAV_CMD_SET_MESSAGE_INTERVAL, ACCEPTED)
        got = _long(peer, mav.MAV_CMD_REQUEST_MESSAGE, 244, 276)
        _one_ack(got, mav.MAV_CMD_REQUEST_MESSAGE, ACCEPTED)
        mi = got[1]["MESSAGE_INTERVAL"]
        assert (mi.message_id, mi.interval_us) == (276, -1)  # disabled
        # a stream the camera does not have
        _one_ack(_long(peer, mav.MAV_CMD_REQUEST_MESSAGE, 244, 33),
                 mav.MAV_CMD_REQUEST_MESSAGE, DENIED)


def test_broadcast_track_commands_honour_the_target_camera_id() -> None:
    on_b = (40 / 346, 30 / 260)
    with _linked() as (cam, peer):
        # broadcast, TRACK_POINT's param4 names another MAVLink camera (101) or one the
        # autopilot proxies (2): not this camera's, left unanswered, the pick unchanged
        for camera_id in (101.0, 2.0):
            acks, _ = _long(peer, mav.MAV_CMD_CAMERA_TRACK_POINT, *on_b, 0.0, camera_id,
                            target=0)
            assert acks == [] and cam.primary_track_id == 3, camera_id
        # this camera's own component id, 0 (all cameras) and NaN (unset) are its
        for camera_id in (100.0, math.nan, 0.0):
            _one_ack(_long(peer, mav.MAV_CMD_CAMERA_STOP_TRACKING, target=0),
                     mav.MAV_CMD_CAMERA_STOP_TRACKING, ACCEPTED)
            _one_ack(_long(peer, mav.MAV_CMD_CAMERA_TRACK_POINT, *on_b, 0.0, camera_id,
                           target=0), mav.MAV_CMD_CAMERA_TRACK_POINT, ACCEPTED)
            assert cam.primary_track_id == 7, camera_id
        # STOP_TRACKING for camera 101 leaves this camera's pick alone
        acks, _ = _long(peer, mav.MAV_CMD_CAMERA_STOP_TRACKING, 101, target=0)
        assert acks == [] and cam.primary_track_id == 7
        # TRACK_RECTANGLE's camera id is param5: COMMAND_INT carries it in x
        around_a = (150 / 346, 110 / 260, 200 / 346, 150 / 260)
        peer.mav.command_int_send(1, 0, 0, mav.MAV_CMD_CAMERA_TRACK_RECTANGLE, 0, 0,
                                  *around_a, 101, 0, 0.0)
        assert _answers(peer)[0] == [] and cam.primary_track_id == 7
        peer.mav.command_int_send(1, 0, 0, mav.MAV_CMD_CAMERA_TRACK_RECTANGLE, 0, 0,
                                  *around_a, 0, 0, 0.0)
        _one_ack(_answers(peer), mav.MAV_CMD_CAMERA_TRACK_RECTANGLE, ACCEPTED)
        assert cam.primary_track_id == 3
        # addressed to component 100 the command is this camera's, whatever the id
        _one_ack(_long(peer, mav.MAV_CMD_CAMERA_TRACK_POINT, *on_b, 0.0, 1.0),
                 mav.MAV_CMD_CAMERA_TRACK_POINT, ACCEPTED)
        assert cam.primary_track_id == 7


def test_an_upside_down_rectangle_or_a_radius_beyond_0_1_is_denied() -> None:
    around_a = (150 / 346, 110 / 260, 200 / 346, 150 / 260)
    with _linked() as (cam, peer):
        # a rectangle whose "top left" is below or right of its "bottom right" corner, and a
        # point radius outside common.xml's 0..1: invalid parameters (before: the corners
        # were swapped and the radius taken as it came, ACCEPTED, the pick changed)
        x0, y0, x1, y1 = around_a
        for params in ((x0, y1, x1, y0), (x1, y0, x0, y1)):
            _one_ack(_long(peer, mav.MAV_CMD_CAMERA_TRACK_RECTANGLE, *params),
                     mav.MAV_CMD_CAMERA_TRACK_RECTANGLE, DENIED)
        for radius in (1.5, -0.1):
            _one_ack(_long(peer, mav.MAV_CMD_CAMERA_TRACK_POINT, 0.95, 0.95, radius),
                     mav.MAV_CMD_CAMERA_TRACK_POINT, DENIED)
        assert cam.primary_track_id == 3
        # the same rectangle the right way round, and an unset (NaN) radius, still pick
        _one_ack(_long(peer, mav.MAV_CMD_CAMERA_TRACK_POINT, 40 / 346, 30 / 260, math.nan),
                 mav.MAV_CMD_CAMERA_TRACK_POINT, ACCEPTED)
        assert cam.primary_track_id == 7
        _one_ack(_long(peer, mav.MAV_CMD_CAMERA_TRACK_RECTANGLE, *around_a),
                 mav.MAV_CMD_CAMERA_TRACK_RECTANGLE, ACCEPTED)
        assert cam.primary_track_id == 3


@pytest.mark.parametrize("cx", [-6.0, 350.0])
def test_image_status_point_of_a_track_beyond_the_edge_stays_in_0_1(cx: float) -> None:
    # GIVEN the primary track's centre just outside the image (the tracker keeps a track up
    # to its exit margin beyond the edge)
    with _linked(stream_at_start=True, image_status_interval_s=0.05) as (cam, peer):
        cam.update([track(4, cx, 130.0, half=8.0)], 2_000_000)
        time.sleep(0.2)
        _, got = _answers(peer, 0.3)
        m = got["CAMERA_TRACKING_IMAGE_STATUS"]
        # THEN its point is on the edge, normalised 0..1 as common.xml has it (before: -0.017
        # or 1.012), like the box
        assert m.point_x == pytest.approx(0.0 if cx < 0 else 1.0)
        assert m.point_y == pytest.approx(0.5)
        assert 0.0 <= m.rec_top_x <= m.rec_bottom_x <= 1.0


def test_onboard_computer_status_says_it_is_a_payload_computer() -> None:
    with _linked() as (_cam, peer):
        got = _long(peer, mav.MAV_CMD_REQUEST_MESSAGE, 390)
        _one_ack(got, mav.MAV_CMD_REQUEST_MESSAGE, ACCEPTED)
        st = got[1]["ONBOARD_COMPUTER_STATUS"]
        # common.xml: "6-9: Payload computers" (before: 0, the primary mission computer)
        assert st.type == 6
        # what it cannot know is sent as the unused values, what it knows in MiB
        assert st.gpu_cores == [255] * 4 and st.fan_speed == [0x7FFF] * 4
        assert st.link_tx_rate == [0xFFFFFFFF] * 6
        assert 0 < st.ram_usage <= st.ram_total < 0xFFFFFFFF
