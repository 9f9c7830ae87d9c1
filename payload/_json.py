"""JSON bytes that are valid JSON even when the object holds NaN or infinity (the log's
records and the zenoh messages).

MAVLink uses NaN for "unknown" (the payload's own idle CAMERA_TRACKING_IMAGE_STATUS, and
PX4's ALTITUDE, BATTERY_STATUS, ... fields), and Python's ``json`` writes it as the bare
token ``NaN``, which is not JSON: Foxglove's ``JSON.parse`` and every strict reader refuse
the whole message (demo logs of 2026-12-24 had 29 such ``/mavlink/out`` records). A
non-finite float becomes ``null``, JSON's own "no value", and is counted by the caller.
"""

from __future__ import annotations

import json
import math
from typing import Any

_SEP = (",", ":")


def _finite(obj: Any, count: list[int]) -> Any:
    if isinstance(obj, float):
        if math.isfinite(obj):
            return obj
        count[0] += 1
        return None
    if isinstance(obj, dict):
        return {k: _finite(v, count) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_finite(v, count) for v in obj]
    return obj


def dumps(obj: Any, compact: bool = True) -> tuple[bytes, int]:
    """``(utf-8 JSON, number of non-finite floats written as null)``. Other unserialisable
    input raises as :func:`json.dumps` does (``TypeError``, ``ValueError``)."""
    sep = _SEP if compact else None
    try:
        return json.dumps(obj, separators=sep, allow_nan=False).encode(), 0
    except ValueError as exc:
        count = [0]
        clean = _finite(obj, count)
        if not count[0]:
            raise exc from None
        return json.dumps(clean, separators=sep, allow_nan=False).encode(), count[0]
