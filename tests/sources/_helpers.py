"""Helpers the source tests share: read a file with every batch validated, the IMU samples
of a stream, and a camera source run until it has delivered some event batches."""

from __future__ import annotations

import itertools
from pathlib import Path
from typing import Any

from payload.events import EventBatch
from payload.imu import ImuArray, concat_imu
from payload.sources.registry import open_file


def read_validated(path: Path, **options: Any) -> tuple[list[EventBatch], Any]:
    """(every batch of the file, each ``validate()``-d; the source, for its info)."""
    src = open_file(path, **options)
    batches = list(src)
    for b in batches:
        b.validate()
    return batches, src


def all_imu(batches: list[EventBatch]) -> ImuArray:
    """The stream's IMU samples, in order."""
    return concat_imu([b.imu for b in batches])


def run_camera(src: Any, n_event_batches: int) -> list[EventBatch]:
    """Iterate a camera source, validating, until it gave ``n_event_batches`` batches with
    events, then close it; the batches must tile stream time without gaps."""
    out: list[EventBatch] = []
    for b in src:
        b.validate()
        out.append(b)
        if sum(1 for x in out if len(x)) == n_event_batches:
            src.close()
    for a, b in itertools.pairwise(out):
        assert b.t_begin_us == a.t_end_us  # gap-free stream time
    return out
