"""Conformance: every real recording decodes to the counts its README states.

Each ``<folder>/README.md`` under the real-data directory ends with a "Decoding check"
section (one per file when a folder holds several, under ``### <file name>``) giving the
event count, ON/OFF counts, first/last timestamp, x/y ranges and sometimes the resolution.
Those were decoded independently (other libraries) when the data was copied; here they are
compared with :func:`payload.sources.registry.open_file`.

A file whose format no registered reader handles yet is an xfail naming the format, so the
test shows which readers are missing instead of erroring.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from payload.errors import UnsupportedFormatError
from payload.sources.registry import detect_format, open_file
from tests.conftest import real_data_dir

pytestmark = pytest.mark.realdata


@dataclass
class Expected:
    folder: str
    file: Path
    events: int
    on: int
    off: int
    t_first_us: int
    t_last_us: int
    x_range: tuple[int, int]
    y_range: tuple[int, int]
    resolution: tuple[int, int] | None


def _int(s: str) -> int:
    return int(s.replace(",", ""))


def _parse_check(folder: Path, file: Path, text: str) -> Expected:
    m_ev = re.search(r"Events:\s*([\d,]+)\s*\(ON\s*([\d,]+)\s*/\s*OFF\s*([\d,]+)\)", text)
    m_t = re.search(r"first t = (\d+) us, last t = (\d+) us", text)
    m_xy = re.search(r"x range \[(\d+), (\d+)\], y range \[(\d+), (\d+)\]", text)
    assert m_ev and m_t and m_xy, f"{folder.name}: README decoding check not understood"
    res = None
    m_res = re.search(r"resolution=\[(\d+), (\d+)\]", text)
    m_wh = re.search(r"width=(\d+), height=(\d+)", text)
    if m_res:
        res = (int(m_res.group(1)), int(m_res.group(2)))
    elif m_wh:
        res = (int(m_wh.group(1)), int(m_wh.group(2)))
    return Expected(
        folder.name, file, _int(m_ev.group(1)), _int(m_ev.group(2)), _int(m_ev.group(3)),
        int(m_t.group(1)), int(m_t.group(2)),
        (int(m_xy.group(1)), int(m_xy.group(2))), (int(m_xy.group(3)), int(m_xy.group(4))),
        res,
    )


def _data_files(folder: Path) -> list[Path]:
    listed = re.findall(r"^- `([^`]+)` - [\d,]+ bytes", (folder / "README.md").read_text(),
                        re.MULTILINE)
    return [folder / name for name in listed if name != "metadata.yaml"]


def expectations() -> list[Expected]:
    root = real_data_dir()
    if not root.is_dir():
        return []
    out = []
    for folder in sorted(p for p in root.iterdir() if (p / "README.md").is_file()):
        text = (folder / "README.md").read_text()
        check = text.split("## Decoding check", 1)[-1]
        files = _data_files(folder)
        sections = re.split(r"^### ", check, flags=re.MULTILINE)
        if len(sections) > 1:
            for sec in sections[1:]:
                name = sec.split("\n", 1)[0].strip()
                out.append(_parse_check(folder, folder / name, sec))
        else:
            # ROS 2 bags are opened by their folder (metadata.yaml + .db3)
            target = folder if (folder / "metadata.yaml").exists() else files[0]
            out.append(_parse_check(folder, target, check))
    return out


CASES = expectations()


def _id(e: Expected) -> str:
    return f"{e.folder}/{e.file.name}" if e.file.name != e.folder else e.folder


@pytest.mark.skipif(not real_data_dir().is_dir(), reason=f"no real data at {real_data_dir()}")
@pytest.mark.parametrize("exp", CASES, ids=[_id(e) for e in CASES])
def test_recording_matches_readme(exp: Expected) -> None:
    try:
        fmt = detect_format(exp.file)
    except UnsupportedFormatError:
        pytest.xfail(f"no reader registered yet for {exp.file.name}")
    src = open_file(exp.file)
    parts = []
    with src:
        for batch in src:
            batch.validate()
            parts.append(batch.events)
    ev = np.concatenate(parts) if parts else np.empty(0)
    assert len(ev) == exp.events, f"{fmt.name}: event count"
    n_on = int(np.count_nonzero(ev["p"]))
    assert (n_on, len(ev) - n_on) == (exp.on, exp.off), "ON/OFF counts"
    assert (int(ev["t"][0]), int(ev["t"][-1])) == (exp.t_first_us, exp.t_last_us), "time span"
    assert (int(ev["x"].min()), int(ev["x"].max())) == exp.x_range, "x range"
    assert (int(ev["y"].min()), int(ev["y"].max())) == exp.y_range, "y range"
    sensor = src.sensor
    if exp.resolution is not None:
        assert (sensor.width_px, sensor.height_px) == exp.resolution, "resolution"
    assert exp.x_range[1] < sensor.width_px and exp.y_range[1] < sensor.height_px


def test_every_folder_has_a_case() -> None:
    root = real_data_dir()
    if not root.is_dir():
        pytest.skip(f"no real data at {root}")
    folders = {p.name for p in root.iterdir() if (p / "README.md").is_file()}
    assert folders == {e.folder for e in CASES}


@pytest.mark.skipif(not real_data_dir().is_dir(), reason=f"no real data at {real_data_dir()}")
@pytest.mark.parametrize("exp", CASES, ids=[_id(e) for e in CASES])
def test_payload_info_json_matches_readme(exp: Expected, capsys: pytest.CaptureFixture[str]) -> None:
    try:
        detect_format(exp.file)
    except UnsupportedFormatError:
        pytest.xfail(f"no reader registered yet for {exp.file.name}")
    from payload.cli import main

    assert main(["info", "--json", str(exp.file)]) == 0
    got = json.loads(capsys.readouterr().out)
    assert (got["events"], got["on_events"], got["off_events"]) == (exp.events, exp.on, exp.off)
    assert (got["t_first_us"], got["t_last_us"]) == (exp.t_first_us, exp.t_last_us)
    assert (got["x_min"], got["x_max"]) == exp.x_range
    assert (got["y_min"], got["y_max"]) == exp.y_range
    assert got["monotonic"] is True and got["damage"] is None
    if exp.resolution is not None:
        assert (got["width_px"], got["height_px"]) == exp.resolution
