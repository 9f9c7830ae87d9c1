"""The systemd unit in configs/systemd runs what the repo ships: its command line parses,
its config loads, its log folder is one systemd creates, and systemd itself accepts it."""

from __future__ import annotations

import shlex
import shutil
import subprocess
from pathlib import Path

import pytest

from payload.cli import parse_args
from payload.config import load_config
from payload.config.schema import SourceKind

ROOT = Path(__file__).resolve().parents[2]
UNIT = ROOT / "configs" / "systemd" / "uas-payload.service"
INSTALL = "/opt/uas-payload"


def _sections(text: str) -> dict[str, list[tuple[str, str]]]:
    """Unit file sections as ``(key, value)`` lists (keys repeat: Environment=)."""
    out: dict[str, list[tuple[str, str]]] = {}
    cur = None
    for raw in text.splitlines():
        line = raw.strip()
        if not line or line.startswith(("#", ";")):
            continue
        if line.startswith("["):
            cur = out.setdefault(line.strip("[]"), [])
            continue
        key, _, value = line.partition("=")
        assert cur is not None, f"{raw!r} outside a section"
        cur.append((key.strip(), value.strip()))
    return out


def _get(sec: list[tuple[str, str]], key: str) -> list[str]:
    return [v for k, v in sec if k == key]


def test_unit_runs_the_drone_config_into_a_folder_systemd_creates() -> None:
    unit = _sections(UNIT.read_text())
    svc = unit["Service"]
    (exec_start,) = _get(svc, "ExecStart")
    argv = shlex.split(exec_start)
    assert argv[0] == f"{INSTALL}/.venv/bin/payload"  # what scripts/setup_env.sh installs
    assert (ROOT / ".venv" / "bin" / "payload").exists() or shutil.which("payload")
    args = parse_args(argv[1:])
    assert args.command == "run"
    cfg = load_config(ROOT / Path(str(args.config)).relative_to(INSTALL), args.overrides)
    assert cfg.source.kind is SourceKind.CAMERA
    assert cfg.run.on_hangup.value == "continue"
    # --out is a folder (the log goes in it under its default name): systemd must create it
    state_dirs = " ".join(_get(svc, "StateDirectory")).split()
    assert str(args.out).removeprefix("/var/lib/") in state_dirs
    env = dict(e.split("=", 1) for e in _get(svc, "Environment"))
    cache_dirs = " ".join(_get(svc, "CacheDirectory")).split()
    assert env["NUMBA_CACHE_DIR"].removeprefix("/var/cache/").split("/")[0] in cache_dirs
    assert _get(svc, "KillSignal") == ["SIGTERM"]  # the signal the run stops cleanly on
    assert _get(svc, "Restart") == ["on-failure"]  # exit 2 (no camera yet) restarts
    assert unit["Install"] == [("WantedBy", "multi-user.target")]


@pytest.mark.skipif(shutil.which("systemd-analyze") is None, reason="needs systemd-analyze")
def test_systemd_accepts_the_unit(tmp_path: Path) -> None:
    """``systemd-analyze verify`` with the install folder mapped onto this checkout (it
    checks the executable exists). It exits 0 even on unknown keys and bad values, so any
    message on stderr fails the test."""
    unit = tmp_path / "uas-payload.service"
    unit.write_text(UNIT.read_text().replace(INSTALL, str(ROOT)))
    res = subprocess.run(["systemd-analyze", "verify", str(unit)], capture_output=True,
                         text=True, cwd=tmp_path, timeout=60)
    assert res.returncode == 0 and res.stderr.strip() == "", res.stderr


def test_systemd_verify_would_catch_a_typo(tmp_path: Path) -> None:
    if shutil.which("systemd-analyze") is None:
        pytest.skip("needs systemd-analyze")
    unit = tmp_path / "uas-payload.service"
    unit.write_text(UNIT.read_text().replace(INSTALL, str(ROOT))
                    .replace("Restart=on-failure", "Restart=onfailure"))
    res = subprocess.run(["systemd-analyze", "verify", str(unit)], capture_output=True,
                         text=True, cwd=tmp_path, timeout=60)
    assert "onfailure" in res.stderr
