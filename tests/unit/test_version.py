"""Which software made a log: the version record, its MAVLink encoding, where it shows."""

from __future__ import annotations

import subprocess

import pytest
from mcap.reader import make_reader

from payload import __version__
from payload._version import _ROOT, describe, firmware_version_u32, software
from payload.cli import main
from payload.config.schema import RecorderConfig
from payload.events import EventBatch, Sensor, empty_events
from payload.recording import channels as ch
from payload.recording.reader import LogReader
from payload.recording.writer import McapRecorder
from payload.records import RecordingInfo


@pytest.mark.parametrize(("ver", "want"), [
    ("0.1.0", 0x00000100), ("1.2.3.4", 0x04030201), ("0.1.0+src", 0x00000100),
    ("2.10", 0x00000A02), ("3.0.0rc1", 0x00000003), ("300.1.2", 0x0002012C),
])
def test_firmware_version_follows_mavlinks_encoding(ver: str, want: int) -> None:
    # (Dev & 0xff) << 24 | (Patch & 0xff) << 16 | (Minor & 0xff) << 8 | (Major & 0xff)
    assert firmware_version_u32(ver) == want


def test_the_record_names_this_checkouts_commit_and_state() -> None:
    sw = software()
    assert sw["version"] == __version__ and sw["name"] == "uas-event-payload"
    assert all(isinstance(v, str) for v in sw.values())  # MCAP metadata holds strings
    head = subprocess.run(["git", "-C", str(_ROOT), "rev-parse", "--short=12", "HEAD"],
                          capture_output=True, text=True)
    if head.returncode != 0:
        assert sw["commit"] == "" and describe(sw) == f"uas-event-payload {__version__}"
        return
    assert sw["commit"] == head.stdout.strip()
    dirty = subprocess.run(["git", "-C", str(_ROOT), "status", "--porcelain",
                            "--untracked-files=no"], capture_output=True, text=True).stdout
    assert sw["modified"] == str(bool(dirty.strip())).lower()
    assert describe(sw).startswith(f"uas-event-payload {__version__} (git {sw['commit']}")


def test_describe_without_a_checkout_is_the_version_alone() -> None:
    assert describe({"name": "uas-event-payload", "version": "0.2.0", "commit": ""}) == \
        "uas-event-payload 0.2.0"
    assert describe({"version": "0.2.0", "commit": "abcdef012345", "modified": "true"}) == \
        "uas-event-payload 0.2.0 (git abcdef012345, modified)"


def test_every_log_says_who_wrote_it(tmp_path, capsys: pytest.CaptureFixture[str]) -> None:
    sensor = Sensor(346, 260, "sim")
    log = tmp_path / "a.mcap"
    with McapRecorder(log, RecorderConfig(), sensor, RecordingInfo("sim", "sim", 346, 260)) as rec:
        rec.write_batch(EventBatch(empty_events(), sensor, 0, 1000))
    assert LogReader(log).software == software()
    with log.open("rb") as f:  # mcap's own reader: the header names the writer and version
        r = make_reader(f)
        assert r.get_header().library == f"uas-event-payload {__version__} recorder"
        meta = {m.name: m.metadata for m in r.iter_metadata()}
    assert meta[ch.META_SOFTWARE]["version"] == __version__
    assert main(["info", str(log)]) == 0
    assert f"software    {describe()}" in capsys.readouterr().out


def test_payload_version_prints_the_description(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0
    assert capsys.readouterr().out.strip() == describe()
