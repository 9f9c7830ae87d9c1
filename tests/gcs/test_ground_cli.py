"""``gcs-ground`` start-up failures: one line saying what is wrong, exit status 2."""

from __future__ import annotations

import json
import socket

import pytest
import zenoh

from gcs_plugin.ground.cli import main
from tests.gcs._procs import free_port


def test_a_taken_http_port_is_a_clear_error(tmp_path, capsys: pytest.CaptureFixture[str]):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        rc = main(["--connect", f"tcp/127.0.0.1:{free_port()}", "--http-port", str(port),
                   "--view", "off", "--journal", str(tmp_path / "j.jsonl"),
                   "--duration-s", "0.1"])
    assert rc == 2
    err = capsys.readouterr().err
    assert f"cannot serve the operator view on 127.0.0.1:{port}" in err and "--http-port 0" in err


def test_a_taken_zenoh_listen_port_is_a_clear_error(tmp_path,
                                                    capsys: pytest.CaptureFixture[str]):
    port = free_port()
    other = zenoh.Config()
    other.insert_json5("listen/endpoints", json.dumps([f"tcp/127.0.0.1:{port}"]))
    other.insert_json5("scouting/multicast/enabled", "false")
    with zenoh.open(other):
        rc = main(["--connect", f"tcp/127.0.0.1:{free_port()}", "--listen",
                   f"tcp/127.0.0.1:{port}", "--no-http", "--view", "off",
                   "--journal", str(tmp_path / "j.jsonl"), "--duration-s", "0.1"])
    assert rc == 2
    assert "gcs-ground: cannot start" in capsys.readouterr().err
