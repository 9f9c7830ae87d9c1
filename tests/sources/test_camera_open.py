"""Opening the live camera: what the operator is told when it fails, and a failure while the
re-plugged camera is being set up is retried like a failed open.

No camera is attached to the test machines: discovery is given stand-in descriptors (dv's
``DeviceDescriptor`` has no constructor) and the errors are dv-processing's own, raised by
the real ``dv.io.camera.open`` asked for a serial that is not attached.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

from payload.config.schema import CameraConfig
from payload.errors import CameraError
from payload.sources import camera as camera_mod
from payload.sources.camera import CameraSource, DvCamera
from tests.sources.test_camera import FakeDevice, packet

dv = pytest.importorskip("dv_processing")


@dataclass
class Descriptor:
    """The fields of dv's ``DeviceDescriptor`` that discovery fills in."""

    serialNumber: str  # noqa: N815 (dv-processing's names)
    cameraModel: Any = None  # noqa: N815
    busNumber: int = 2  # noqa: N815
    devAddress: int = 7  # noqa: N815


_DV_OPEN = dv.io.camera.open


def real_dv_open_error(desc: Any) -> Any:
    """What dv-processing raises for a camera it cannot open (its real error text)."""
    return _DV_OPEN("no-such-serial-00")


def test_wrong_serial_names_the_key_and_the_cameras_attached(monkeypatch: pytest.MonkeyPatch) -> None:
    found = [Descriptor("00000499", dv.io.camera.CameraModel.DAVIS),
             Descriptor("", dv.io.camera.CameraModel.DVXPLORER)]
    monkeypatch.setattr(camera_mod, "_discover", lambda: found)
    with pytest.raises(CameraError) as err:
        DvCamera(CameraConfig(serial="00000500"))
    msg = str(err.value)
    assert "camera.serial = '00000500'" in msg
    assert "DAVIS serial 00000499 (USB bus 2 address 7)" in msg
    # a serial that could not be read is said to be so (no permission), not left blank
    assert "DVXPLORER serial unreadable (no USB permission?)" in msg


def test_a_camera_that_cannot_be_opened_is_named_with_dvs_reason(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(camera_mod, "_discover",
                        lambda: [Descriptor("00000499", dv.io.camera.CameraModel.DAVIS)])
    monkeypatch.setattr(dv.io.camera, "open", real_dv_open_error)
    with pytest.raises(CameraError) as err:
        DvCamera(CameraConfig())
    msg = str(err.value)
    # before: "camera <dv_processing...DeviceDescriptor object at 0x7f..> found but cannot
    # be opened: /project/include/...hpp(94): ...\nRuntimeError: ...\nStacktrace:\n 0# ..."
    assert msg.startswith("camera DAVIS serial 00000499 (USB bus 2 address 7) found but "
                          "cannot be opened: RuntimeError: Could not find device")
    assert "udev" in msg
    assert "Stacktrace" not in msg and "object at 0x" not in msg and "\n" not in msg


class _CamFailingSetup:
    """An opened camera whose control transfers fail (re-enumerating after a re-plug):
    dv-processing raises RuntimeError from the call."""

    def getEventResolution(self) -> Any:  # noqa: N802 (dv-processing's names)
        return real_dv_open_error(None)


def test_a_failure_while_setting_up_the_camera_is_a_camera_error(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(camera_mod, "_discover", lambda: [Descriptor("00000499")])
    monkeypatch.setattr(dv.io.camera, "open", lambda desc: _CamFailingSetup())
    with pytest.raises(CameraError, match="serial 00000499 .* opened but could not be set up"):
        DvCamera(CameraConfig())


def test_a_reopen_failing_in_setup_is_retried_not_the_end_of_the_flight(monkeypatch: pytest.MonkeyPatch) -> None:
    # GIVEN a camera lost mid-flight whose first re-open finds it half-enumerated (a setting
    # fails with dv's RuntimeError) and whose second re-open works
    monkeypatch.setattr(camera_mod, "_discover", lambda: [Descriptor("00000499")])
    monkeypatch.setattr(dv.io.camera, "open", lambda desc: _CamFailingSetup())
    first = FakeDevice([packet(1000), RuntimeError("USB transfer failed")])
    opens: Iterator[Callable[[CameraConfig], Any]] = iter([lambda c: first, DvCamera, lambda c: FakeDevice([packet(2_500_000)])])
    src = CameraSource(CameraConfig(reconnect_initial_s=0.5),
                       device_factory=lambda c: next(opens)(c),
                       clock_us=lambda: 0, sleep=lambda s: None)
    # WHEN it is read
    got = []
    for b in src:
        got.append(b)
        if len(b) and src.counters["reopens"]:
            src.close()
    # THEN the failed set-up counted as one failed attempt and the camera came back (before:
    # the RuntimeError ended the run)
    assert src.counters["reopen_attempts"] == 2 and src.counters["reopens"] == 1
    assert sum(len(b) for b in got) == 10


def test_settings_the_camera_does_not_take_are_named(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    from payload.sources.camera import _apply_settings

    # GIVEN an opened dv input that is neither a DAVIS nor a DVXplorer (a camera recording,
    # the real dv-processing object), and a config with DAVIS and DVXplorer settings
    path = str(tmp_path / "cam.aedat4")
    wcfg = dv.io.MonoCameraWriter.Config("DVXplorer_DXA00093")
    wcfg.addEventStream((640, 480))
    w = dv.io.MonoCameraWriter(path, wcfg)
    del w
    cam = dv.io.MonoCameraRecording(path)
    cfg = CameraConfig(bias_on_coarse=6, bias_on_fine=100, hw_refractory_us=500,
                       dvx_contrast_on=40)
    # WHEN they are applied
    with caplog.at_level("WARNING", logger="payload.sources.camera"):
        _apply_settings(cam, cfg)
    # THEN the operator is told which were not applied (before: nothing was said)
    msg = " ".join(r.getMessage() for r in caplog.records)
    for key in ("camera.bias_on_coarse", "camera.bias_on_fine", "camera.hw_refractory_us",
                "camera.dvx_contrast_on"):
        assert key in msg
    assert "camera.bias_off" not in msg  # -1: the device default, asked for
