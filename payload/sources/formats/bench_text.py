"""Reader benchmark for the text, MATLAB, N-MNIST and ROS bag readers (same shape as
``bench.bench_readers``): Mev/s on every real file of those formats and on synthetic files.

Run: ``.venv/bin/python -m payload.sources.formats.bench_text``
"""

from __future__ import annotations

import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from payload.errors import PayloadError
from payload.events import EventArray, EventBatch, Sensor
from payload.records import RecordingInfo
from payload.sources.formats.bench import (
    default_real_dir,
    format_table,
    synthetic_events,
    time_read,
)
from payload.sources.registry import detect_format, write_file

FORMATS = ("text", "mat", "nmnist", "rosbag")


def _write_nmnist(path: Path, ev: EventArray) -> None:
    t = ev["t"] - ev["t"][0]
    t = t % (1 << 23)  # the 23-bit field; fine for timing
    rec = np.empty((len(ev), 5), np.uint8)
    rec[:, 0] = ev["x"] % 34
    rec[:, 1] = ev["y"] % 34
    rec[:, 2] = (ev["p"].astype(np.uint8) << 7) | ((t >> 16) & 0x7F).astype(np.uint8)
    rec[:, 3] = (t >> 8) & 0xFF
    rec[:, 4] = t & 0xFF
    # keep time monotonic: sort by the wrapped time
    rec = rec[np.argsort(t, kind="stable")]
    path.write_bytes(rec.tobytes())


def _write_mat(path: Path, ev: EventArray) -> None:
    import scipy.io

    m = np.stack([ev["x"], ev["y"], ev["p"].astype(np.int32) * 2 - 1, ev["t"]], axis=1)
    scipy.io.savemat(path, {"events": m.astype(np.int64)})


def write_synthetic_files(folder: Path, n_events: int) -> list[Path]:
    ev = synthetic_events(n_events, 346, 260)
    sensor = Sensor(346, 260, "synthetic")
    info = RecordingInfo("file", "synthetic", 346, 260)
    txt = folder / "synthetic.txt"
    write_file(txt, [EventBatch(ev, sensor, int(ev["t"][0]), int(ev["t"][-1]) + 1)], sensor, info)
    mat = folder / "synthetic.mat"
    _write_mat(mat, ev)
    binf = folder / "synthetic_nmnist.bin"
    _write_nmnist(binf, ev)
    return [txt, mat, binf]


def _real_targets(real: Path) -> list[Path]:
    out = []
    for folder in sorted(f for f in real.iterdir() if f.is_dir()):
        if (folder / "metadata.yaml").is_file():
            out.append(folder)  # ROS 2 bag
            continue
        out.extend(p for p in sorted(folder.iterdir())
                   if p.is_file() and p.suffix.lower() not in (".md", ".yaml"))
    return out


def bench_readers(real_dir: Path | None = None, n_synthetic: int = 2_000_000,
                  repeat: int = 3) -> list[dict[str, Any]]:
    """Mev/s of each reader of ``FORMATS`` on real and synthetic files."""
    with tempfile.TemporaryDirectory() as d:  # warm-up: compile/cache-load the kernels
        for p in write_synthetic_files(Path(d), 1000):
            time_read(p, repeat=1)
    rows: list[dict[str, Any]] = []
    real = real_dir if real_dir is not None else default_real_dir()
    if real.is_dir():
        for p in _real_targets(real):
            try:
                fmt = detect_format(p).name
            except PayloadError:
                continue
            if fmt in FORMATS:
                row = time_read(p, repeat) if p.is_file() else _time_dir(p, repeat)
                rows.append({"file": f"{p.parent.name}/{p.name}" if p.is_file() else p.name,
                             "format": fmt, **row})
    with tempfile.TemporaryDirectory() as d:
        for p in write_synthetic_files(Path(d), n_synthetic):
            rows.append({"file": p.name, "format": detect_format(p).name, **time_read(p, repeat)})
    return rows


def _time_dir(folder: Path, repeat: int) -> dict[str, Any]:
    """``time_read`` for a ROS 2 bag directory: opened through the folder (metadata.yaml)."""
    return time_read(folder, repeat)


if __name__ == "__main__":
    print(format_table(bench_readers()))
