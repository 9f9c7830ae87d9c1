"""Live camera: the device's IMU batches travel with the events, in SI units, on their clock.

No camera is attached to the test machines: :class:`DvCamera` runs on a stand-in for the
dv-processing camera object (the methods it calls, returning real ``dv.EventStore`` and
``dv.IMUPacket.ImuVector`` objects), and :class:`CameraSource` on it or on the test fakes of
``tests/sources/test_camera.py`` given a ``read_imu``.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from payload.config.schema import CameraConfig
from payload.imu import IMU_DTYPE, STANDARD_GRAVITY_MPS2, make_imu
from payload.sources.camera import CameraSource, DvCamera, dv_imu_samples
from tests.sources._helpers import all_imu, run_camera
from tests.sources.test_camera import FakeClock, FakeDevice, packet

dv = pytest.importorskip("dv_processing")

T0 = 1_700_000_000_000_000  # µs: dv-processing's Unix-epoch device time


def imu_vector(samples: list[tuple[int, float, tuple[float, float, float],
                                   tuple[float, float, float]]]) -> Any:
    """(timestamp µs, temperature °C, accelerometer g, gyroscope °/s) as dv's ImuVector."""
    v = dv.IMUPacket.ImuVector()
    for t, temp, (ax, ay, az), (gx, gy, gz) in samples:
        v.append(dv.IMU(t, temp, ax, ay, az, gx, gy, gz, 0.0, 0.0, 0.0))
    return v


def event_store(t0: int, n: int = 5) -> Any:
    s = dv.EventStore()
    for i in range(n):
        s.push_back(t0 + 10 * i, i, i, bool(i % 2))
    return s


def known_imu(t_us: int) -> tuple[int, float, tuple[float, float, float],
                                  tuple[float, float, float]]:
    """A sample whose values encode its time (to check which batch it went to)."""
    k = (t_us - T0) / 1e6
    return (t_us, 30.0 + k, (0.01 * k, -1.0, 0.5), (90.0, -45.0 * k, 180.0))


class FakeDvCam:
    """The dv-processing camera methods DvCamera calls. Each getNextEventBatch() plays the
    next step (an EventStore or None) and makes that step's IMU batches ready for
    getNextImuBatch() (one per call, then None), as a camera whose IMU packets come between
    the event packets."""

    def __init__(self, steps: list[tuple[Any, list[Any]]]) -> None:
        self.steps = list(steps)
        self.imu_ready: list[Any] = []

    def getNextEventBatch(self) -> Any:  # noqa: N802 (dv-processing's names)
        if not self.steps:
            return None
        store, imus = self.steps.pop(0)
        self.imu_ready += imus
        return store

    def getNextImuBatch(self) -> Any:  # noqa: N802
        return self.imu_ready.pop(0) if self.imu_ready else None

    def isRunning(self) -> bool:  # noqa: N802
        return True


def dv_camera(cam: FakeDvCam, has_imu: bool = True) -> DvCamera:
    """A DvCamera around ``cam``, as ``DvCamera.__init__`` leaves it after opening."""
    dev = DvCamera.__new__(DvCamera)
    dev._cam = cam
    dev.name = "DAVIS346_fake"
    dev.width_px, dev.height_px = 346, 260
    dev.has_imu = has_imu
    dev._filter = None
    dev.filtered_events = 0
    return dev


# ------------------------------------------------------------------ units
def test_dv_units_become_si() -> None:
    got = dv_imu_samples(imu_vector([(T0 + 5, 31.5, (0.0, 0.5, -1.0), (90.0, 0.0, -180.0)),
                                     (T0 + 1, 20.0, (1.0, 0.0, 0.0), (0.0, 360.0, 0.0))]))
    assert got.dtype == IMU_DTYPE
    assert got["t"].tolist() == [T0 + 1, T0 + 5]  # time-sorted
    g0 = np.float32(STANDARD_GRAVITY_MPS2)
    assert got[["ax", "ay", "az"]][1].tolist() == (0.0, np.float32(0.5 * STANDARD_GRAVITY_MPS2),
                                                   -g0)
    assert got[["ax", "ay", "az"]][0].tolist() == (g0, 0.0, 0.0)
    np.testing.assert_allclose(list(got[["gx", "gy", "gz"]][1]), [math.pi / 2, 0, -math.pi],
                               rtol=1e-6)
    np.testing.assert_allclose(list(got[["gx", "gy", "gz"]][0]), [0, 2 * math.pi, 0], rtol=1e-6)
    assert got["temp_c"].tolist() == [20.0, 31.5]
    assert len(dv_imu_samples(dv.IMUPacket.ImuVector())) == 0


def test_dv_camera_read_imu_drains_the_ready_batches() -> None:
    cam = FakeDvCam([(event_store(T0), [imu_vector([known_imu(T0)]),
                                        imu_vector([known_imu(T0 + 1000)])])])
    dev = dv_camera(cam)
    assert dev.read_imu() is None  # nothing ready yet
    ev = dev.read()
    assert ev is not None and ev["t"].tolist() == [T0 + 10 * i for i in range(5)]
    imu = dev.read_imu()
    assert imu is not None and imu["t"].tolist() == [T0, T0 + 1000]
    assert dev.read_imu() is None
    # a camera without an IMU stream is never asked
    cam2 = FakeDvCam([(event_store(T0), [imu_vector([known_imu(T0)])])])
    dev2 = dv_camera(cam2, has_imu=False)
    dev2.read()
    assert dev2.read_imu() is None and len(cam2.imu_ready) == 1


# ------------------------------------------------------------------ the source
def test_imu_batches_travel_with_the_events_on_their_clock() -> None:
    # GIVEN a dv camera streaming 1 ms event packets and a 1 kHz IMU whose batches come
    # with the packets, the first starting 3 ms before the first event, the last reaching
    # 2 ms past the last event
    steps = []
    for k in range(6):
        t = T0 + 3000 + k * 1000  # events of packet k: t .. t + 40
        first_j = 0 if k == 0 else k + 3  # the first batch also the 3 ms before the events
        imus = [known_imu(T0 + 1000 * j) for j in range(first_j, k + 4)]
        steps.append((event_store(t), [imu_vector(imus)]))
    steps.append((None, [imu_vector([known_imu(T0 + 1000 * j) for j in range(9, 11)])]))
    cam = FakeDvCam(steps)
    src = CameraSource(CameraConfig(), device_factory=lambda c: dv_camera(cam),
                       clock_us=lambda: T0, sleep=lambda s: None)
    # WHEN it is read
    out = run_camera(src, 6)
    # THEN every sample read before the last batch is delivered once, in time order, in SI
    # units, each in the first batch that ends after it
    got = all_imu(out)
    assert got["t"].tolist() == [T0 + 1000 * j for j in range(9)]
    want = dv_imu_samples(imu_vector([known_imu(T0 + 1000 * j) for j in range(9)]))
    np.testing.assert_array_equal(got, want)
    assert (out[0].imu["t"] < out[0].t_begin_us).sum() == 3  # before the first event
    for b in out:
        assert (b.imu["t"] < b.t_end_us).all()
    assert [len(b.imu) for b in out] == [4, 1, 1, 1, 1, 1]
    snap = src.snapshot()
    assert snap is not None
    assert (snap["gauges"]["imu_samples"], snap["gauges"]["imu_dropped"]) == (9, 0)


class _ImuDevice(FakeDevice):
    """FakeDevice with read_imu(): ``imus[i]`` is returned with read ``i`` (device time)."""

    def __init__(self, packets: list, imus: list, clock: FakeClock | None = None) -> None:
        super().__init__(packets)
        self.imus = list(imus)
        self.clock = clock

    def read(self):
        if self.clock is not None:
            self.clock.advance(1000)
        return super().read()

    def read_imu(self):
        return self.imus.pop(0) if self.imus else None


def imu_at(*t_us: int) -> np.ndarray:
    n = len(t_us)
    return make_imu(list(t_us), np.tile([0.0, 0.0, 9.8], (n, 1)), np.zeros((n, 3)),
                    np.full(n, 25.0))


def test_a_clock_step_moves_the_imu_with_the_events() -> None:
    # GIVEN a device whose clock resets an hour back between two packets, the IMU samples
    # of each read on that same device clock
    hour = 3_600_000_000
    clock = FakeClock(T0)
    packets = [packet(T0 + 1000), packet(T0 + 2000), packet(T0 + 3000 - hour),
               packet(T0 + 4000 - hour)]
    imus = [imu_at(T0 + 900, T0 + 1020), imu_at(T0 + 1900, T0 + 2020),
            imu_at(T0 + 2900 - hour, T0 + 3020 - hour), imu_at(T0 + 3900 - hour)]
    dev = _ImuDevice(packets, imus, clock)
    src = CameraSource(CameraConfig(), device_factory=lambda c: dev,
                       clock_us=lambda: clock.wall, monotonic_us=lambda: clock.mono,
                       sleep=lambda s: clock.advance(int(s * 1e6)))
    out = run_camera(src, 4)
    # THEN the samples after the reset are shifted by the events' offset: in the stream,
    # none dropped, in time order
    assert src.counters["clock_steps"] == 1
    got = all_imu(out)
    assert len(got) == 7 and src.imu_counters == {"imu_samples": 7, "imu_dropped": 0}
    shift = int(out[2].events["t"][0]) - (T0 + 3000 - hour)
    assert got["t"].tolist()[4:] == [T0 + 2900 - hour + shift, T0 + 3020 - hour + shift,
                                     T0 + 3900 - hour + shift]
    assert all(np.diff(got["t"]) > 0)
    assert out[-1].t_end_us - out[0].t_begin_us < 10_000


def test_pending_imu_goes_with_the_outage_batches() -> None:
    # GIVEN a camera lost after a read whose IMU reached 2 ms past its last event
    first = _ImuDevice([packet(1000), RuntimeError("USB transfer failed")],
                       [imu_at(990, 1030, 1500, 3000)])
    second = _ImuDevice([packet(9000)], [imu_at(8990, 9010)])
    devices = [first, second]
    clock = iter([5000, 10**9])
    src = CameraSource(CameraConfig(reconnect_initial_s=0.5), device_factory=lambda c:
                       devices.pop(0), clock_us=lambda: next(clock), sleep=lambda s: None)
    out = run_camera(src, 2)
    # THEN the outage's empty batch carries the samples of its interval
    assert [len(b) for b in out] == [5, 0, 5]
    assert [b.imu["t"].tolist() for b in out] == [[990, 1030], [1500, 3000], [8990, 9010]]


def test_late_or_far_future_samples_are_dropped_and_counted() -> None:
    clock = FakeClock(T0)
    packets = [packet(T0 + 1000), packet(T0 + 2000), packet(T0 + 3000)]
    imus = [imu_at(T0 + 1000, T0 + 1030),
            imu_at(T0 + 1010, T0 + 1500, T0 + 50_000_000),  # older than delivered; a day-like jump
            imu_at(T0 + 2500)]
    dev = _ImuDevice(packets, imus, clock)
    src = CameraSource(CameraConfig(), device_factory=lambda c: dev,
                       clock_us=lambda: clock.wall, monotonic_us=lambda: clock.mono,
                       sleep=lambda s: None)
    out = run_camera(src, 3)
    assert all_imu(out)["t"].tolist() == [T0 + 1000, T0 + 1030, T0 + 1500, T0 + 2500]
    assert src.imu_counters == {"imu_samples": 4, "imu_dropped": 2}


def test_a_device_without_imu_gives_no_imu_and_no_imu_gauges() -> None:
    dev = FakeDevice([packet(1000), packet(2000)])
    src = CameraSource(CameraConfig(), device_factory=lambda c: dev, clock_us=lambda: 0,
                       sleep=lambda s: None)
    out = run_camera(src, 2)
    assert all(len(b.imu) == 0 for b in out)
    snap = src.snapshot()
    assert snap is not None and not any(k.startswith("imu") for k in snap["gauges"])
