"""Live camera source: no camera -> clear error; disconnect -> counted, re-opened, run goes on.

No camera is attached to the test machines, so the disconnect path uses an injected fake
device (the only fake here); the no-camera error runs the real dv-processing discovery.
"""

from __future__ import annotations

import itertools
import logging

import numpy as np
import pytest

from payload.config import load_config
from payload.config.schema import CameraConfig
from payload.errors import CameraError
from payload.events import make_events
from payload.sources.camera import CameraSource
from tests.conftest import REPO_ROOT


def test_no_camera_gives_camera_error() -> None:
    pytest.importorskip("dv_processing")
    import dv_processing as dv

    if dv.io.camera.discover():
        pytest.skip("a camera is attached")
    with pytest.raises(CameraError, match="no event camera found"):
        CameraSource(CameraConfig())


def test_drone_config_loads() -> None:
    cfg = load_config(REPO_ROOT / "configs" / "davis346_drone.toml")
    assert cfg.source.kind.value == "camera"
    assert (cfg.camera.bias_on_coarse, cfg.camera.hw_background_activity_us) == (6, 2000)


class FakeDevice:
    """Plays a list of packets; an Exception instance in the list is raised on read."""

    def __init__(self, packets: list, name: str = "FAKE346", size: tuple[int, int] = (346, 260)):
        self.packets = list(packets)
        self.name = name
        self.width_px, self.height_px = size
        self.closed = False

    def read(self):
        if not self.packets:
            return None
        item = self.packets.pop(0)
        if isinstance(item, Exception):
            raise item
        return item

    def is_running(self) -> bool:
        return True

    def close(self) -> None:
        self.closed = True


def packet(t0: int, n: int = 5):
    t = t0 + np.arange(n) * 10
    return make_events(t, np.arange(n), np.arange(n), np.arange(n) % 2)


def test_disconnect_is_counted_and_reopened(caplog: pytest.LogCaptureFixture) -> None:
    first = FakeDevice([packet(1000), packet(2000), RuntimeError("USB transfer failed")])
    second = FakeDevice([packet(2500), packet(9000)])  # 2500.. partly before the outage end
    opens = [first, CameraError("not yet"), second]

    def factory(cfg: CameraConfig):
        item = opens.pop(0)
        if isinstance(item, Exception):
            raise item
        return item

    clock = iter([5000, 8000, 10**9])
    sleeps: list[float] = []
    cfg = CameraConfig(reconnect_initial_s=0.5, reconnect_max_s=0.8)
    src = CameraSource(cfg, device_factory=factory, clock_us=lambda: next(clock),
                       sleep=sleeps.append)
    assert (src.sensor.width_px, src.sensor.height_px) == (346, 260)
    batches = []
    with caplog.at_level(logging.WARNING, logger="payload.sources.camera"):
        for b in src:
            b.validate()
            batches.append(b)
            if len(b) and int(b.events["t"][-1]) >= 9000:
                src.close()
    # gap-free stream time across the outage
    for a, b in itertools.pairwise(batches):
        assert b.t_begin_us == a.t_end_us
    assert [len(b) for b in batches] == [5, 5, 0, 0, 5]
    assert (batches[2].t_begin_us, batches[2].t_end_us) == (2041, 5000)
    assert src.counters == {"disconnects": 1, "reopen_attempts": 2, "reopens": 1,
                            "stale_after_reopen": 5}
    assert sleeps[:2] == [0.5, 0.8]  # doubled, capped at reconnect_max_s
    assert first.closed
    assert any("disconnected" in r.message for r in caplog.records)
    assert any("re-opened" in r.message for r in caplog.records)


def test_gives_up_after_max_attempts() -> None:
    devices: list = [FakeDevice([RuntimeError("gone")])]

    def factory(cfg: CameraConfig):
        if devices:
            return devices.pop(0)
        raise CameraError("no event camera found")

    src = CameraSource(CameraConfig(reconnect_max_attempts=3), device_factory=factory,
                       clock_us=lambda: 0, sleep=lambda s: None)
    with pytest.raises(CameraError, match="after 3 attempts"):
        list(src)
    assert src.counters["disconnects"] == 1 and src.counters["reopen_attempts"] == 3
