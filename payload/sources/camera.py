"""Live event camera (iniVation DAVIS346 / DVXplorer) through dv-processing.

``CameraSource(cfg)`` discovers the cameras (``dv_processing.io.camera.discover()``; a bare
``open()`` with none attached raises ``IndexError``), opens the one named by
``camera.serial`` or the first, applies the biases / on-chip filters of
:class:`~payload.config.schema.CameraConfig`, and yields :class:`EventBatch` es with the
sensor's own resolution. Timestamps are the device's µs (dv-processing adds the Unix-epoch
offset, so they are wall-clock aligned).

Disconnects: a read that raises, a device that stops running, or (optional) no events for
``stall_timeout_s`` count as a disconnect. It is logged, counted (``counters``), and the
camera is re-opened with doubling back-off while the iteration goes on: during the outage
empty batches covering the elapsed wall time are yielded so the pipeline keeps ticking
(health, telemetry). Events older than the last delivered batch after a re-open are counted
as ``stale_after_reopen`` and dropped; events of a packet at the previous packet's last
timestamp (a tie the driver cut) are moved 1 µs on into the new batch and counted
(``tied_events_moved``). The disconnect path is tested with an injected fake
device (``device_factory``), since no camera is attached to the test machines.

Clock steps: dv-processing aligns device time to the host's wall clock when it opens the
camera, and companion computers step that clock (NTP or GPS time arriving after boot, often
by hours or years). A re-open after such a step, or a device timestamp reset, moved the
stream's time by the step: back, every event was dropped as stale until the new clock caught
up (a blind payload for as long as the step); ahead, one empty batch spanned the step and
the loop sliced it into 2 ms packages for minutes. Stream time is therefore checked against
the monotonic clock: a packet whose first event is more than ``CLOCK_STEP_US`` older than
the stream, or newer than the stream plus the monotonic time elapsed, is moved (with every
later event) to continue the stream (``clock_steps``), and outage batches follow the
monotonic clock when the wall clock jumped.

Quiet scene: a connected camera may give no events for a while (a still night scene, a lens
cap, on-chip filters removing everything). Stream time then stood still: the last events
waited in the packager for the next packet, tracks did not coast, health and stage counters
driven by stream time stalled, and a camera quiet from the start never let ``payload run``
arm. Now, once ``idle_tick_s`` of monotonic time has passed without a batch, an empty batch
moves stream time on (``idle_batches``), from the last batch's end to the device's clock now
less ``idle_margin_s``. Device time now is estimated from below, on the monotonic clock as
the outage batches and the clock-step check read it: each read proves the device's clock
past its last event, and the read with the least delay (a busy scene's packets come ~1 ms
after their last event) plus the monotonic time since, less ``IDLE_DRIFT_PPM`` of it (the
device's crystal drifting from the host's over a long quiet spell), is the estimate. Before
any event it is the host's wall clock, to which dv-processing set the device's clock when it
opened it (as after a re-open); a clock step starts it afresh. The margin is there because
events reach the host late: libcaer commits a packet every 10 ms of device time, and in a
quiet scene the device's time reaches it only in 32.8 ms timestamp-wrap steps, so a lone
event can be read ~45 ms after it happened. Events that still come older than a quiet
batch's end cannot go before it: they are dropped, counted as ``stale_after_idle`` (warned
of once: raise ``camera.idle_margin_s``), and that read becomes the estimate's reference.
The monotonic clock is ``CLOCK_MONOTONIC_RAW``: NTP daemons slew ``CLOCK_MONOTONIC`` by up to
~8 % while they correct the host's clock (chrony's maximum slew rate), which would carry the
estimate that far ahead of the device's crystal.

IMU: when the camera has one (``isImuStreamAvailable()``: DAVIS346's MPU-6x50, DVXplorer's
BMI160), its batches (``getNextImuBatch()``, drained after each event read) travel with the
events (``EventBatch.imu``): dv-processing's g and °/s become m/s² (``STANDARD_GRAVITY_MPS2``)
and rad/s, temperature °C; the timestamps are the device's µs with the Unix-epoch offset, the
events' clock, and move with the events on a clock step. A batch takes the samples read so
far that are before its end (a sample read after the batch of its time goes with the next
one). Samples older than one already delivered, or ahead of the stream by more than a clock
step, are dropped; ``imu_samples`` / ``imu_dropped`` appear in the snapshot's gauges once
the device has given samples.
"""

from __future__ import annotations

import datetime
import logging
import re
import time
from collections.abc import Callable, Iterator
from typing import Any, Protocol

import numpy as np

from payload.config.schema import CameraConfig, NoiseFilterKind
from payload.errors import CameraError
from payload.events import EVENT_DTYPE, EventArray, EventBatch, Sensor
from payload.imu import (
    ImuArray,
    concat_imu,
)
from payload.records import RecordingInfo
from payload.sources._camera_imu import IMU_MAX_BATCHES_PER_READ, ImuQueue, dv_imu_samples
from payload.sources.base import SourceBase

log = logging.getLogger(__name__)


class CameraDevice(Protocol):
    """What the source needs from a device (dv-processing camera or a test fake)."""

    name: str
    width_px: int
    height_px: int

    def read(self) -> EventArray | None:
        """Next packet of events (EVENT_DTYPE, sorted), or None when none is ready."""

    def is_running(self) -> bool: ...

    def close(self) -> None: ...


def _discover() -> list[Any]:
    try:
        import dv_processing as dv
    except ImportError as exc:
        raise CameraError(f"dv-processing is not installed ({exc}); pip install dv-processing") \
            from None
    try:
        return list(dv.io.camera.discover())
    except Exception as exc:  # libusb failing to start surfaces as dv's RuntimeError
        raise CameraError(f"camera discovery failed: {_dv_message(exc)}") from None


def _dv_message(exc: BaseException) -> str:
    """The message of a dv-processing error without the C++ source location and stack trace
    that it carries (twenty lines that hid the one saying what went wrong)."""
    lines = []
    for line in str(exc).splitlines():
        if line.startswith("Stacktrace:"):
            break
        if not re.match(r"^\S+\(\d+\): ", line) and line.strip():  # "file.hpp(94): func()"
            lines.append(line.strip())
    return "; ".join(lines) or type(exc).__name__


def _describe(desc: Any) -> str:
    """A discovered camera as the operator can tell it: model, serial, USB bus and address."""
    model = getattr(getattr(desc, "cameraModel", None), "name", "camera")
    serial = getattr(desc, "serialNumber", "") or "unreadable (no USB permission?)"
    bus, addr = getattr(desc, "busNumber", "?"), getattr(desc, "devAddress", "?")
    return f"{model} serial {serial} (USB bus {bus} address {addr})"


_OPEN_HINT = ("a camera that is found but cannot be opened is usually a permission problem "
              "(install iniVation's udev rules) or another program holding it")


class DvCamera:
    """A dv-processing camera with the config's biases and filters applied."""

    def __init__(self, cfg: CameraConfig) -> None:
        import dv_processing as dv

        found = _discover()
        if not found:
            raise CameraError(
                "no event camera found: dv_processing.io.camera.discover() lists none "
                "(check the USB cable, power, and the iniVation udev rules)")
        if cfg.serial:
            match = [d for d in found if getattr(d, "serialNumber", "") == cfg.serial]
            if not match:
                have = "; ".join(_describe(d) for d in found)
                raise CameraError(f"camera.serial = {cfg.serial!r}: no such camera attached; "
                                  f"attached: {have}")
            desc = match[0]
        else:
            desc = found[0]
        # any failure from opening to the last setting (a USB transfer failing while the
        # camera re-enumerates after a re-plug) is the camera's: a CameraError, which the
        # re-open loop retries, where dv's RuntimeError from a setting ended the flight
        try:
            cam = dv.io.camera.open(desc)
        except Exception as exc:
            raise CameraError(f"camera {_describe(desc)} found but cannot be opened: "
                              f"{_dv_message(exc)} ({_OPEN_HINT})") from None
        try:
            res = cam.getEventResolution()
            if res is None:
                raise CameraError(f"camera {_describe(desc)} has no event stream")
            self.name = str(cam.getCameraName())
            self.width_px, self.height_px = int(res[0]), int(res[1])
            self.has_imu = bool(cam.isImuStreamAvailable())
            _apply_settings(cam, cfg)
            self._filter: Any = None
            window = datetime.timedelta(microseconds=cfg.noise_filter_window_us)
            if cfg.noise_filter is NoiseFilterKind.BACKGROUND_ACTIVITY:
                self._filter = dv.noise.BackgroundActivityNoiseFilter(res, window)
            elif cfg.noise_filter is NoiseFilterKind.FAST_DECAY:
                self._filter = dv.noise.FastDecayNoiseFilter(res, window)
        except CameraError:
            raise
        except Exception as exc:
            raise CameraError(f"camera {_describe(desc)} opened but could not be set up: "
                              f"{_dv_message(exc)}") from None
        self._cam = cam
        self.filtered_events = 0

    def read(self) -> EventArray | None:
        store = self._cam.getNextEventBatch()
        if store is None or store.isEmpty():
            return None
        if self._filter is not None:
            n_in = store.size()
            self._filter.accept(store)
            store = self._filter.generateEvents()
            self.filtered_events += n_in - store.size()
        arr = store.numpy()
        # dv's (timestamp, x, y, polarity) has EVENT_DTYPE's layout: reinterpret, no copy
        return np.ascontiguousarray(arr).view(EVENT_DTYPE)

    def read_imu(self) -> ImuArray | None:
        """The IMU samples dv-processing has ready (device time, SI units), or None."""
        if not self.has_imu:
            return None
        parts = []
        for _ in range(IMU_MAX_BATCHES_PER_READ):
            batch = self._cam.getNextImuBatch()
            if batch is None or len(batch) == 0:
                break
            parts.append(dv_imu_samples(batch))
        return concat_imu(parts) if parts else None

    def is_running(self) -> bool:
        return bool(self._cam.isRunning())

    def close(self) -> None:
        self._cam = None


_DAVIS_KEYS = ("bias_diff_coarse", "bias_diff_fine", "bias_on_coarse", "bias_on_fine",
               "bias_off_coarse", "bias_off_fine", "bias_refr_coarse", "bias_refr_fine")
_DVX_KEYS = ("dvx_contrast_on", "dvx_contrast_off")


def _apply_settings(cam: Any, cfg: CameraConfig) -> None:
    """Biases and on-chip filters for the model the camera turns out to be. Settings the
    camera cannot take (another model's, a coarse bias without its fine half) are named in a
    warning: they were skipped in silence, and the flight ran on the device defaults."""
    import dv_processing as dv

    davis = isinstance(cam, dv.io.camera.DAVIS)
    dvx = isinstance(cam, dv.io.camera.DVXplorer)
    ignored = [k for k in _DAVIS_KEYS if not davis and getattr(cfg, k) >= 0]
    ignored += [k for k in ("hw_background_activity_us", "hw_refractory_us")
                if not davis and getattr(cfg, k)]
    ignored += [k for k in _DVX_KEYS if not dvx and getattr(cfg, k) >= 0]
    if davis:
        cf = dv.io.camera.DAVIS.Davis346BiasCF
        for bias, name, coarse, fine in (
            (cf.Diff, "diff", cfg.bias_diff_coarse, cfg.bias_diff_fine),
            (cf.On, "on", cfg.bias_on_coarse, cfg.bias_on_fine),
            (cf.Off, "off", cfg.bias_off_coarse, cfg.bias_off_fine),
            (cf.Refractory, "refr", cfg.bias_refr_coarse, cfg.bias_refr_fine),
        ):
            if coarse >= 0 and fine >= 0:
                cam.setDavis346BiasCoarseFine(bias, coarse, fine)
            elif coarse >= 0 or fine >= 0:  # dv sets a bias's coarse and fine together
                ignored.append(f"bias_{name}_{'coarse' if coarse >= 0 else 'fine'} (set "
                               f"bias_{name}_{'fine' if coarse >= 0 else 'coarse'} too)")
        if cfg.hw_background_activity_us:
            cam.setBackgroundActivityFilter(max(1, cfg.hw_background_activity_us // 250))
        if cfg.hw_refractory_us:
            cam.setRefractoryPeriodFilter(max(1, cfg.hw_refractory_us // 250))
    elif dvx:
        if cfg.dvx_contrast_on >= 0:
            cam.setContrastThresholdOn(cfg.dvx_contrast_on)
        if cfg.dvx_contrast_off >= 0:
            cam.setContrastThresholdOff(cfg.dvx_contrast_off)
    if ignored:
        log.warning("camera %s does not take %s: left at the device default",
                    cam.getCameraName(), ", ".join(f"camera.{k}" for k in ignored))


# Device time runs with real time; packets arrive within milliseconds (dv-processing's
# buffer holds at most ~1 s under a stalled loop), so a disagreement of a second with the
# monotonic clock is a clock step, not latency.
CLOCK_STEP_US = 1_000_000

# The device's crystal and the host's are each off by up to ~50-100 ppm (the usual ratings):
# the estimate of device time (module docstring) runs slower than the monotonic clock by
# both, so that it stays behind a device clock running slow however long a quiet spell lasts
# (a 100 ppm drift is 60 ms, more than the margin, after ten quiet minutes). Its price: a
# quiet stream falls behind by 0.2 ms a second from the last packet (12 ms in a minute).
IDLE_DRIFT_PPM = 200

# CLOCK_MONOTONIC_RAW where the platform has it (Linux): not slewed by NTP (module docstring)
_MONO_CLOCK = getattr(time, "CLOCK_MONOTONIC_RAW", time.CLOCK_MONOTONIC)


def _monotonic_raw_us() -> int:
    return time.clock_gettime_ns(_MONO_CLOCK) // 1000


class CameraSource(SourceBase):
    """Live events as a :class:`~payload.sources.base.Source` (see the module docstring)."""

    def __init__(
        self,
        cfg: CameraConfig | None = None,
        device_factory: Callable[[CameraConfig], CameraDevice] | None = None,
        clock_us: Callable[[], int] = lambda: time.time_ns() // 1000,
        sleep: Callable[[float], None] = time.sleep,
        monotonic_us: Callable[[], int] = _monotonic_raw_us,
    ) -> None:
        self.cfg = cfg or CameraConfig()
        self._factory: Callable[[CameraConfig], CameraDevice] = device_factory or DvCamera
        self._clock_us = clock_us
        self._mono_us = monotonic_us
        self._sleep = sleep
        self._offset_us = 0  # added to device time after a clock step
        self._filtered_before = 0  # events dv's noise filter removed on earlier devices
        self._mono_at_t_end = 0  # monotonic time when stream time was (estimated) at _t_end
        # (stream µs, monotonic µs): the device's clock was known past that time then (an
        # event read, a re-open); the quiet batches' estimate of device time starts there
        self._dev_ref: tuple[int, int] | None = None
        self._mono_at_yield = 0  # monotonic time of the last batch yielded
        self._end_from_idle = False  # _t_end is a quiet batch's, not events' or an outage's
        self._dev: CameraDevice | None = self._factory(self.cfg)
        dev = self._dev
        self._sensor = Sensor(dev.width_px, dev.height_px, dev.name)
        self._info = RecordingInfo(source_kind="camera", sensor_name=dev.name,
                                   width_px=dev.width_px, height_px=dev.height_px)
        self.counters: dict[str, int] = {"disconnects": 0, "reopen_attempts": 0, "reopens": 0,
                                         "stale_after_reopen": 0, "clock_steps": 0,
                                         "tied_events_moved": 0, "idle_batches": 0,
                                         "stale_after_idle": 0}
        self._closed = False
        self._t_end: int | None = None  # end of the last delivered batch
        self._last_event_end: int | None = None  # end of the last batch with events
        self._imu = ImuQueue()  # the device's IMU samples on the stream clock, not yet delivered

    def _disconnected(self, why: str) -> None:
        self.counters["disconnects"] += 1
        self._filtered_before += int(getattr(self._dev, "filtered_events", 0))
        log.warning("camera %s disconnected (%s); re-opening with back-off", self._sensor.name,
                    why)
        if self._dev is not None:
            try:
                self._dev.close()
            except Exception:  # a dead device may fail to close; it is being replaced
                log.debug("closing the dead camera failed", exc_info=True)
        self._dev = None

    def _reopen(self, t_end: int) -> Iterator[EventBatch]:
        """Re-open with doubling delays; yields empty batches for the outage."""
        delay = self.cfg.reconnect_initial_s
        failures = 0
        mono_ref = self._mono_at_t_end if self._t_end is not None else None  # mono at t_end
        while not self._closed:
            self._sleep(delay)
            now = self._clock_us()
            mono = self._mono_us()
            if mono_ref is not None and abs((now - t_end) - (mono - mono_ref)) > CLOCK_STEP_US:
                now = t_end + (mono - mono_ref)  # the wall clock stepped
            if now > t_end:
                yield EventBatch(np.empty(0, EVENT_DTYPE), self._sensor, t_end, now,
                                 imu=self._take_imu(now))
                t_end = now
                mono_ref = mono
            self.counters["reopen_attempts"] += 1
            try:
                dev = self._factory(self.cfg)
            except CameraError as exc:
                failures += 1
                limit = self.cfg.reconnect_max_attempts
                if limit and failures >= limit:
                    raise CameraError(f"camera lost and not re-opened after {failures} "
                                      f"attempts: {exc}") from None
                log.info("camera re-open failed (%s); next try in %.2f s", exc, delay)
                delay = min(delay * 2, self.cfg.reconnect_max_s)
                continue
            if (dev.width_px, dev.height_px) != (self._sensor.width_px, self._sensor.height_px):
                dev.close()
                raise CameraError(f"re-opened camera is {dev.width_px}x{dev.height_px}, the "
                                  f"run started with {self._sensor.width_px}x"
                                  f"{self._sensor.height_px}")
            self._dev = dev
            self.counters["reopens"] += 1
            log.warning("camera %s re-opened after %d attempt(s)", dev.name, failures + 1)
            self._set_t_end(t_end, mono)
            self._dev_ref = (t_end, mono)  # the new device's clock is set to the wall clock
            return

    def __iter__(self) -> Iterator[EventBatch]:
        self._t_end = self._last_event_end = None
        last_event_wall = time.monotonic()
        self._mono_at_yield = self._mono_us()
        while not self._closed:
            if self._dev is None:
                yield from self._reopen(self._t_end if self._t_end is not None
                                        else self._clock_us())
                last_event_wall = time.monotonic()
                self._mono_at_yield = self._mono_us()
                continue
            read_imu = getattr(self._dev, "read_imu", None)
            try:
                ev = self._dev.read()
                imu = read_imu() if read_imu is not None else None
                running = self._dev.is_running()
            except Exception as exc:  # USB errors surface as RuntimeError or worse
                self._disconnected(f"read failed: {exc}")
                continue
            if ev is not None and len(ev):
                ev = self._continue_clock(ev)  # first: a clock step moves this read's IMU too
            if imu is not None and len(imu):
                self._queue_imu(imu)
            if ev is None or len(ev) == 0:
                if not running:
                    self._disconnected("device stopped running")
                elif (self.cfg.stall_timeout_s
                      and time.monotonic() - last_event_wall > self.cfg.stall_timeout_s):
                    self._disconnected(f"no events for {self.cfg.stall_timeout_s} s")
                elif (idle := self._idle_batch()) is not None:
                    yield idle
                else:
                    self._sleep(self.cfg.poll_sleep_s)
                continue
            last_event_wall = time.monotonic()
            if self._t_end is not None and int(ev["t"][0]) < self._t_end:
                if self._t_end == self._last_event_end:
                    # a packet may begin at the previous one's last timestamp (ties cut by
                    # the driver's packet size): those events are not stale, but their
                    # batch is gone; they move 1 µs on, to the new batch's start
                    tied = ev["t"] == self._t_end - 1
                    if tied.any():
                        ev = ev.copy()
                        ev["t"][tied] = self._t_end
                        self.counters["tied_events_moved"] += int(tied.sum())
                keep = ev["t"] >= self._t_end
                stale = int(len(ev) - keep.sum())
                if self._end_from_idle:
                    self._stale_after_idle(stale)
                    if stale:  # the estimate ran ahead of the device: this read is the bound
                        self._dev_ref = (int(ev["t"][-1]) + 1, self._mono_us())
                else:
                    self.counters["stale_after_reopen"] += stale
                ev = ev[keep]
                if not len(ev):
                    continue
            t0 = int(ev["t"][0]) if self._t_end is None else self._t_end
            t1 = int(ev["t"][-1]) + 1
            mono = self._mono_us()
            self._set_t_end(t1, mono)
            self._note_device_time(t1, mono)
            self._last_event_end = t1
            self._mono_at_yield = mono
            yield EventBatch(ev, self._sensor, t0, t1, imu=self._take_imu(t1))

    def _note_device_time(self, t_us: int, mono_us: int) -> None:
        """An event read at monotonic ``mono_us`` ended at stream time ``t_us``: the device's
        clock was past it then. It becomes the reference of the quiet batches when it is
        the tighter bound: events read with less delay than the reference's (a busy scene's
        packets come ~1 ms after their last event, a lone event up to ~45 ms)."""
        if self._dev_ref is None or t_us >= self._device_now_us(self._dev_ref, mono_us):
            self._dev_ref = (t_us, mono_us)

    @staticmethod
    def _device_now_us(ref: tuple[int, int], mono_us: int) -> int:
        """Device time at ``mono_us``, from below: the reference plus the monotonic time
        since, less ``IDLE_DRIFT_PPM`` of it."""
        t_us, mono_ref = ref
        dt = mono_us - mono_ref
        return t_us + dt - dt * IDLE_DRIFT_PPM // 1_000_000

    def _idle_batch(self) -> EventBatch | None:
        """The empty batch of a quiet camera (module docstring), once ``idle_tick_s`` has
        passed since the last batch: from its end to the device's clock now (from below)
        less the margin. None when it is not due, or would not move the stream on."""
        tick_us = round(self.cfg.idle_tick_s * 1e6)
        mono = self._mono_us()
        if not tick_us or mono - self._mono_at_yield < tick_us:
            return None
        margin_us = round(self.cfg.idle_margin_s * 1e6)
        ref = self._dev_ref
        if ref is None:
            # no event yet: the device's clock is the host's wall clock (dv-processing set it
            # so on opening); after a clock step, the stream's end at its read
            ref = ((self._clock_us(), mono) if self._t_end is None
                   else (self._t_end, self._mono_at_t_end))
        t_end = self._device_now_us(ref, mono) - margin_us
        # the first batch of a stream quiet from the start covers the tick before it
        t_begin = self._t_end if self._t_end is not None else t_end - tick_us
        if t_end <= t_begin:
            return None
        batch = EventBatch(np.empty(0, EVENT_DTYPE), self._sensor, t_begin, t_end,
                           imu=self._take_imu(t_end))
        self._dev_ref = ref
        # stream time (as _continue_clock and the outage batches read it) was at t_end a
        # margin ago
        self._t_end, self._mono_at_t_end = t_end, mono - margin_us
        self._end_from_idle = True
        self._mono_at_yield = mono
        self.counters["idle_batches"] += 1
        return batch

    def _stale_after_idle(self, n: int) -> None:
        if n and not self.counters["stale_after_idle"]:
            log.warning("camera %s: %d event(s) came older than the end of the quiet batch "
                        "before them and were dropped (counted as stale_after_idle); raise "
                        "camera.idle_margin_s (%.3f s)", self._sensor.name, n,
                        self.cfg.idle_margin_s)
        self.counters["stale_after_idle"] += n

    def _queue_imu(self, imu: ImuArray) -> None:
        """Device-time samples onto the stream clock (the events' offset), held for the next
        batch; those ahead of the stream by more than a clock step are dropped."""
        horizon = (None if self._t_end is None else
                   self._t_end + (self._mono_us() - self._mono_at_t_end) + CLOCK_STEP_US)
        self._imu.put(imu, self._offset_us, horizon)

    def _take_imu(self, t_end_us: int) -> ImuArray:
        return self._imu.take(t_end_us)

    @property
    def imu_counters(self) -> dict[str, int]:
        """``imu_samples`` delivered and ``imu_dropped`` (late, far ahead, or overflowing)."""
        return self._imu.counters

    @property
    def camera_state(self) -> str:
        """``lost`` from a disconnect until the camera is re-opened, else ``ok``."""
        return "lost" if self._dev is None and not self._closed else "ok"

    def snapshot(self) -> dict[str, Any] | None:
        """Drops (``stale_after_reopen``, ``stale_after_idle``; ``noise_filter``: removed by
        dv-processing's filter when ``camera.noise_filter`` asks for one) and the link's
        counters (disconnects, re-opens, clock steps, quiet batches) for the log."""
        c = dict(self.counters)
        dropped = {"stale_after_reopen": c.pop("stale_after_reopen"),
                   "stale_after_idle": c.pop("stale_after_idle")}
        filtered = self._filtered_before + int(getattr(self._dev, "filtered_events", 0))
        if filtered:
            dropped["noise_filter"] = filtered
        if any(self._imu.counters.values()):
            c.update(self._imu.counters)
        return {"stage": "source", "dropped": dropped, "gauges": c}

    def _set_t_end(self, t_end: int, mono_us: int) -> None:
        """The stream's end, ``t_end``, from events read (or the wall clock, at a re-open)
        at monotonic ``mono_us``."""
        self._t_end = t_end
        self._mono_at_t_end = mono_us
        self._end_from_idle = False

    def _continue_clock(self, ev: EventArray) -> EventArray:
        """Device time + offset; a clock step (see the module docstring) re-bases the offset so
        that this packet ends now on the stream's clock."""
        if self._t_end is not None:
            first = int(ev["t"][0]) + self._offset_us
            last = int(ev["t"][-1]) + self._offset_us
            elapsed = self._mono_us() - self._mono_at_t_end
            if (first < self._t_end - CLOCK_STEP_US
                    or first > self._t_end + elapsed + CLOCK_STEP_US):
                target_first = self._t_end + max(0, elapsed - (last - first))
                shift = target_first - first
                self._offset_us += shift
                self.counters["clock_steps"] += 1
                self._dev_ref = None  # on the clock before the step
                log.warning("camera clock stepped by %.3f s (device time reset or host clock "
                            "changed); stream time continues from %d us", -shift / 1e6,
                            target_first)
        if self._offset_us:
            ev = ev.copy()  # the device's buffer is not ours to change
            ev["t"] += self._offset_us
        return ev

    def close(self) -> None:
        self._closed = True
        if self._dev is not None:
            self._dev.close()
            self._dev = None

