"""JSON schemas of the foxglove message types the log uses (``jsonschema`` schema encoding).

Foxglove picks a panel by the schema *name* (``foxglove.CompressedImage`` ...) and reads
fields by name, so the names and field names below must match the published foxglove schemas
(github.com/foxglove/schemas, ``schemas/jsonschema``); the bodies are trimmed to the fields the
payload writes. Times are ``{"sec", "nsec"}`` objects; ``bytes`` fields are base64 strings.
"""

from __future__ import annotations

from typing import Any

COMPRESSED_IMAGE = "foxglove.CompressedImage"
RAW_IMAGE = "foxglove.RawImage"
IMAGE_ANNOTATIONS = "foxglove.ImageAnnotations"
LOCATION_FIX = "foxglove.LocationFix"

_NUM = {"type": "number"}
_STR = {"type": "string"}
_B64 = {"type": "string", "contentEncoding": "base64"}
_U32 = {"type": "integer", "minimum": 0}
_TIME = {
    "title": "time", "type": "object",
    "properties": {"sec": {"type": "integer", "minimum": 0},
                   "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999}},
}
_COLOR = {"title": "foxglove.Color", "type": "object",
          "properties": {"r": _NUM, "g": _NUM, "b": _NUM, "a": _NUM}}
_POINT2 = {"title": "foxglove.Point2", "type": "object", "properties": {"x": _NUM, "y": _NUM}}
_POINTS_TYPE = {  # foxglove.PointsAnnotationType
    "title": "foxglove.PointsAnnotationType",
    "oneOf": [{"title": name, "const": i} for i, name in
              enumerate(("UNKNOWN", "POINTS", "LINE_LOOP", "LINE_STRIP", "LINE_LIST"))],
}


def _obj(title: str, **props: Any) -> dict[str, Any]:
    return {"title": title, "type": "object", "properties": props}


FOXGLOVE_SCHEMAS: dict[str, dict[str, Any]] = {
    COMPRESSED_IMAGE: _obj(COMPRESSED_IMAGE, timestamp=_TIME, frame_id=_STR, data=_B64,
                           format=_STR),
    RAW_IMAGE: _obj(RAW_IMAGE, timestamp=_TIME, frame_id=_STR, width=_U32, height=_U32,
                    encoding=_STR, step=_U32, data=_B64),
    IMAGE_ANNOTATIONS: _obj(
        IMAGE_ANNOTATIONS,
        circles={"type": "array", "items": _obj(
            "foxglove.CircleAnnotation", timestamp=_TIME, position=_POINT2, diameter=_NUM,
            thickness=_NUM, fill_color=_COLOR, outline_color=_COLOR)},
        points={"type": "array", "items": _obj(
            "foxglove.PointsAnnotation", timestamp=_TIME, type=_POINTS_TYPE,
            points={"type": "array", "items": _POINT2}, outline_color=_COLOR,
            outline_colors={"type": "array", "items": _COLOR}, fill_color=_COLOR,
            thickness=_NUM)},
        labels={"type": "array", "items": _obj(
            "foxglove.TextAnnotation", timestamp=_TIME, position=_POINT2, text=_STR,
            font_size=_NUM, text_color=_COLOR, background_color=_COLOR)},
    ),
    LOCATION_FIX: _obj(
        LOCATION_FIX, timestamp=_TIME, frame_id=_STR, latitude=_NUM, longitude=_NUM,
        altitude=_NUM,
        position_covariance={"type": "array", "items": _NUM, "minItems": 9, "maxItems": 9},
        position_covariance_type={
            "title": "foxglove.PositionCovarianceType",
            "oneOf": [{"title": name, "const": i} for i, name in
                      enumerate(("UNKNOWN", "APPROXIMATED", "DIAGONAL_KNOWN", "KNOWN"))]},
    ),
}
