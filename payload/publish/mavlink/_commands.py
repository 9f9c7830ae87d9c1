"""Command handlers of the MAVLink camera component: ``(self, msg) -> (MAV_RESULT,
messages to send after the ACK)``, looked up in :data:`COMMANDS` by command id.

A mixin of :class:`payload.publish.mavlink.component.MavlinkCamera`: the handlers run on
its thread and read the state it owns (declared below); the component sends the ACK, then
the follow-up messages.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from typing import Any

from payload import __version__
from payload._version import firmware_version_u32
from payload.config.schema import MavlinkConfig
from payload.events import Sensor
from payload.publish.mavlink import messages as enc
from payload.publish.mavlink._guidance import KEEP_IN_VIEW_CMD, GuidanceLink
from payload.publish.mavlink._mav import NOT_OURS, mavlink
from payload.publish.mavlink.selection import PrimarySelector
from payload.publish.mavlink.sysinfo import HostMonitor
from payload.publish.mavlink.telemetry import TelemetryAssembler
from payload.track import Track

IMAGE_STATUS_ID = 275
GEO_STATUS_ID = 276
ONBOARD_STATUS_ID = 390
CAMERA_INFORMATION_ID = 259
MIN_INTERVAL_S = 0.01  # faster requests are clamped: 100 Hz is beyond any GCS display
MAX_INTERVAL_US = 2**31 - 1  # MESSAGE_INTERVAL.interval_us is an int32 (~36 min)
MESSAGE_INTERVAL_ID = 244


class CommandHandlers:
    """MAV_CMD_REQUEST_MESSAGE (and the deprecated REQUEST_CAMERA_INFORMATION),
    SET/GET_MESSAGE_INTERVAL, CAMERA_TRACK_POINT / _RECTANGLE, CAMERA_STOP_TRACKING."""

    cfg: MavlinkConfig
    sensor: Sensor
    intervals_s: dict[int, float]
    _lock: threading.Lock
    _sel: PrimarySelector
    _tracks: list[Track]
    stale_since: float | None  # set while the loop's updates are overdue (_streams)
    _telemetry: TelemetryAssembler
    _host: HostMonitor
    _next_s: dict[str, float]
    _t0: float
    _onboard_status: Callable[[], Any]  # the streams' ONBOARD_COMPUTER_STATUS, with flags

    def _cmd_request_message(self, msg: Any) -> tuple[int, list[Any]]:
        msg_id = int(msg.param1) if msg.command == mavlink.MAV_CMD_REQUEST_MESSAGE \
            else CAMERA_INFORMATION_ID
        if msg_id == CAMERA_INFORMATION_ID:
            info = enc.camera_information(int((time.monotonic() - self._t0) * 1000),
                                          self.sensor.width_px, self.sensor.height_px,
                                          f"event camera {self.sensor.name}",
                                          firmware_version=firmware_version_u32(__version__))
            return mavlink.MAV_RESULT_ACCEPTED, [info]
        with self._lock:  # stale (the streams' check): IDLE, as the periodic ones
            primary = None if self.stale_since is not None else self._sel.primary(self._tracks)
        if msg_id == IMAGE_STATUS_ID:
            return mavlink.MAV_RESULT_ACCEPTED, [enc.tracking_image_status(primary, self._sel)]
        if msg_id == GEO_STATUS_ID:
            tel = self._telemetry.latest()
            return mavlink.MAV_RESULT_ACCEPTED, [
                enc.tracking_geo_status(primary, None if tel is None else tel.enu_m,
                                        self._telemetry.amsl_offset_m)]
        if msg_id == ONBOARD_STATUS_ID:
            # with the health flags, as the periodic one (a GCS asking on connect saw none)
            return mavlink.MAV_RESULT_ACCEPTED, [self._onboard_status()]
        if msg_id == MESSAGE_INTERVAL_ID:
            # common.xml: MESSAGE_INTERVAL answers REQUEST_MESSAGE with param1 = 244 and
            # param2 = the message id, as GET_MESSAGE_INTERVAL does
            return self._interval_of(int(msg.param2))
        return NOT_OURS, []

    def _cmd_set_interval(self, msg: Any) -> tuple[int, list[Any]]:
        msg_id, interval_us = int(msg.param1), float(msg.param2)
        defaults = {IMAGE_STATUS_ID: self.cfg.image_status_interval_s,
                    GEO_STATUS_ID: self.cfg.geo_status_interval_s,
                    ONBOARD_STATUS_ID: self.cfg.onboard_status_period_s}
        if msg_id not in defaults:
            return NOT_OURS, []
        if not math.isfinite(interval_us) or interval_us > MAX_INTERVAL_US:
            # beyond int32 µs MESSAGE_INTERVAL cannot say it back (GET_MESSAGE_INTERVAL
            # failed after such a SET was accepted)
            return mavlink.MAV_RESULT_DENIED, []
        if interval_us < 0:
            period = 0.0
        elif interval_us == 0:
            period = defaults[msg_id]
        else:
            period = max(interval_us * 1e-6, MIN_INTERVAL_S)
        self.intervals_s[msg_id] = period
        self._next_s.pop({IMAGE_STATUS_ID: "image", GEO_STATUS_ID: "geo",
                          ONBOARD_STATUS_ID: "onboard"}[msg_id], None)
        return mavlink.MAV_RESULT_ACCEPTED, []

    def _cmd_get_interval(self, msg: Any) -> tuple[int, list[Any]]:
        return self._interval_of(int(msg.param1))

    def _interval_of(self, msg_id: int) -> tuple[int, list[Any]]:
        if msg_id not in self.intervals_s:
            return NOT_OURS, []
        period = self.intervals_s[msg_id]
        return mavlink.MAV_RESULT_ACCEPTED, [
            mavlink.MAVLink_message_interval_message(msg_id, round(period * 1e6) if period else -1)]

    def _for_another_camera(self, msg: Any, camera_id: float) -> bool:
        """Is a broadcast track command for another camera? Its "Target camera ID": 0 (or
        NaN, unset) all cameras, 7-255 a MAVLink camera's component id, 1-6 a camera the
        autopilot proxies. One addressed to this component is this camera's whatever the id
        (common.xml: the id targets autopilot-attached cameras and cameras in missions)."""
        return (msg.target_component == 0 and math.isfinite(camera_id)
                and round(camera_id) not in (0, self.cfg.component_id))

    def _cmd_track(self, msg: Any) -> tuple[int, list[Any]]:
        p = [float(msg.param1), float(msg.param2), float(msg.param3), float(msg.param4)]
        n = 2 if msg.command == mavlink.MAV_CMD_CAMERA_TRACK_POINT else 4
        # the camera id is param4 of TRACK_POINT, param5 of TRACK_RECTANGLE (COMMAND_INT's x)
        camera_id = p[3] if n == 2 else float(
            msg.x if msg.get_type() == "COMMAND_INT" else msg.param5)
        if self._for_another_camera(msg, camera_id):
            return NOT_OURS, []
        if not all(math.isfinite(v) and 0.0 <= v <= 1.0 for v in p[:n]):
            return mavlink.MAV_RESULT_DENIED, []
        # common.xml: top-left then bottom-right corner, and a radius in 0..1 (NaN: unset);
        # swapped corners are a malformed command, as the ground's own rect_params has it
        if n == 4 and (p[2] < p[0] or p[3] < p[1]):
            return mavlink.MAV_RESULT_DENIED, []
        if n == 2 and math.isfinite(p[2]) and not 0.0 <= p[2] <= 1.0:
            return mavlink.MAV_RESULT_DENIED, []
        with self._lock:
            tracks = self._tracks
            if n == 2:
                picked = self._sel.pick_point(tracks, p[0], p[1], p[2])
            else:
                picked = self._sel.pick_rectangle(tracks, *p)
        if picked is None:
            return mavlink.MAV_RESULT_FAILED, []
        return mavlink.MAV_RESULT_ACCEPTED, [enc.tracking_image_status(picked, self._sel)]

    def _cmd_stop_tracking(self, msg: Any) -> tuple[int, list[Any]]:
        if self._for_another_camera(msg, float(msg.param1)):
            return NOT_OURS, []
        with self._lock:
            self._sel.release()
        return mavlink.MAV_RESULT_ACCEPTED, []


COMMANDS: dict[int, Callable[[Any, Any], tuple[int, list[Any]]]] = {
    mavlink.MAV_CMD_REQUEST_MESSAGE: CommandHandlers._cmd_request_message,
    mavlink.MAV_CMD_REQUEST_CAMERA_INFORMATION: CommandHandlers._cmd_request_message,
    mavlink.MAV_CMD_SET_MESSAGE_INTERVAL: CommandHandlers._cmd_set_interval,
    mavlink.MAV_CMD_GET_MESSAGE_INTERVAL: CommandHandlers._cmd_get_interval,
    mavlink.MAV_CMD_CAMERA_TRACK_POINT: CommandHandlers._cmd_track,
    mavlink.MAV_CMD_CAMERA_TRACK_RECTANGLE: CommandHandlers._cmd_track,
    mavlink.MAV_CMD_CAMERA_STOP_TRACKING: CommandHandlers._cmd_stop_tracking,
    KEEP_IN_VIEW_CMD: GuidanceLink._cmd_keep_in_view,
}
