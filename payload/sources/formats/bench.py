"""Read-speed benchmark of the binary readers (AEDAT4, AEDAT 2.0/3.1, EVT2, EVT3, DAT).

:func:`bench_readers` times a full read (header, decode, batches) of every real file of these
formats found in the shared data folder, and of one larger synthetic file per format written
here, so that the figure is not dominated by start-up. Numba kernels are compiled (or loaded
from the cache) before timing. Figures are printed by ``scripts/bench_readers.py``; nothing
asserts on them.
"""

from __future__ import annotations

import os
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from payload.errors import PayloadError
from payload.events import EventArray, EventBatch, Sensor, make_events
from payload.sources.registry import detect_format, open_file

BINARY_FORMATS = ("aedat4", "aedat2", "evt", "dat")
REAL_DATA_ENV = "PAYLOAD_REAL_DATA"


def default_real_dir() -> Path:
    env = os.environ.get(REAL_DATA_ENV)
    return Path(env) if env else Path(__file__).resolve().parents[3].parent / "shared" / "data" / "real"


def synthetic_events(n: int, width: int, height: int, rate_hz: float = 5e6,
                     seed: int = 0) -> EventArray:
    """``n`` random events at ``rate_hz`` on a ``width x height`` sensor, sorted."""
    rng = np.random.default_rng(seed)
    t = 1_000 + np.sort(rng.integers(0, int(n / rate_hz * 1e6) + 1, n))
    return make_events(t, rng.integers(0, width, n), rng.integers(0, height, n),
                       rng.integers(0, 2, n))


def write_evt3(path: Path, ev: EventArray, width: int, height: int) -> None:
    """EVT3 with TIME_HIGH, TIME_LOW, ADDR_Y, ADDR_X per event (no vectors: a worst case)."""
    t = ev["t"].astype(np.int64)
    w = np.empty((len(ev), 4), dtype="<u2")
    w[:, 0] = 0x8000 | ((t >> 12) & 0xFFF)
    w[:, 1] = 0x6000 | (t & 0xFFF)
    w[:, 2] = ev["y"]
    w[:, 3] = 0x2000 | (ev["p"].astype(np.uint16) << 11) | ev["x"].astype(np.uint16)
    hdr = f"% evt 3.0\n% format EVT3;height={height};width={width}\n% end\n".encode()
    path.write_bytes(hdr + w.tobytes())


def write_evt2(path: Path, ev: EventArray, width: int, height: int) -> None:
    t = ev["t"].astype(np.int64)
    w = np.empty((len(ev), 2), dtype="<u4")
    w[:, 0] = 0x80000000 | (t >> 6)
    w[:, 1] = (ev["p"].astype(np.uint32) << 28) | ((t & 63).astype(np.uint32) << 22) | \
        (ev["x"].astype(np.uint32) << 11) | ev["y"].astype(np.uint32)
    path.write_bytes(f"% evt 2.0\n% geometry {width}x{height}\n".encode() + w.tobytes())


def write_dat(path: Path, ev: EventArray, width: int, height: int) -> None:
    rec = np.empty(len(ev), dtype=[("t", "<u4"), ("d", "<u4")])
    rec["t"] = ev["t"]
    rec["d"] = ev["x"].astype(np.uint32) | (ev["y"].astype(np.uint32) << 14) | \
        (ev["p"].astype(np.uint32) << 28)
    hdr = f"% Data file containing Event2d events.\n% Version 2\n% Width {width}\n% Height {height}\n"
    path.write_bytes(hdr.encode() + b"\x00\x08" + rec.tobytes())


def write_aedat2_davis346(path: Path, ev: EventArray) -> None:
    rec = np.empty(len(ev), dtype=[("a", ">u4"), ("t", ">i4")])
    rec["a"] = ((259 - ev["y"].astype(np.uint32)) << 22) | ((345 - ev["x"].astype(np.uint32)) << 12) \
        | (ev["p"].astype(np.uint32) << 11)
    rec["t"] = ev["t"]
    path.write_bytes(b"#!AER-DAT2.0\r\n# AEChip: eu.seebetter.ini.chips.davis.DAVIS346B\r\n"
                     + rec.tobytes())


def write_aedat31(path: Path, ev: EventArray, source: str = "DAVIS346", packet: int = 4096) -> None:
    """libcaer AEDAT 3.1 polarity packets (time stamps must stay below 2**31 µs here)."""
    parts = [f"#!AER-DAT3.1\r\n#Format: RAW\r\n#Source 1: {source}\r\n#!END-HEADER\r\n".encode()]
    for i in range(0, len(ev), packet):
        p = ev[i : i + packet]
        n = len(p)
        body = np.empty(n, dtype=[("d", "<u4"), ("t", "<i4")])
        body["d"] = 1 | (p["p"].astype(np.uint32) << 1) | (p["y"].astype(np.uint32) << 2) | \
            (p["x"].astype(np.uint32) << 17)
        body["t"] = p["t"]
        parts.append(np.array([1 | (1 << 16), 8, 4, 0, n, n, n], "<i4").tobytes() + body.tobytes())
    path.write_bytes(b"".join(parts))


def write_synthetic_files(folder: Path, n_events: int) -> list[Path]:
    """One synthetic file per binary format (and AEDAT 3.1) in ``folder``."""
    from payload.sources.formats.aedat4 import write_aedat4

    hd = synthetic_events(n_events, 1280, 720)
    vga = synthetic_events(n_events, 346, 260)
    paths = {
        "synthetic_evt3.raw": lambda p: write_evt3(p, hd, 1280, 720),
        "synthetic_evt2.raw": lambda p: write_evt2(p, hd, 1280, 720),
        "synthetic.dat": lambda p: write_dat(p, hd, 1280, 720),
        "synthetic_davis346.aedat": lambda p: write_aedat2_davis346(p, vga),
        "synthetic_aedat31.aedat": lambda p: write_aedat31(p, vga),
        "synthetic.aedat4": lambda p: write_aedat4(
            p, [EventBatch(vga, Sensor(346, 260), 0, 0)], Sensor(346, 260, "synthetic")),
    }
    out = []
    for name, write in paths.items():
        p = folder / name
        write(p)
        out.append(p)
    return out


def time_read(path: Path, repeat: int = 3) -> dict[str, Any]:
    """Best of ``repeat`` full reads: events, seconds, Mev/s, MB/s."""
    best = float("inf")
    n = 0
    for _ in range(repeat):
        t0 = time.perf_counter()
        src = open_file(path)
        try:
            n = sum(len(b) for b in src)
        finally:
            src.close()
        best = min(best, time.perf_counter() - t0)
    size = path.stat().st_size
    return {"events": n, "seconds": best, "mev_per_s": n / best / 1e6 if best > 0 else 0.0,
            "mb_per_s": size / best / 1e6 if best > 0 else 0.0, "bytes": size}


def _warm_up() -> None:
    with tempfile.TemporaryDirectory() as d:
        for p in write_synthetic_files(Path(d), 1000):
            time_read(p, repeat=1)


def bench_readers(real_dir: Path | None = None, n_synthetic: int = 4_000_000,
                  repeat: int = 3) -> list[dict[str, Any]]:
    """Mev/s of each binary reader on each real file of its format and on synthetic files."""
    _warm_up()
    rows: list[dict[str, Any]] = []
    real = real_dir if real_dir is not None else default_real_dir()
    if real.is_dir():
        for p in sorted(real.glob("*/*")):
            if not p.is_file() or p.suffix.lower() in (".md", ".yaml"):
                continue
            try:
                fmt = detect_format(p).name
            except PayloadError:  # not a file of ours (bags, text, unknown)
                continue
            if fmt in BINARY_FORMATS:
                rows.append({"file": f"{p.parent.name}/{p.name}", "format": fmt,
                             **time_read(p, repeat)})
    with tempfile.TemporaryDirectory() as d:
        for p in write_synthetic_files(Path(d), n_synthetic):
            rows.append({"file": p.name, "format": detect_format(p).name,
                         **time_read(p, repeat)})
    return rows


def format_table(rows: list[dict[str, Any]]) -> str:
    lines = [f"{'file':58s} {'format':7s} {'events':>10s} {'ms':>8s} {'Mev/s':>7s} {'MB/s':>7s}"]
    for r in rows:
        lines.append(f"{r['file'][:58]:58s} {r['format']:7s} {r['events']:10d} "
                     f"{r['seconds'] * 1e3:8.1f} {r['mev_per_s']:7.1f} {r['mb_per_s']:7.0f}")
    return "\n".join(lines)
