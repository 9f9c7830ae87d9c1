"""Ground-truth sidecar files: ``<events file>.truth.json`` beside any event file.

``payload convert`` writes one when the input has ground truth (the simulator), and every
file source attaches it when present, so a simulated flight replays from AEDAT4 (or any
format) with its truth. Layout (JSON, UTF-8)::

    {"schema": "uas_payload.truth", "version": 1,
     "info": RecordingInfo.to_json(),
     "truth": [TruthSample.to_json(), ...],        # sorted by t_us
     "telemetry": [TelemetrySample.to_json(), ...]}

``info`` describes the recording, not a read of it: the counters a read adds to its source's
``info.extra`` (:data:`READ_COUNTERS`) are left out when a sidecar is written, and ignored in
one written before they were (a fresh read reported the old read's drops as its own).
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Iterable, Iterator, Sequence
from pathlib import Path
from typing import Any

from payload import _json
from payload._files import replaced_when_complete
from payload.errors import SourceError
from payload.events import EventBatch
from payload.records import RecordingInfo, TelemetrySample, TruthSample

SCHEMA = "uas_payload.truth"
VERSION = 1
# counters of the samples past the stream's end (attach_side_records)
TRUTH_AFTER_LAST_EVENT = "truth_after_last_event"
TELEMETRY_AFTER_LAST_EVENT = "telemetry_after_last_event"
# a file source's IMU counts of its latest read (info.extra, see payload.sources.file_base)
IMU_SAMPLES = "imu_samples"
IMU_AFTER_LAST_EVENT = "imu_after_last_event"
READ_COUNTERS = frozenset({IMU_SAMPLES, IMU_AFTER_LAST_EVENT, TRUTH_AFTER_LAST_EVENT,
                           TELEMETRY_AFTER_LAST_EVENT})
"""Keys of ``RecordingInfo.extra`` that count what one read of a file did: never written
with the recording's info (a sidecar, a converted file), never taken from one."""


def sidecar_path(events_path: str | Path) -> Path:
    return Path(f"{events_path}.truth.json")


def without_read_counters(info: RecordingInfo) -> RecordingInfo:
    """``info`` without the :data:`READ_COUNTERS` in its ``extra`` (a copy: ``extra`` of a
    source's own info keeps changing as it is read)."""
    extra = {k: v for k, v in info.extra.items() if k not in READ_COUNTERS}
    return dataclasses.replace(info, extra=extra)


def write_sidecar(
    path: str | Path,
    info: RecordingInfo,
    truth: Sequence[TruthSample],
    telemetry: Sequence[TelemetrySample],
) -> None:
    doc = {
        "schema": SCHEMA,
        "version": VERSION,
        "info": without_read_counters(info).to_json(),
        "truth": [s.to_json() for s in truth],
        "telemetry": [s.to_json() for s in telemetry],
    }
    # valid JSON for any reader: an unknown value (NaN: a target without a ground position)
    # is null, read back as NaN (records' from_json)
    data, _ = _json.dumps(doc, compact=False)
    # whole or not at all: a full disk midway left a cut JSON that every later open of the
    # events file refused, and had already destroyed the truth it replaced
    with replaced_when_complete(Path(path), "writing") as part:
        part.write_bytes(data)


def read_sidecar(
    path: str | Path,
) -> tuple[RecordingInfo, list[TruthSample], list[TelemetrySample]]:
    p = Path(path)
    try:
        doc: dict[str, Any] = json.loads(p.read_text(encoding="utf-8"))
    except json.JSONDecodeError as exc:
        raise SourceError(f"{p}: invalid ground-truth JSON at char {exc.pos}: {exc.msg}") from None
    if doc.get("schema") != SCHEMA or doc.get("version") != VERSION:
        raise SourceError(
            f"{p}: not a {SCHEMA} v{VERSION} file "
            f"(schema={doc.get('schema')!r}, version={doc.get('version')!r})"
        )
    # a sidecar written before the read counters were left out: they are not this read's
    info = without_read_counters(RecordingInfo.from_json(doc["info"]))
    truth = sorted((TruthSample.from_json(d) for d in doc["truth"]), key=lambda s: s.t_us)
    tel = sorted((TelemetrySample.from_json(d) for d in doc["telemetry"]), key=lambda s: s.t_us)
    return info, truth, tel


def attach_side_records(
    batches: Iterable[EventBatch],
    truth: Sequence[TruthSample],
    telemetry: Sequence[TelemetrySample],
    dropped: dict[str, int] | None = None,
) -> Iterator[EventBatch]:
    """Give each batch the truth/telemetry samples whose time lies in its interval.

    Samples before the first batch go to the first one; those at or after the last batch's
    end are dropped (they describe time the stream never reached) and counted, once the
    stream has ended (its last batch, or the error that ended it), in ``dropped`` as
    ``truth_after_last_event`` / ``telemetry_after_last_event`` (absent when none), as a file
    source counts its IMU samples (``imu_after_last_event``). A consumer that stops reading
    early (a window, a stop signal) counts nothing: what follows is outside its window, not
    past the stream.
    """
    if dropped is not None:
        for key in (TRUTH_AFTER_LAST_EVENT, TELEMETRY_AFTER_LAST_EVENT):
            dropped.pop(key, None)  # a new read: the last read's counts are not its own
    ti = 0
    mi = 0
    stopped_early = False
    try:
        for b in batches:
            tj = ti
            while tj < len(truth) and truth[tj].t_us < b.t_end_us:
                tj += 1
            mj = mi
            while mj < len(telemetry) and telemetry[mj].t_us < b.t_end_us:
                mj += 1
            yield EventBatch(
                b.events, b.sensor, b.t_begin_us, b.t_end_us,
                (*b.truth, *truth[ti:tj]), (*b.telemetry, *telemetry[mi:mj]), b.imu,
            )
            ti, mi = tj, mj
    except GeneratorExit:  # closed by its consumer
        stopped_early = True
        raise
    finally:
        if not stopped_early:
            _count_after_last(dropped, len(truth) - ti, len(telemetry) - mi)


def _count_after_last(dropped: dict[str, int] | None, n_truth: int, n_telemetry: int) -> None:
    if dropped is None:
        return
    if n_truth:
        dropped[TRUTH_AFTER_LAST_EVENT] = n_truth
    if n_telemetry:
        dropped[TELEMETRY_AFTER_LAST_EVENT] = n_telemetry
