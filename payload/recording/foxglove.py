"""Foxglove messages of the log: event frames, image annotations, map positions.

Pure builders: each returns the JSON-able dict of one foxglove message (schemas in
``_foxglove_schemas``), so they are testable without a recorder and reusable by publishers.
Times: the ``timestamp`` of every message is its stream time (``t_us`` split into
``{"sec", "nsec"}``), the same clock as the MCAP ``log_time``. Foxglove's Image panel draws
an ``ImageAnnotations`` message on the image with the *same* timestamp, so give a frame and its
annotations the same ``t_us``. Image coordinates: pixels, origin at the top-left corner of the
top-left pixel (the payload's box convention, so boxes need no offset).
"""

from __future__ import annotations

import base64
import math
from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np

from payload.geodesy import enu_to_latlon
from payload.records import TargetKind, TruthSample

R95_PER_SIGMA = 2.4477  # radius holding 95 % of an isotropic 2D Gaussian, in sigmas

LINE_LOOP = 2  # foxglove.PointsAnnotationType
COV_UNKNOWN = 0  # foxglove.PositionCovarianceType
COV_APPROXIMATED = 1

Color = dict[str, float]


def rgba(r: float, g: float, b: float, a: float = 1.0) -> Color:
    return {"r": r, "g": g, "b": b, "a": a}


DETECTION_COLOR = rgba(1.0, 0.85, 0.0)  # yellow: raw detections
TRACK_COLORS = {  # by Track.status value; deleted tracks are not drawn
    "confirmed": rgba(0.1, 0.9, 0.2),
    "coasting": rgba(1.0, 0.5, 0.0),
    "tentative": rgba(0.6, 0.6, 0.6, 0.8),
}
TRUTH_COLOR = rgba(1.0, 0.2, 1.0)  # magenta: ground truth
TEXT_COLOR = rgba(1.0, 1.0, 1.0)
TEXT_BACKGROUND = rgba(0.0, 0.0, 0.0, 0.6)


def fox_time(t_us: int) -> dict[str, int]:
    """Stream time (µs) as a foxglove ``time``; negative times clamp to 0 like log_time."""
    t = max(int(t_us), 0)
    return {"sec": t // 1_000_000, "nsec": (t % 1_000_000) * 1000}


def compressed_image(t_us: int, data: bytes, fmt: str, frame_id: str) -> dict[str, Any]:
    """``foxglove.CompressedImage``; ``fmt`` is ``jpeg`` / ``png`` / ``webp``."""
    return {"timestamp": fox_time(t_us), "frame_id": frame_id,
            "data": base64.b64encode(data).decode("ascii"), "format": fmt}


def raw_image(t_us: int, image: np.ndarray, frame_id: str) -> dict[str, Any]:
    """``foxglove.RawImage`` of a uint8 ``(H, W, 3)`` RGB (``rgb8``) or ``(H, W)`` (``mono8``)
    array."""
    img = np.ascontiguousarray(check_image(image))
    h, w = img.shape[:2]
    channels = 1 if img.ndim == 2 else 3
    return {"timestamp": fox_time(t_us), "frame_id": frame_id, "width": w, "height": h,
            "encoding": "mono8" if channels == 1 else "rgb8", "step": w * channels,
            "data": base64.b64encode(img.tobytes()).decode("ascii")}


def check_image(image: np.ndarray) -> np.ndarray:
    """The image if it is uint8 ``(H, W)`` or ``(H, W, 3)``; ``ValueError`` naming the shape."""
    if image.dtype != np.uint8 or not (image.ndim == 2 or (image.ndim == 3 and
                                                           image.shape[2] == 3)):
        raise ValueError(f"event frame must be uint8 (H, W) or (H, W, 3) RGB, got "
                         f"{image.dtype} {image.shape}")
    return image


def encode_image(image: np.ndarray, fmt: str, jpeg_quality: int) -> bytes:
    """JPEG or PNG bytes of an RGB / mono uint8 array (OpenCV, imported on first use)."""
    import cv2

    img = check_image(image)
    if img.ndim == 3:
        img = cv2.cvtColor(img, cv2.COLOR_RGB2BGR)  # OpenCV writes BGR order
    params = [cv2.IMWRITE_JPEG_QUALITY, int(jpeg_quality)] if fmt == "jpeg" else []
    ok, buf = cv2.imencode(".jpg" if fmt == "jpeg" else ".png", img, params)
    if not ok:
        raise ValueError(f"OpenCV could not encode a {img.shape} frame as {fmt}")
    return bytes(buf)


def image_format(data: bytes) -> str:
    """``jpeg`` / ``png`` / ``webp`` from the magic bytes of compressed image data."""
    if data[:3] == b"\xff\xd8\xff":
        return "jpeg"
    if data[:8] == b"\x89PNG\r\n\x1a\n":
        return "png"
    if data[:4] == b"RIFF" and data[8:12] == b"WEBP":
        return "webp"
    raise ValueError(f"frame bytes are not JPEG, PNG or WebP (starts {data[:8]!r})")


def box_outline(t_us: int, box_px: Iterable[float], color: Color,
                thickness_px: float = 1.0) -> dict[str, Any]:
    """A ``foxglove.PointsAnnotation`` closed loop around ``(x0, y0, x1, y1)``."""
    x0, y0, x1, y1 = (float(v) for v in box_px)
    pts = [{"x": x0, "y": y0}, {"x": x1, "y": y0}, {"x": x1, "y": y1}, {"x": x0, "y": y1}]
    return {"timestamp": fox_time(t_us), "type": LINE_LOOP, "points": pts,
            "outline_color": color, "outline_colors": [], "fill_color": rgba(0, 0, 0, 0),
            "thickness": thickness_px}


def text_label(t_us: int, x_px: float, y_px: float, text: str,
               font_size_px: float = 10.0) -> dict[str, Any]:
    """A ``foxglove.TextAnnotation`` whose top-left corner is at ``(x, y)``."""
    return {"timestamp": fox_time(t_us), "position": {"x": float(x_px), "y": float(y_px)},
            "text": text, "font_size": font_size_px, "text_color": TEXT_COLOR,
            "background_color": TEXT_BACKGROUND}


def as_json(obj: Any) -> Mapping[str, Any]:
    """A contract object (``Detection``, ``Track``, ``TruthSample``) or its ``to_json`` dict."""
    to_json = getattr(obj, "to_json", None)
    return to_json() if callable(to_json) else obj  # type: ignore[no-any-return]


def image_annotations(t_us: int, detections: Iterable[Any] = (), tracks: Iterable[Any] = (),
                      truth: Any = None, scale_xy: tuple[float, float] = (1.0, 1.0)
                      ) -> dict[str, Any]:
    """``foxglove.ImageAnnotations``: detection boxes (yellow), track boxes coloured by status
    with ``T<id>`` labels (deleted tracks left out), visible ground-truth boxes (magenta) with
    ``GT<id>`` labels. Each item may be the contract object or its ``to_json()`` dict;
    ``truth`` may also be a sequence of samples (the newest, last one is drawn).
    ``scale_xy``: image pixels per sensor pixel in x and y, for an image drawn smaller than
    the sensor (the event frame's operator view of a 1280 px sensor is 640 px wide): boxes
    are in sensor pixels, and Foxglove draws annotations in the image's own pixels."""
    if isinstance(truth, list | tuple):
        truth = truth[-1] if truth else None
    sx, sy = (float(v) for v in scale_xy)

    def scaled(box: Iterable[float]) -> tuple[float, float, float, float]:
        x0, y0, x1, y1 = (float(v) for v in box)
        return x0 * sx, y0 * sy, x1 * sx, y1 * sy

    points: list[dict[str, Any]] = []
    labels: list[dict[str, Any]] = []
    for d in detections:
        points.append(box_outline(t_us, scaled(as_json(d)["box_px"]), DETECTION_COLOR))
    for tr in tracks:
        j = as_json(tr)
        color = TRACK_COLORS.get(str(j["status"]))
        if color is None:
            continue
        box = scaled(j["box_px"])
        points.append(box_outline(t_us, box, color, 2.0))
        labels.append(text_label(t_us, box[0], max(float(box[1]) - 11.0, 0.0),
                                 f"T{j['track_id']}"))
    if truth is not None:
        for tg in as_json(truth)["targets"]:
            if not tg["visible"] or tg["kind"] == TargetKind.DISTRACTOR.value:
                continue
            box = scaled(tg["box_px"])
            points.append(box_outline(t_us, box, TRUTH_COLOR))
            labels.append(text_label(t_us, box[0], float(box[3]) + 1.0, f"GT{tg['target_id']}"))
    return {"circles": [], "points": points, "labels": labels}


def location_fix(t_us: int, lat_deg: float, lon_deg: float, alt_m: float,
                 horizontal_accuracy_m: float | None = None,
                 frame_id: str = "") -> dict[str, Any]:
    """``foxglove.LocationFix``. ``horizontal_accuracy_m`` is a 95 % radius (the ``GeoFix``
    convention); it becomes an approximated diagonal ENU covariance (vertical as horizontal).
    None or NaN gives covariance type UNKNOWN."""
    acc = horizontal_accuracy_m
    if acc is None or not math.isfinite(acc) or acc < 0:
        cov, kind = [0.0] * 9, COV_UNKNOWN
    else:
        var = (acc / R95_PER_SIGMA) ** 2
        cov, kind = [var, 0.0, 0.0, 0.0, var, 0.0, 0.0, 0.0, var], COV_APPROXIMATED
    return {"timestamp": fox_time(t_us), "frame_id": frame_id, "latitude": float(lat_deg),
            "longitude": float(lon_deg), "altitude": float(alt_m), "position_covariance": cov,
            "position_covariance_type": kind}



def truth_fixes(sample: TruthSample, lat0_deg: float, lon0_deg: float) -> list[dict[str, Any]]:
    """One ``LocationFix`` per non-distractor truth target (``frame_id`` = ``truth_<id>``),
    from its ENU position relative to the recording origin."""
    out = []
    for tg in sample.targets:
        if tg.kind is TargetKind.DISTRACTOR:
            continue
        lat, lon = enu_to_latlon(tg.world_m[0], tg.world_m[1], lat0_deg, lon0_deg)
        out.append(location_fix(sample.t_us, lat, lon, tg.world_m[2], 0.0,
                                f"truth_{tg.target_id}"))
    return out
