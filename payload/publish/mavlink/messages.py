"""Pure encoders: payload records -> pymavlink message objects (MAVLink 2, common.xml).

Nothing here touches a socket, so each encoder is tested on its own. Units follow MAVLink:
lat/lon in degE7, altitudes in mm (ADSB) or m (tracking status), velocities in m/s
(tracking status) or cm/s (ADSB), image coordinates normalised 0..1 from the top left.
"""

from __future__ import annotations

import math
import time
from typing import Any

from payload.alerts import Alert
from payload.publish import track_records as tr
from payload.publish.mavlink._mav import mavlink
from payload.publish.mavlink.selection import PickMode, PrimarySelector
from payload.publish.mavlink.sysinfo import (
    INT8_UNUSED,
    MAX_CORES,
    UINT8_UNUSED,
    UINT32_UNUSED,
    HostStatus,
)
from payload.track import GeoFix, Track, TrackStatus

STATUSTEXT_CHUNK = 50  # bytes of text in one STATUSTEXT
MAX_CHUNKS = 6  # 300 characters: longer texts are truncated (and counted) rather than flood
CAMERA_TRACKING_FLAGS = (mavlink.CAMERA_CAP_FLAGS_HAS_TRACKING_POINT
                         | mavlink.CAMERA_CAP_FLAGS_HAS_TRACKING_RECTANGLE
                         | mavlink.CAMERA_CAP_FLAGS_HAS_TRACKING_GEO_STATUS)
NAN = float("nan")
# ONBOARD_COMPUTER_STATUS.type: "6-9: Payload computers"; 0 is the vehicle's primary mission
# computer, which this is not (a vehicle with one would have shown two)
ONBOARD_TYPE_PAYLOAD = 6


def _fixed_bytes(text: str, n: int) -> list[int]:
    raw = text.encode("ascii", "replace")[:n]
    return list(raw) + [0] * (n - len(raw))


def camera_information(time_boot_ms: int, width_px: int, height_px: int, model: str,
                       vendor: str = "uas-event-payload", firmware_version: int = 0,
                       focal_length_mm: float = NAN, sensor_w_mm: float = NAN,
                       sensor_h_mm: float = NAN) -> Any:
    """CAMERA_INFORMATION (259) announcing tracking by point, rectangle and geo status."""
    return mavlink.MAVLink_camera_information_message(
        time_boot_ms & 0xFFFFFFFF, _fixed_bytes(vendor, 32), _fixed_bytes(model, 32),
        firmware_version, focal_length_mm, sensor_w_mm, sensor_h_mm, width_px, height_px,
        0, CAMERA_TRACKING_FLAGS, 0, b"", 0, 0)


def tracking_image_status(primary: Track | None, sel: PrimarySelector) -> Any:
    """CAMERA_TRACKING_IMAGE_STATUS (275) of the primary track; IDLE with NaN when none."""
    if primary is None:
        return mavlink.MAVLink_camera_tracking_image_status_message(
            mavlink.CAMERA_TRACKING_STATUS_FLAGS_IDLE, mavlink.CAMERA_TRACKING_MODE_NONE,
            0, NAN, NAN, NAN, NAN, NAN, NAN, NAN, 0)
    # the tracker keeps a track up to its exit margin outside the image: the point is held
    # on the edge, as the box is, within common.xml's 0..1
    cx, cy = (min(max(v, 0.0), 1.0) for v in sel.normalised_centre(primary))
    x0, y0, x1, y1 = sel.normalised_box(primary)
    status = mavlink.CAMERA_TRACKING_STATUS_FLAGS_ACTIVE
    if primary.status is TrackStatus.COASTING:
        status |= mavlink.CAMERA_TRACKING_STATUS_FLAGS_COASTING
    mode = (mavlink.CAMERA_TRACKING_MODE_POINT if sel.mode is PickMode.POINT
            else mavlink.CAMERA_TRACKING_MODE_RECTANGLE)
    radius = max(x1 - x0, (y1 - y0) * sel.height_px / sel.width_px) / 2
    return mavlink.MAVLink_camera_tracking_image_status_message(
        status, mode, mavlink.CAMERA_TRACKING_TARGET_DATA_IN_STATUS,
        cx, cy, radius, x0, y0, x1, y1, 0)


def _usable(geo: GeoFix | None) -> GeoFix | None:
    """``geo`` if its latitude and longitude are finite, else None (no fix): a NaN or an
    infinity cannot be sent as MAVLink's degE7 integers."""
    if geo is None or not (math.isfinite(geo.lat_deg) and math.isfinite(geo.lon_deg)):
        return None
    return geo


def tracking_geo_status(primary: Track | None, vehicle_enu_m: tuple[float, float, float] | None,
                        amsl_offset_m: float = 0.0) -> Any:
    """CAMERA_TRACKING_GEO_STATUS (276): lat/lon/alt, accuracy, NED velocity, distance.

    ``vehicle_enu_m`` (the vehicle's local ENU position) gives the distance when the track's
    fix has ENU coordinates; otherwise ``dist`` is NaN. ``alt`` is AMSL, as common.xml
    defines it: the fix's height above home plus ``amsl_offset_m`` (the autopilot's
    GLOBAL_POSITION_INT ``alt - relative_alt``; 0 until it reported one), as ADSB_VEHICLE.
    """
    geo = None if primary is None else _usable(primary.geo)
    if geo is None:
        return mavlink.MAVLink_camera_tracking_geo_status_message(
            mavlink.CAMERA_TRACKING_STATUS_FLAGS_IDLE, 0, 0, NAN, NAN, NAN, NAN, NAN, NAN,
            NAN, NAN, NAN, NAN, 0)
    dist = NAN
    if vehicle_enu_m is not None and math.isfinite(geo.east_m) and math.isfinite(geo.north_m):
        dist = math.hypot(geo.east_m - vehicle_enu_m[0], geo.north_m - vehicle_enu_m[1],
                          geo.alt_m - vehicle_enu_m[2])
    speed = math.hypot(geo.velocity_east_mps, geo.velocity_north_mps)
    hdg = math.atan2(geo.velocity_east_mps, geo.velocity_north_mps) % (2 * math.pi)
    return mavlink.MAVLink_camera_tracking_geo_status_message(
        mavlink.CAMERA_TRACKING_STATUS_FLAGS_ACTIVE, round(geo.lat_deg * 1e7),
        round(geo.lon_deg * 1e7), geo.alt_m + amsl_offset_m, geo.horizontal_accuracy_m, NAN,
        geo.velocity_north_mps, geo.velocity_east_mps, 0.0, NAN, dist,
        hdg if speed > 0.1 else NAN, NAN, 0)


def statustext_chunks(alert: Alert, chunk_id: int) -> tuple[list[Any], bool]:
    """STATUSTEXT messages for one alert (:func:`text_chunks` of its text and severity)."""
    return text_chunks(alert.text, int(alert.severity), chunk_id)


def text_chunks(text: str, severity: int, chunk_id: int) -> tuple[list[Any], bool]:
    """STATUSTEXT messages for one text, and whether the text had to be truncated.

    A text of at most 50 bytes goes in one message with ``id = 0`` (emit at once). Longer
    texts share ``id = chunk_id`` (non-zero) with ``chunk_seq`` 0, 1, ...; the last chunk is
    shorter than 50 bytes (an empty one is added when the length is a multiple of 50) so
    receivers know the text is complete.
    """
    raw = text.encode("ascii", "replace")
    truncated = len(raw) > STATUSTEXT_CHUNK * MAX_CHUNKS - 1
    if truncated:
        raw = raw[:STATUSTEXT_CHUNK * MAX_CHUNKS - 4] + b"..."
    sev = severity
    if len(raw) <= STATUSTEXT_CHUNK:
        return [mavlink.MAVLink_statustext_message(sev, raw, 0, 0)], truncated
    if not 0 < chunk_id < 65536:
        raise ValueError(f"chunk_id must be in 1..65535, got {chunk_id}")
    parts = [raw[i:i + STATUSTEXT_CHUNK] for i in range(0, len(raw), STATUSTEXT_CHUNK)]
    if len(parts[-1]) == STATUSTEXT_CHUNK:
        parts.append(b"")
    return [mavlink.MAVLink_statustext_message(sev, p, chunk_id, i)
            for i, p in enumerate(parts)], truncated


def onboard_computer_status(st: HostStatus, status_flags: int = 0) -> Any:
    """ONBOARD_COMPUTER_STATUS (390) from a :class:`HostStatus` reading."""
    def pad(vals: list[int], n: int, fill: int) -> list[int]:
        return (vals + [fill] * n)[:n]

    return mavlink.MAVLink_onboard_computer_status_message(
        int(time.time() * 1e6), st.uptime_ms & 0xFFFFFFFF, ONBOARD_TYPE_PAYLOAD,
        pad(st.cpu_cores_pct, MAX_CORES, UINT8_UNUSED),
        pad([st.cpu_combined_pct], 10, UINT8_UNUSED),
        [UINT8_UNUSED] * 4, [UINT8_UNUSED] * 10,
        st.temperature_board_c, pad(st.temperature_cores_c, 8, INT8_UNUSED),
        [0x7FFF] * 4, st.ram_used_mib, st.ram_total_mib,
        pad([0 if st.storage_total_mib != UINT32_UNUSED else UINT32_UNUSED], 4, UINT32_UNUSED),
        pad([st.storage_used_mib], 4, UINT32_UNUSED),
        pad([st.storage_total_mib], 4, UINT32_UNUSED),
        [UINT32_UNUSED] * 6, [UINT32_UNUSED] * 6, [UINT32_UNUSED] * 6, [UINT32_UNUSED] * 6,
        [UINT32_UNUSED] * 6, status_flags)


ADSB_FLAGS = (mavlink.ADSB_FLAGS_VALID_COORDS | mavlink.ADSB_FLAGS_VALID_ALTITUDE
              | mavlink.ADSB_FLAGS_VALID_HEADING | mavlink.ADSB_FLAGS_VALID_VELOCITY
              | mavlink.ADSB_FLAGS_VALID_CALLSIGN | mavlink.ADSB_FLAGS_SIMULATED)


def adsb_vehicle(track: Track, icao_base: int, amsl_offset_m: float) -> Any | None:
    """ADSB_VEHICLE (246) for a geolocated track, flagged SIMULATED, emitter UAV.

    ``amsl_offset_m`` converts the fix's altitude (telemetry datum: height above home) to
    the geometric altitude ADS-B carries. None when the track has no fix.
    """
    geo = _usable(track.geo)
    if geo is None:
        return None
    speed = math.hypot(geo.velocity_east_mps, geo.velocity_north_mps)
    flags = ADSB_FLAGS
    if math.isfinite(speed):
        hdg_cdeg = round(math.degrees(math.atan2(geo.velocity_east_mps,
                                                 geo.velocity_north_mps)) % 360 * 100) % 36000
        speed_cms = min(round(speed * 100), 65535)
    else:  # no ground velocity yet: say so rather than send a made-up one
        hdg_cdeg, speed_cms = 0, 0
        flags &= ~(mavlink.ADSB_FLAGS_VALID_HEADING | mavlink.ADSB_FLAGS_VALID_VELOCITY)
    return mavlink.MAVLink_adsb_vehicle_message(
        (icao_base + track.track_id % 256) & 0xFFFFFF, round(geo.lat_deg * 1e7),
        round(geo.lon_deg * 1e7), mavlink.ADSB_ALTITUDE_TYPE_GEOMETRIC,
        round((geo.alt_m + amsl_offset_m) * 1000), hdg_cdeg, speed_cms,
        0, f"EVT{track.track_id % 100000:05d}".encode(), mavlink.ADSB_EMITTER_TYPE_UAV, 0,
        flags, 0)


class TokenBucket:
    """``rate_hz`` tokens per second up to ``burst``; ``take()`` is False when empty."""

    def __init__(self, rate_hz: float, burst: int, now_s: float) -> None:
        self.rate_hz = rate_hz
        self.burst = float(burst)
        self.tokens = float(burst)
        self._t = now_s

    def take(self, now_s: float, n: float = 1.0) -> bool:
        self.tokens = min(self.burst, self.tokens + (now_s - self._t) * self.rate_hz)
        self._t = now_s
        if self.tokens >= n:
            self.tokens -= n
            return True
        return False

    def wait_s(self, now_s: float, n: float = 1.0) -> float:
        """Seconds from ``now_s`` until ``take(n)`` can succeed (0 when it can now)."""
        tokens = min(self.burst, self.tokens + (now_s - self._t) * self.rate_hz)
        return max(0.0, (n - tokens) / self.rate_hz)


def track_list_tunnels(tracks: list[Track], primary_id: int | None, sel: PrimarySelector,
                       list_seq: int, payload_type: int, max_tracks: int,
                       alerts_done: int = 0) -> tuple[list[Any], int]:
    """TUNNEL (385) messages carrying the reported tracks (confirmed, coasting), oldest
    first, and how many were left out beyond ``max_tracks``. Format: ``track_records``."""
    live = sorted((t for t in tracks if t.is_reported), key=lambda t: (-t.age_us, t.track_id))
    omitted = max(0, len(live) - max_tracks)
    recs = []
    for t in live[:max_tracks]:
        cx, cy = sel.normalised_centre(t)
        x0, y0, x1, y1 = sel.normalised_box(t)
        geo = _usable(t.geo)
        recs.append(tr.TrackRecord(
            t.track_id, t.status.value, cx, cy, x1 - x0, y1 - y0, t.age_us // 1000,
            None if geo is None else geo.lat_deg, None if geo is None else geo.lon_deg,
            t.track_id == primary_id))
    msgs = []
    for payload in tr.pack_list(recs, list_seq, alerts_done):
        padded = list(payload) + [0] * (tr.TUNNEL_PAYLOAD_BYTES - len(payload))
        msgs.append(mavlink.MAVLink_tunnel_message(0, 0, payload_type, len(payload), padded))
    return msgs, omitted
