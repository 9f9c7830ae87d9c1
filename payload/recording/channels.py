"""Every topic, schema and metadata name of the MCAP log, in one place.

``docs/mcap_log.md`` describes each channel. Times: an MCAP message's ``log_time`` is its
stream time in ns (``t_us * 1000``) so that replays are deterministic; ``publish_time`` is the
wall clock in ns when the recorder wrote it. Later stages add JSON channels through
:meth:`payload.recording.writer.McapRecorder.write_json` with their own topic and schema name;
register a JSON schema for them here in ``JSON_SCHEMAS`` (optional, empty schema otherwise).
"""

from __future__ import annotations

import json
from typing import Any

from payload import __version__
from payload.recording._foxglove_schemas import (
    COMPRESSED_IMAGE,
    FOXGLOVE_SCHEMAS,
    IMAGE_ANNOTATIONS,
    LOCATION_FIX,
    RAW_IMAGE,
)

PROFILE = "uas_payload"
LIBRARY = f"uas-event-payload {__version__} recorder"  # the MCAP header's writer

EVENTS_TOPIC = "/events"
EVENTS_SCHEMA = "uas_payload.EventPacket"
EVENTS_ENCODING = "uas_events_v1"
EVENTS_SCHEMA_ENCODING = ""  # a custom binary layout: the schema record carries its text
EVENTS_SCHEMA_TEXT = (
    b"uas_events_v1: little-endian header <4sHHqqqIHH (magic 'UEVB', version, flags, "
    b"t_base_us, t_begin_us, t_end_us, count, width_px, height_px) then dt_us u32[count], "
    b"x u16[count], y u16[count], p bits packbits little[ceil(count/8)]; see docs/mcap_log.md"
)

TRUTH_TOPIC = "/truth"
TRUTH_SCHEMA = "uas_payload.TruthSample"
TELEMETRY_TOPIC = "/telemetry"
TELEMETRY_SCHEMA = "uas_payload.TelemetrySample"
IMU_TOPIC = "/imu"  # the event camera's IMU samples, one record per package that has some
IMU_SCHEMA = "uas_payload.ImuPacket"
STATS_TOPIC = "/stats"
STATS_SCHEMA = "uas_payload.StageStats"

# Foxglove views (``payload.recording.foxglove`` builds their messages)
FRAME_TOPIC = "/camera/events_frame"  # foxglove.CompressedImage (or RawImage)
ANNOTATIONS_TOPIC = "/camera/annotations"  # foxglove.ImageAnnotations, same timestamps
VEHICLE_LOCATION_TOPIC = "/vehicle/location"  # foxglove.LocationFix from /telemetry
TARGETS_LOCATION_TOPIC = "/targets/location"  # foxglove.LocationFix per geolocated track
TRUTH_LOCATION_TOPIC = "/truth/location"  # foxglove.LocationFix per truth target
MAVLINK_IN_TOPIC = "/mavlink/in"  # MAVLink traffic as JSON (McapRecorder.write_json)
MAVLINK_OUT_TOPIC = "/mavlink/out"
CAMERA_FRAME_ID = "event_camera"  # frame_id of images and annotations
COMPRESSED_IMAGE_SCHEMA = COMPRESSED_IMAGE
RAW_IMAGE_SCHEMA = RAW_IMAGE
IMAGE_ANNOTATIONS_SCHEMA = IMAGE_ANNOTATIONS
LOCATION_FIX_SCHEMA = LOCATION_FIX

JSON_ENCODING = "json"
JSON_SCHEMA_ENCODING = "jsonschema"

META_CONFIG = "uas_payload.config"  # {"toml": resolved TOML, "json": resolved JSON}
META_RECORDING = "uas_payload.recording"  # {"info": RecordingInfo JSON, "width_px", "height_px"}
# {"index": "0", "stem": "<stem of the first file>"}: which file of a rotated log this is
META_SEGMENT = "uas_payload.segment"
# {"name", "version", "commit", "modified", "python", "numpy", "numba", "mcap", "host"}
META_SOFTWARE = "uas_payload.software"

_NUM = {"type": "number"}
_INT = {"type": "integer"}
_VEC3 = {"type": "array", "items": _NUM, "minItems": 3, "maxItems": 3}

JSON_SCHEMAS: dict[str, dict[str, Any]] = {
    TRUTH_SCHEMA: {
        "title": TRUTH_SCHEMA,
        "type": "object",
        "properties": {
            "t_us": _INT,
            "targets": {
                "type": "array",
                "items": {
                    "type": "object",
                    "properties": {
                        "target_id": _INT,
                        "kind": {"enum": ["person", "vehicle", "distractor"]},
                        "box_px": {"type": "array", "items": _NUM, "minItems": 4, "maxItems": 4},
                        "world_m": _VEC3,
                        "velocity_mps": {"type": "array", "items": _NUM, "minItems": 2,
                                         "maxItems": 2},
                        "visible": {"type": "boolean"},
                    },
                },
            },
        },
    },
    TELEMETRY_SCHEMA: {
        "title": TELEMETRY_SCHEMA,
        "type": "object",
        "properties": {
            "t_us": _INT, "lat_deg": _NUM, "lon_deg": _NUM, "alt_m": _NUM, "enu_m": _VEC3,
            "velocity_enu_mps": _VEC3, "roll_rad": _NUM, "pitch_rad": _NUM, "yaw_rad": _NUM,
        },
    },
    IMU_SCHEMA: {
        "title": IMU_SCHEMA,
        "description": "consecutive samples of the event camera's IMU, SI units, the IMU's "
                       "own axes; angular_velocity / linear_acceleration are the record's "
                       "means (for plots)",
        "type": "object",
        "properties": {
            "timestamp": {"type": "object", "properties": {"sec": _INT, "nsec": _INT}},
            "t_us": {"type": "array", "items": _INT},
            "accel_mps2": {"type": "array", "items": _VEC3},
            "gyro_rad_s": {"type": "array", "items": _VEC3},
            "temp_c": {"type": "array", "items": {"type": ["number", "null"]}},
            "angular_velocity": {"type": "object",
                                 "properties": {"x": _NUM, "y": _NUM, "z": _NUM}},
            "linear_acceleration": {"type": "object",
                                    "properties": {"x": _NUM, "y": _NUM, "z": _NUM}},
        },
        "required": ["t_us", "accel_mps2", "gyro_rad_s", "temp_c"],
    },
    STATS_SCHEMA: {
        "title": STATS_SCHEMA,
        "type": "object",
        "properties": {
            "t_us": _INT,
            "wall_time_s": _NUM,
            "stages": {
                "type": "array",
                "items": {
                    "type": "object",
                    "properties": {
                        "stage": {"type": "string"}, "batches": _INT, "events_in": _INT,
                        "events_out": _INT, "busy_ns": _INT, "ns_per_event": _NUM,
                        "dropped": {"type": "object"}, "gauges": {"type": "object"},
                    },
                },
            },
        },
    },
}


JSON_SCHEMAS.update(FOXGLOVE_SCHEMAS)


def json_schema_bytes(schema_name: str) -> bytes:
    """The JSON schema text for ``schema_name`` (an open object schema when unknown)."""
    schema = JSON_SCHEMAS.get(schema_name, {"title": schema_name, "type": "object"})
    return json.dumps(schema, sort_keys=True).encode()
