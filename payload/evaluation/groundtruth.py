"""Ground truth for recorded flights: box annotations (CSV / JSON / Prophesee ``_bbox.npy``)
to the project's :class:`~payload.records.TruthSample` list and ``<file>.truth.json`` sidecar.

The formats are documented in ``docs/evaluation/ground_truth.md``. In short:

CSV (one row per target per annotated instant; ``#`` lines are comments, ``# key=value``
lines before the header set ``lighting`` / ``motion``)::

    t_us,target_id,x0,y0,x1,y1[,kind][,visible][,east_m][,north_m]

A row with ``target_id`` -1 (or empty) marks an instant that was annotated and held nobody,
so that scoring can count true negatives. Boxes are pixels, ``x1``/``y1`` exclusive.

JSON::

    {"schema": "uas_payload.annotations", "version": 1, "lighting": "night", "motion": "hover",
     "samples": [{"t_us": 0, "targets": [{"target_id": 1, "box_px": [x0, y0, x1, y1],
                                          "kind": "person", "visible": true}]}]}

The project's own sidecar (``uas_payload.truth``) is accepted as well. World positions are
unknown for hand annotations unless given: they are NaN, and the metre errors skip them.
"""

from __future__ import annotations

import csv
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from payload.errors import CorruptFileError, SourceError
from payload.records import (
    Lighting,
    MotionLevel,
    RecordingInfo,
    TargetKind,
    TargetTruth,
    TruthSample,
)
from payload.sources import sidecar

ANNOTATION_SCHEMA = "uas_payload.annotations"
ANNOTATION_VERSION = 1
_REQUIRED = ("t_us", "target_id", "x0", "y0", "x1", "y1")
_TRUE = {"1", "true", "yes", "y", "t"}
_FALSE = {"0", "false", "no", "n", "f"}
# Prophesee automotive datasets (Gen1 / 1 Mpx): class ids 0 pedestrian, 1 two-wheeler, 2 car
# Prophesee's two class lists: the 1 Mpx dataset's (pedestrian, two-wheeler, car, truck, bus,
# traffic sign, traffic light; its arrays carry ``class_confidence``) and Gen1's (car,
# pedestrian; ``confidence``). Signs and lights stand still: not intruders, left out.
_PROPHESEE_1MPX_KIND = {0: TargetKind.PERSON, 1: TargetKind.VEHICLE, 2: TargetKind.VEHICLE,
                        3: TargetKind.VEHICLE, 4: TargetKind.VEHICLE}
_PROPHESEE_1MPX_STATIC = (5, 6)
_PROPHESEE_GEN1_KIND = {0: TargetKind.VEHICLE, 1: TargetKind.PERSON}


@dataclass
class Annotations:
    """Truth of a recorded flight, plus what the file says about the recording."""

    samples: list[TruthSample]
    lighting: Lighting = Lighting.UNKNOWN
    motion: MotionLevel = MotionLevel.UNKNOWN
    source: str = ""
    notes: list[str] = field(default_factory=list)


def _target(tid: int, kind: TargetKind, box: tuple[float, float, float, float], visible: bool,
            east_m: float = math.nan, north_m: float = math.nan) -> TargetTruth:
    return TargetTruth(tid, kind, box, (east_m, north_m, 0.0), (0.0, 0.0), visible)


def _group(rows: list[tuple[int, TargetTruth | None]]) -> list[TruthSample]:
    by_t: dict[int, list[TargetTruth]] = {}
    for t_us, tt in rows:
        lst = by_t.setdefault(t_us, [])
        if tt is not None:
            lst.append(tt)
    return [TruthSample(t, tuple(by_t[t])) for t in sorted(by_t)]


def _check_box(path: str, where: int, unit: str, box: tuple[float, float, float, float]) -> None:
    if not all(math.isfinite(v) for v in box):
        raise CorruptFileError(path, where, f"box {box} is not finite", unit)
    if box[2] < box[0] or box[3] < box[1]:
        raise CorruptFileError(path, where, f"box {box} has x1 < x0 or y1 < y0", unit)


def _read_text(path: str | Path) -> str:
    """The file as text (UTF-8, with or without the BOM spreadsheets write); other bytes are a
    ``CorruptFileError`` naming the file and byte, not a bare ``UnicodeDecodeError``."""
    try:
        return Path(path).read_text(encoding="utf-8-sig")
    except UnicodeDecodeError as exc:
        raise CorruptFileError(str(path), exc.start, f"not UTF-8 text ({exc.reason})") from None


def _json_flag(value: Any) -> bool:
    """A JSON ``visible``: true / false (or 1 / 0); anything else (the string "false"
    too, which ``bool()`` reads as True) is an error."""
    if isinstance(value, bool):
        return value
    if isinstance(value, int) and value in (0, 1):
        return bool(value)
    raise ValueError(f"'visible': {value!r} is not a boolean")


def _flag(path: str, line: int, text: str, name: str) -> bool:
    v = text.strip().lower()
    if v in _TRUE or v == "":
        return True  # an annotated box is visible unless the file says otherwise
    if v in _FALSE:
        return False
    raise CorruptFileError(path, line, f"column {name!r}: {text!r} is not a boolean", "line")


def read_csv(path: str | Path) -> Annotations:
    """Read the CSV layout of the module docstring; errors name the file and line."""
    p = str(path)
    ann = Annotations([], source=p)
    lines = _read_text(path).splitlines()
    body: list[tuple[int, str]] = []
    for i, line in enumerate(lines, start=1):
        s = line.strip()
        if not s:
            continue
        if s.startswith("#"):
            key, eq, val = s[1:].partition("=")
            if eq and not body:
                _set_meta(ann, p, i, key.strip(), val.strip())
            continue
        body.append((i, line))
    if not body:
        raise CorruptFileError(p, 1, "no header line (t_us,target_id,x0,y0,x1,y1,...)", "line")
    reader = csv.reader([b for _, b in body])
    header = [h.strip().lower() for h in next(reader)]
    missing = [c for c in _REQUIRED if c not in header]
    if missing:
        raise CorruptFileError(p, body[0][0], f"header lacks column(s) {missing}; got {header}",
                               "line")
    col = {name: k for k, name in enumerate(header)}
    rows: list[tuple[int, TargetTruth | None]] = []
    first_row: dict[tuple[int, int], int] = {}  # (t_us, target_id) -> line
    for (line_no, _), rec in zip(body[1:], reader, strict=True):
        if len(rec) < len(_REQUIRED):
            raise CorruptFileError(p, line_no, f"{len(rec)} fields, need at least "
                                   f"{len(_REQUIRED)}", "line")

        def get(name: str, default: str = "", rec: list[str] = rec) -> str:
            k = col.get(name)
            return rec[k].strip() if k is not None and k < len(rec) else default

        try:
            t_us = int(get("t_us"))
            tid_s = get("target_id")
            tid = int(tid_s) if tid_s else -1
            if tid < 0:
                rows.append((t_us, None))
                continue
            box = (float(get("x0")), float(get("y0")), float(get("x1")), float(get("y1")))
            east = float(get("east_m", "nan") or "nan")
            north = float(get("north_m", "nan") or "nan")
        except ValueError as exc:
            raise CorruptFileError(p, line_no, f"bad number: {exc}", "line") from None
        _check_box(p, line_no, "line", box)
        kind_s = get("kind", "person").lower() or "person"
        try:
            kind = TargetKind(kind_s)
        except ValueError:
            raise CorruptFileError(p, line_no, f"kind {kind_s!r} is not one of "
                                   f"{[k.value for k in TargetKind]}", "line") from None
        visible = _flag(p, line_no, get("visible"), "visible")
        _check_once(p, line_no, "line", first_row, t_us, tid)
        rows.append((t_us, _target(tid, kind, box, visible, east, north)))
    ann.samples = _group(rows)
    return ann


def _check_once(path: str, where: int, unit: str, first: dict[tuple[int, int], int], t_us: int,
                tid: int) -> None:
    """One box per target per instant: a repeated row made two truth boxes of one id, which
    py-motmetrics counts as two objects (MOTA halved, IDF1 above 1)."""
    prev = first.get((t_us, tid))
    if prev is not None:
        raise CorruptFileError(path, where, f"target {tid} annotated twice at t_us {t_us} "
                               f"(also at {unit} {prev})", unit)
    first[(t_us, tid)] = where


def _set_meta(ann: Annotations, path: str, where: int, key: str, val: str) -> None:
    try:
        if key == "lighting":
            ann.lighting = Lighting(val)
        elif key == "motion":
            ann.motion = MotionLevel(val)
        else:
            ann.notes.append(f"{key}={val}")
    except ValueError:
        raise CorruptFileError(path, where, f"{key}={val!r} is not a known value", "line") from None


def read_json(path: str | Path) -> Annotations:
    """Read the JSON layout (or a project sidecar); errors name the file and sample index."""
    p = str(path)
    try:
        doc: Any = json.loads(_read_text(path))
    except json.JSONDecodeError as exc:
        raise CorruptFileError(p, exc.pos, f"invalid JSON: {exc.msg}", "char") from None
    if not isinstance(doc, dict):
        raise CorruptFileError(p, 0, "top level is not a JSON object", "char")
    if doc.get("schema") == sidecar.SCHEMA:
        info, truth, _ = sidecar.read_sidecar(path)
        return Annotations(truth, info.lighting, info.motion, p)
    if doc.get("schema") != ANNOTATION_SCHEMA or doc.get("version") not in (
            ANNOTATION_VERSION, str(ANNOTATION_VERSION)):
        raise SourceError(f"{p}: not a {ANNOTATION_SCHEMA} v{ANNOTATION_VERSION} file (schema="
                          f"{doc.get('schema')!r}, version={doc.get('version')!r})")
    ann = Annotations([], source=p)
    for key in ("lighting", "motion"):
        if key in doc:
            _set_meta(ann, p, 0, key, str(doc[key]))
    rows: list[tuple[int, TargetTruth | None]] = []
    first_sample: dict[tuple[int, int], int] = {}  # (t_us, target_id) -> sample
    for i, s in enumerate(doc.get("samples", [])):
        try:
            t_us = int(s["t_us"])
            rows.append((t_us, None))
            for t in s.get("targets", []):
                box = tuple(float(v) for v in t["box_px"])
                if len(box) != 4:
                    raise ValueError(f"box_px needs 4 values, got {t['box_px']}")
                _check_box(p, i, "sample", box)  # type: ignore[arg-type]
                world = t.get("world_m") or (math.nan, math.nan, 0.0)
                tid = int(t["target_id"])
                _check_once(p, i, "sample", first_sample, t_us, tid)
                rows.append((t_us, _target(tid, TargetKind(t.get("kind", "person")),
                                           box, _json_flag(t.get("visible", True)),  # type: ignore[arg-type]
                                           float(world[0]), float(world[1]))))
        except (KeyError, TypeError, ValueError) as exc:
            raise CorruptFileError(p, i, f"bad sample: {type(exc).__name__}: {exc}",
                                   "sample") from None
    ann.samples = _group(rows)
    return ann


def read_prophesee_npy(path: str | Path, period_us: int = 0) -> Annotations:
    """Prophesee automotive boxes (``*_bbox.npy``: ts, x, y, w, h, class_id, track_id, ...).

    :param period_us: unused boxes-only instants are not marked; the dataset annotates at a
        fixed rate (Gen1 20 Hz, 1 Mpx 60 Hz), so every annotated instant is a truth sample.
    """
    import numpy as np

    del period_us
    p = str(path)
    try:
        arr = np.load(path)
    except (ValueError, OSError, EOFError) as exc:  # not .npy, pickled, truncated
        raise CorruptFileError(p, 0, f"not a readable .npy array: {exc}") from None
    if not isinstance(arr, np.ndarray):  # an .npz archive under another name
        raise CorruptFileError(p, 0, "not a .npy array (an .npz archive?)")
    need = {"x", "y", "w", "h", "class_id"}
    names = set(arr.dtype.names or ())
    if not need <= names or not ({"t", "ts"} & names):
        raise CorruptFileError(p, 0, f"not a Prophesee box array: fields {sorted(names)}", "row")
    ts = arr["ts"] if "ts" in names else arr["t"]
    tid = arr["track_id"] if "track_id" in names else np.arange(len(arr))
    gen1 = "confidence" in names and "class_confidence" not in names
    kinds = _PROPHESEE_GEN1_KIND if gen1 else _PROPHESEE_1MPX_KIND
    static = () if gen1 else _PROPHESEE_1MPX_STATIC
    rows: list[tuple[int, TargetTruth | None]] = []
    for i in range(len(arr)):  # one Python step per box (not per event): files hold ~1e4 boxes
        x, y, w, h = (float(arr[c][i]) for c in ("x", "y", "w", "h"))
        box = (x, y, x + w, y + h)
        _check_box(p, i, "row", box)
        cls = int(arr["class_id"][i])
        if cls in static:
            rows.append((int(ts[i]), None))  # the instant is annotated, the sign is no target
            continue
        if cls not in kinds:
            raise CorruptFileError(p, i, f"class_id {cls} is not one of the "
                                   f"{'Gen1' if gen1 else '1 Mpx'} dataset's classes", "row")
        rows.append((int(ts[i]), _target(int(tid[i]) + 1, kinds[cls], box, True)))
    return Annotations(_group(rows), source=p)


def read_annotations(path: str | Path) -> Annotations:
    """Any supported annotation file, by extension (``.csv``, ``.json``, ``.npy``)."""
    suffix = Path(path).suffix.lower()
    if not Path(path).is_file():
        raise SourceError(f"{path}: no such ground-truth file")
    if suffix == ".csv":
        return read_csv(path)
    if suffix == ".json":
        return read_json(path)
    if suffix == ".npy":
        return read_prophesee_npy(path)
    raise SourceError(f"{path}: unknown ground-truth format {suffix!r} (csv, json, npy)")


def write_truth_sidecar(annotations: Annotations, events_path: str | Path,
                        info: RecordingInfo) -> Path:
    """Write ``<events_path>.truth.json`` so every file source replays with this truth."""
    info = RecordingInfo(
        info.source_kind, info.sensor_name, info.width_px, info.height_px,
        annotations.lighting if annotations.lighting is not Lighting.UNKNOWN else info.lighting,
        annotations.motion if annotations.motion is not MotionLevel.UNKNOWN else info.motion,
        True, info.camera, info.origin_lat_deg, info.origin_lon_deg,
        {**info.extra, "truth_source": annotations.source})
    out = sidecar.sidecar_path(events_path)
    sidecar.write_sidecar(out, info, annotations.samples, [])
    return out
