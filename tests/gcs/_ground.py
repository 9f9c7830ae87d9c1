"""A payload-side zenoh publisher and a ground app with its web view, connected over a free
loopback port, for the ground-station tests that feed messages by hand."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from pathlib import Path

from gcs_plugin.ground.app import GroundApp
from gcs_plugin.ground.rules import RulesConfig
from gcs_plugin.ground.web import WebView
from payload.config.schema import ZenohConfig
from payload.publish.zenoh_pub import ZenohPublisher
from tests.gcs._procs import free_port


@contextlib.contextmanager
def publisher_and_ground(tmp_path: Path, vehicle: str = "uas1"
                         ) -> Iterator[tuple[ZenohPublisher, GroundApp, WebView]]:
    """``(publisher, ground app, web view)``; all closed on exit (view, app, then publisher)."""
    port = free_port()
    pub = ZenohPublisher(ZenohConfig(listen=(f"tcp/127.0.0.1:{port}",)), vehicle,
                         handle_sigterm=False)
    app = GroundApp([f"tcp/127.0.0.1:{port}"], RulesConfig(), tmp_path / "j.jsonl")
    web = WebView(app)
    try:
        yield pub, app, web
    finally:
        web.close()
        app.close()
        pub.close()
