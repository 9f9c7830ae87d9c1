"""The payload's camera component seen by an independent MAVLink implementation: MAVSDK 4.x
(the native C++ library) as a ground station on loopback UDP."""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Iterator
from typing import Any

import pytest

from payload import __version__
from payload._version import firmware_version_u32
from payload.alerts import Alert, AlertKind, Severity
from payload.config.schema import MavlinkConfig
from payload.events import Sensor
from payload.publish.mavlink import MavlinkCamera
from tests.publish.mavlink_helpers import free_udp_port, track, wait_for

mavsdk = pytest.importorskip("mavsdk")
from mavsdk.plugins.camera import Camera  # noqa: E402
from mavsdk.plugins.mavlink_direct import MavlinkDirect, MavlinkMessage  # noqa: E402
from mavsdk.plugins.telemetry import StatusTextType, Telemetry  # noqa: E402

GCS_SYS, GCS_COMP = 245, 190
SENSOR = Sensor(346, 260, "DAVIS346")
# Track A: oldest, centred in the image; track B: younger, top left.
TRACK_A = track(3, 173.0, 130.0, age_us=900_000)
TRACK_B = track(7, 40.0, 30.0, half=8.0, age_us=300_000)


class Peer:
    """MAVSDK ground station: messages by name, commands with their final COMMAND_ACK."""

    def __init__(self, port: int) -> None:
        self.sdk = mavsdk.Mavsdk(mavsdk.Configuration.create_with_component_type(
            mavsdk.ComponentType.GROUND_STATION))
        assert self.sdk.add_any_connection(f"udpin://127.0.0.1:{port}") == \
            mavsdk.ConnectionResult.SUCCESS
        self.messages: dict[str, list[tuple[float, dict[str, Any], int]]] = {}
        self.texts: list[tuple[StatusTextType, str]] = []
        self._lock = threading.Lock()

    def attach(self) -> None:
        assert wait_for(lambda: self.sdk.system_count() > 0, 5.0), "no system discovered"
        self.system = self.sdk.get_systems()[0]
        self.direct = MavlinkDirect(self.system)
        self.direct.subscribe_message("", self._on_msg)
        self.telemetry = Telemetry(self.system)
        self.telemetry.subscribe_status_text(lambda st, _u: self.texts.append((st.type, st.text)))
        self.camera = Camera(self.system)

    def _on_msg(self, m: MavlinkMessage, _u: object) -> None:
        with self._lock:
            self.messages.setdefault(m.message_name, []).append(
                (time.monotonic(), json.loads(m.fields_json), m.component_id))

    def got(self, name: str) -> list[tuple[float, dict[str, Any], int]]:
        with self._lock:
            return list(self.messages.get(name, []))

    def command(self, command: int, *params: float) -> int:
        p = [*params, *[0.0] * (7 - len(params))]
        fields = {"target_system": 1, "target_component": 100, "command": command,
                  "confirmation": 0, **{f"param{i + 1}": v for i, v in enumerate(p)}}
        ack = self.direct.send_command(MavlinkMessage("COMMAND_LONG", GCS_SYS, GCS_COMP, 1, 100,
                                                      json.dumps(fields)))
        d = json.loads(ack.fields_json)
        assert d["command"] == command
        return int(d["result"])


@pytest.fixture(scope="module")
def link() -> Iterator[tuple[MavlinkCamera, Peer]]:
    port = free_udp_port()
    # one update() stands for a live loop here (stale_after_s: its tracks stay live)
    cfg = MavlinkConfig(enabled=True, connection=f"udpout:127.0.0.1:{port}", system_id=1,
                        stale_after_s=0.0)
    cam = MavlinkCamera(cfg, SENSOR)
    peer = Peer(port)
    cam.start()
    cam.update([TRACK_B, TRACK_A], 1_000_000)
    try:
        peer.attach()
        yield cam, peer
    finally:
        peer.sdk.destroy()
        cam.close()
    assert "internal_error" not in cam.stats.dropped


def test_seen_as_camera_component(link: tuple[MavlinkCamera, Peer]) -> None:
    _cam, peer = link
    assert peer.system.get_system_id() == 1
    assert wait_for(lambda: 100 in peer.system.component_ids())
    assert peer.system.has_camera()
    assert not peer.system.has_autopilot()
    assert wait_for(lambda: bool(peer.got("HEARTBEAT")), 3.0)
    _t, hb, comp = peer.got("HEARTBEAT")[-1]
    assert comp == 100 and hb["type"] == 30 and hb["autopilot"] == 8  # CAMERA, INVALID
    # MAVSDK's camera plugin requests CAMERA_INFORMATION itself and lists the camera
    assert wait_for(lambda: len(peer.camera.camera_list().cameras) == 1, 5.0)
    info = peer.camera.camera_list().cameras[0]
    assert info.component_id == 100
    assert (info.horizontal_resolution_px, info.vertical_resolution_px) == (346, 260)
    assert "DAVIS346" in info.model_name


def test_camera_information_on_request_has_tracking_flags(
        link: tuple[MavlinkCamera, Peer]) -> None:
    _cam, peer = link
    n0 = len(peer.got("CAMERA_INFORMATION"))
    assert peer.command(512, 259) == 0  # MAV_CMD_REQUEST_MESSAGE -> ACCEPTED
    assert wait_for(lambda: len(peer.got("CAMERA_INFORMATION")) > n0, 3.0)
    info = peer.got("CAMERA_INFORMATION")[-1][1]  # as MAVSDK decoded it
    flags = info["flags"]
    assert flags & 512 and flags & 1024 and flags & 2048  # point, rectangle, geo status
    assert info["firmware_version"] == firmware_version_u32(__version__)
    assert peer.command(512, 9999) == 2  # a message we do not provide -> DENIED


def test_tracking_status_at_requested_interval(link: tuple[MavlinkCamera, Peer]) -> None:
    cam, peer = link
    cam.update([TRACK_B, TRACK_A], 2_000_000)
    assert peer.command(511, 275, 50_000) == 0  # 20 Hz
    time.sleep(0.3)
    t0 = time.monotonic()
    time.sleep(1.5)
    window = [m for t, m, _c in peer.got("CAMERA_TRACKING_IMAGE_STATUS") if t >= t0]
    assert 24 <= len(window) <= 33, len(window)  # 30 expected
    m = window[-1]
    # automatic primary: the oldest confirmed track, A, centred at (173, 130) of 346x260
    assert m["tracking_status"] == 1 and m["target_data"] == 4
    assert m["point_x"] == pytest.approx(0.5, abs=1e-6)
    assert m["point_y"] == pytest.approx(0.5, abs=1e-6)
    assert m["rec_top_x"] == pytest.approx(163 / 346, abs=1e-6)
    assert m["rec_top_y"] == pytest.approx(120 / 260, abs=1e-6)
    assert m["rec_bottom_x"] == pytest.approx(183 / 346, abs=1e-6)
    assert m["rec_bottom_y"] == pytest.approx(140 / 260, abs=1e-6)
    assert peer.command(511, 275, -1) == 0  # disable
    time.sleep(0.2)
    n = len(peer.got("CAMERA_TRACKING_IMAGE_STATUS"))
    time.sleep(0.4)
    assert len(peer.got("CAMERA_TRACKING_IMAGE_STATUS")) == n


def test_long_alert_arrives_as_whole_text(link: tuple[MavlinkCamera, Peer]) -> None:
    cam, peer = link
    text = ("New intruder: track 7 confirmed after 10 hits at lat 37.41093 lon -6.00158, "
            "moving north-east at 1.4 m/s")
    assert len(text) > 100
    assert cam.alert(Alert(11, 0, AlertKind.INTRUDER_NEW, Severity.ALERT, text, track_id=7))
    assert wait_for(lambda: any(t == text for _s, t in peer.texts), 3.0), peer.texts
    sev = next(s for s, t in peer.texts if t == text)
    assert sev == StatusTextType.ALERT


def test_track_commands_change_primary(link: tuple[MavlinkCamera, Peer]) -> None:
    cam, peer = link
    cam.update([TRACK_B, TRACK_A], 3_000_000)
    assert cam.primary_track_id == 3
    # point on B (40, 30) px -> normalised
    assert peer.command(2004, 40 / 346, 30 / 260, 0.0) == 0
    assert cam.primary_track_id == 7
    assert wait_for(lambda: any(abs(m["point_x"] - 40 / 346) < 1e-6 and m["tracking_mode"] == 1
                                for _t, m, _c in peer.got("CAMERA_TRACKING_IMAGE_STATUS")))
    # nothing at the bottom right corner: FAILED, pick unchanged
    assert peer.command(2004, 0.95, 0.95, 0.0) == 4
    assert cam.primary_track_id == 7
    # outside 0..1: DENIED
    assert peer.command(2004, 1.5, 0.5, 0.0) == 2
    # a rectangle around A
    assert peer.command(2005, 150 / 346, 110 / 260, 200 / 346, 150 / 260) == 0
    assert cam.primary_track_id == 3
    assert peer.command(2004, 40 / 346, 30 / 260, 0.0) == 0
    assert cam.primary_track_id == 7
    # stop: back to the automatic choice (oldest confirmed: A)
    assert peer.command(2010) == 0
    assert cam.primary_track_id == 3
    # rectangle over empty sky: FAILED
    assert peer.command(2005, 0.8, 0.0, 1.0, 0.1) == 4
