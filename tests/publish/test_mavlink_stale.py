"""A processing loop that stops handing tracks over (a hung pipeline, a stuck source): the
camera stops presenting its last tracks as live to a MAVLink-only ground station, and
returns to normal when the updates resume. Real loopback UDP, a pymavlink peer."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Iterator
from typing import Any

from payload.config.schema import MavlinkConfig
from payload.events import Sensor
from payload.publish.mavlink import MavlinkCamera
from payload.publish.mavlink._mav import mavlink as mav
from payload.publish.track_records import unpack_part
from payload.track import GeoFix
from tests.publish.mavlink_helpers import free_udp_port, heard_by_camera, track

SENSOR = Sensor(346, 260, "DAVIS346")
GEO = GeoFix(37.41095, -6.00155, 0.0, 2.5, 1.0, 0.0)
MARGIN_S = 0.5  # thread wake-up (<= 50 ms), a heartbeat period, a loaded test machine


class Feeder:
    """The processing loop's side: a confirmed track handed over every 20 ms while on."""

    def __init__(self, cam: MavlinkCamera) -> None:
        self.cam = cam
        self.on = threading.Event()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        t_us = 0
        while not self._stop.wait(0.02):
            if self.on.is_set():
                t_us += 20_000
                self.cam.update([track(3, 173.0, 130.0, geo=GEO)], t_us)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(1.0)


def _camera(**kw: Any) -> tuple[MavlinkCamera, int]:
    port = free_udp_port()
    cfg = MavlinkConfig(enabled=True, connection=f"udpin:127.0.0.1:{port}", system_id=1, **kw)
    return MavlinkCamera(cfg, SENSOR), port


def _camera_msgs(peer: Any, seconds: float) -> Iterator[Any]:
    """The camera's messages for ``seconds`` (the peer keeps the udpin side's address)."""
    t_end = time.monotonic() + seconds
    next_hb = 0.0
    while time.monotonic() < t_end:
        if time.monotonic() >= next_hb:
            peer.mav.heartbeat_send(6, 8, 0, 0, 4)
            next_hb = time.monotonic() + 0.5
        m = peer.recv_match(blocking=True, timeout=0.05)
        if m is not None and m.get_srcComponent() == 100:
            yield m


def _until(peer: Any, pred: Callable[[Any], bool], timeout_s: float) -> float | None:
    """Seconds until the camera sent a message ``pred`` accepts (None: not within)."""
    t0 = time.monotonic()
    for m in _camera_msgs(peer, timeout_s):
        if pred(m):
            return time.monotonic() - t0
    return None


def _is(kind: str, **fields: int) -> Callable[[Any], bool]:
    return lambda m: m.get_type() == kind and all(getattr(m, k) == v for k, v in fields.items())


def test_stalled_updates_turn_status_idle_stop_lists_and_heartbeat_critical() -> None:
    bound_s = 0.4
    cam, port = _camera(stale_after_s=bound_s, stream_at_start=True, heartbeat_hz=10.0,
                        image_status_interval_s=0.05, geo_status_interval_s=0.05,
                        track_list_period_s=0.1)
    feeder = Feeder(cam)
    try:
        feeder.on.set()
        with heard_by_camera(cam, port) as peer:
            # GIVEN a live loop: the peer sees the track ACTIVE, lists, an ACTIVE heartbeat
            assert _until(peer, _is("CAMERA_TRACKING_IMAGE_STATUS", tracking_status=1), 2.0) \
                is not None
            assert _until(peer, _is("HEARTBEAT", system_status=mav.MAV_STATE_ACTIVE), 1.0) \
                is not None
            assert _until(peer, _is("TUNNEL"), 1.0) is not None
            # WHEN the loop stops handing updates over
            feeder.on.clear()
            # THEN within the bound (plus a margin) the heartbeat says CRITICAL
            took = _until(peer, _is("HEARTBEAT", system_status=mav.MAV_STATE_CRITICAL),
                          bound_s + MARGIN_S + 0.5)
            assert took is not None and took < bound_s + MARGIN_S, took
            # and while stale: image and geo status IDLE, no track list, no ACTIVE heartbeat
            seen = list(_camera_msgs(peer, 0.5))
            kinds = {m.get_type() for m in seen}
            assert {"CAMERA_TRACKING_IMAGE_STATUS", "CAMERA_TRACKING_GEO_STATUS"} <= kinds
            assert "TUNNEL" not in kinds
            assert all(m.tracking_status == 0 for m in seen
                       if m.get_type().startswith("CAMERA_TRACKING"))
            assert all(m.system_status == mav.MAV_STATE_CRITICAL for m in seen
                       if m.get_type() == "HEARTBEAT")
            st = cam.snapshot()["gauges"]
            assert st["stale_episodes"] == 1 and st["stale_s"] > bound_s
            # WHEN the updates resume
            feeder.on.set()
            # THEN ACTIVE again, at once: status, heartbeat and a fresh list with the track
            assert _until(peer, _is("HEARTBEAT", system_status=mav.MAV_STATE_ACTIVE),
                          MARGIN_S) is not None
            assert _until(peer, _is("CAMERA_TRACKING_IMAGE_STATUS", tracking_status=1),
                          MARGIN_S) is not None
            assert _until(peer, _is("CAMERA_TRACKING_GEO_STATUS", tracking_status=1),
                          MARGIN_S) is not None
            tun = [m for m in _camera_msgs(peer, 0.3) if m.get_type() == "TUNNEL"]
            assert tun
            part = unpack_part(bytes(tun[-1].payload), tun[-1].payload_length)
            assert [r.track_id for r in part.records] == [3]
            st = cam.snapshot()["gauges"]
            assert st["stale_episodes"] == 1 and st["stale_s"] == 0.0
            assert st["stale_total_s"] > bound_s
    finally:
        feeder.close()


def test_default_bound_and_a_requested_status_while_stale() -> None:
    # GIVEN the default bound (1 s) and a loop that handed over one list, then hung
    cam, port = _camera(heartbeat_hz=10.0)
    bound_s = cam.cfg.stale_after_s
    assert bound_s == 1.0
    cam.update([track(3, 173.0, 130.0, geo=GEO)], 20_000)
    with heard_by_camera(cam, port) as peer:
        t0 = time.monotonic()
        assert _until(peer, _is("HEARTBEAT", system_status=mav.MAV_STATE_ACTIVE), 0.5) \
            is not None
        # THEN the heartbeat turns CRITICAL within the bound plus a margin
        assert _until(peer, _is("HEARTBEAT", system_status=mav.MAV_STATE_CRITICAL),
                      bound_s + MARGIN_S + 0.5) is not None
        assert time.monotonic() - t0 < bound_s + MARGIN_S + 0.1
        # and a GCS asking for the tracking status (REQUEST_MESSAGE; not streamed here) is
        # told IDLE
        peer.mav.command_long_send(1, 100, mav.MAV_CMD_REQUEST_MESSAGE, 0, 275, 0, 0, 0, 0,
                                   0, 0)
        got = [m for m in _camera_msgs(peer, 0.5)
               if m.get_type() == "CAMERA_TRACKING_IMAGE_STATUS"]
        assert len(got) == 1 and got[0].tracking_status == 0
