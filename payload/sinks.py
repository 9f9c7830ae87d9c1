"""Where package results go: the MCAP log, zenoh, the MAVLink camera component, event
frames and alert rules. Every sink is fed from the processing loop through calls that only
enqueue (each sink has its own thread and bounded queue and counts what it drops), so a slow
radio or disk never stalls detection. A sink that raises is counted, disabled and reported in
health as degraded; detection and the other sinks go on.

The background threads (the recorder's writer, the frame renderer) can run nicer than the
loop (``recorder.thread_nice``, ``frames.thread_nice``; off by default): where cores are
contended they then yield to the processing loop and to the zenoh and MAVLink threads on the
latency path, and drop (counted) what they cannot keep up with.

A recorder that stops (disk full) is reported at once as one PAYLOAD_DEGRADED alert
(:meth:`Sinks.on_recorder_failure`); detection and publishing go on. MAVLink traffic in and
out is logged on ``/mavlink/in`` and ``/mavlink/out``; telemetry that comes over the MAVLink
link (``on_link_telemetry``) on ``/vehicle/location``.
"""

from __future__ import annotations

import json
import math
import os
import sys
import time
from collections.abc import Callable, Sequence
from typing import Any

from payload.alerts import Alert
from payload.config import PayloadConfig
from payload.detection import Detection
from payload.events import EventBatch, Sensor
from payload.frames import EventFrameRenderer
from payload.frames.worker import FrameWorker
from payload.publish.alerts import AlertRules
from payload.publish.messages import Health
from payload.recording.writer import McapRecorder
from payload.records import RecordingInfo, TelemetrySample
from payload.stage import StageStats
from payload.track import Track, TrackStatus

ALERTS_TOPIC = "/alerts"
ALERT_SCHEMA = "uas_payload.Alert"
TRACKS_TOPIC = "/tracks"
TRACKS_SCHEMA = "uas_payload.TrackList"
HEALTH_TOPIC = "/health"
HEALTH_SCHEMA = "uas_payload.Health"
MAVLINK_SCHEMA = "uas_payload.MavlinkMessage"
VEHICLE_LOCATION_TOPIC = "/vehicle/location"
ALERTS_KEPT = 1000  # alerts kept for the run summary (every one is logged and published)


def renice_thread(native_id: int | None, increment: int) -> int | None:
    """Make one thread ``increment`` nicer than it is (Linux threads are tasks with their own
    nice value; raising it needs no privilege). Returns the new nice value, or None where the
    OS has no per-thread priority or refuses: the thread then keeps running as it was."""
    # elsewhere a thread id is no process id: setpriority would hit another process
    if increment <= 0 or native_id is None or not sys.platform.startswith("linux"):
        return None
    try:
        nice = min(19, os.getpriority(os.PRIO_PROCESS, native_id) + increment)
        os.setpriority(os.PRIO_PROCESS, native_id, nice)
        return nice
    except OSError:
        return None


def _position(s: TelemetrySample) -> dict[str, float]:
    """Health's ``vehicle_position``: where the ground draws the vehicle."""
    return {"t_us": float(s.t_us), "lat_deg": s.lat_deg, "lon_deg": s.lon_deg,
            "alt_m": s.alt_m, "yaw_deg": math.degrees(s.yaw_rad)}


class Sinks:
    """All outputs of one run. Build, ``start()``, feed, ``close()``."""

    def __init__(
        self,
        cfg: PayloadConfig,
        sensor: Sensor,
        info: RecordingInfo,
        recorder: McapRecorder | None,
        config_json: str,
        echo: Callable[[str], None] = lambda s: None,
    ) -> None:
        self.cfg = cfg
        self.sensor = sensor
        self.info = info
        self.recorder = recorder
        self.echo = echo
        self.stats = StageStats("sinks")
        # the first ALERTS_KEPT alerts, for the run summary; alerts_total counts them all (a
        # flight of hours at the intruder rate limit raises tens of thousands)
        self.alerts_sent: list[Alert] = []
        self.alerts_total = 0
        self._position: TelemetrySample | None = None  # the latest telemetry, for health
        self._wall0 = time.monotonic()
        self._config_json = config_json
        self.frames = EventFrameRenderer(cfg.frames, sensor) if cfg.frames.enabled else None
        self.frame_worker: FrameWorker | None = None  # started by start(): frames off the loop
        # direct use (not started): the last package's side data, for the last partial frame
        self._frames_last: tuple[Sequence[Detection], Sequence[Track], tuple[Any, ...]] = (
            (), (), ())
        self._closed = False
        self.rules = AlertRules(cfg.alerts)
        self.zenoh: Any = None
        self.mavlink: Any = None
        self._failed: dict[str, str] = {}
        self._last_t_us = 0  # stream time of the latest package (MAVLink log records)
        # niceness given to the background threads (None: the OS refused or has no per-thread
        # priority); the latency-path threads (zenoh sender, MAVLink) keep the loop's
        self.thread_nice: dict[str, int | None] = {}

    def start(self) -> None:
        """Open the links (errors here are configuration errors: raised, run not started)."""
        if self.frames is not None:
            self.frame_worker = FrameWorker(self.frames, self._frame_out,
                                            self.cfg.frames.queue_packages,
                                            self.cfg.frames.drain_period_s)
            self.thread_nice["frames"] = renice_thread(self.frame_worker.thread_id,
                                                       self.cfg.frames.thread_nice)
        if self.recorder is not None and hasattr(self.recorder, "thread_id"):
            self.thread_nice["recorder"] = renice_thread(self.recorder.thread_id,
                                                         self.cfg.recorder.thread_nice)
        if self.cfg.zenoh.enabled:
            from payload.publish.zenoh_pub import ZenohPublisher

            # the runner owns SIGTERM (stop, then close everything in order)
            self.zenoh = ZenohPublisher(self.cfg.zenoh, self.cfg.run.vehicle,
                                        handle_sigterm=False)
            self.zenoh.set_config_json(self._config_json)
            self.echo(f"zenoh: publishing on {', '.join(self.cfg.zenoh.listen) or 'peers'} "
                      f"under {self.cfg.zenoh.key_prefix}/{self.cfg.run.vehicle}/payload/*")
        if self.cfg.mavlink.enabled:
            from payload.publish.mavlink.component import MavlinkCamera

            self.mavlink = MavlinkCamera(self.cfg.mavlink, self.sensor,
                                         storage_path=self.cfg.run.out_dir,
                                         keep_in_view=self.cfg.keep_in_view)
            self.mavlink.set_camera(self.info.camera)
            if self.info.origin_lat_deg is not None and self.info.origin_lon_deg is not None:
                self.mavlink.set_origin(self.info.origin_lat_deg, self.info.origin_lon_deg)
            if self.recorder is not None:
                rec = self.recorder

                def log_mavlink(direction: str, msg: dict[str, Any]) -> None:
                    # runs on the MAVLink thread; the recorder's queue is thread-safe
                    rec.write_json(f"/mavlink/{direction}", MAVLINK_SCHEMA, self._last_t_us,
                                   msg)

                self.mavlink.on_message = log_mavlink
            self.mavlink.start()
            sys_id = self.cfg.mavlink.system_id
            self.echo(f"mavlink: camera component {self.cfg.mavlink.component_id} on "
                      f"{self.cfg.mavlink.connection}, system id "
                      f"{sys_id if sys_id else 'learnt from the autopilot heartbeat'}")

    # -- per slice / package ----------------------------------------------------------------

    def _guard(self, name: str, fn: Callable[[], None]) -> None:
        if name in self._failed:
            return
        try:
            fn()
        except Exception as exc:  # a broken sink must not stop detection
            self._failed[name] = f"{type(exc).__name__}: {exc}"
            self.stats.drop(f"sink_failed_{name}")
            self.echo(f"WARNING: sink {name} failed and is disabled: {self._failed[name]}")

    def on_package(self, package: EventBatch, detections: Sequence[Detection],
                   tracks: Sequence[Track], telemetry: Sequence[TelemetrySample]) -> None:
        t_us = package.t_end_us
        self._last_t_us = t_us
        if telemetry:
            self._position = telemetry[-1]
        with self.stats.timed() as io:
            io[:] = [len(package), len(package)]
            # the links first: their hand-off is what the event-to-publish latency waits on
            if self.zenoh is not None:
                self._guard("zenoh", lambda: self.zenoh.publish_detections(t_us, detections))
                if tracks:
                    self._guard("zenoh", lambda: self.zenoh.publish_tracks(t_us, tracks))
            if self.mavlink is not None:
                self._guard("mavlink", lambda: self.mavlink.update(list(tracks), t_us))
            rec = self.recorder
            if rec is not None:
                def log() -> None:
                    if tracks:  # tracks are frozen: JSON built on the recorder thread
                        snap = tuple(tracks)
                        rec.write_json_deferred(TRACKS_TOPIC, TRACKS_SCHEMA, t_us, lambda: {
                            "t_us": t_us, "tracks": [tr.to_json() for tr in snap]})
                    if hasattr(rec, "write_location"):
                        for s in telemetry:
                            rec.write_location(VEHICLE_LOCATION_TOPIC, s.t_us, s.lat_deg,
                                               s.lon_deg, s.alt_m, None)
                        for tr in tracks:
                            if tr.geo is not None and tr.status is TrackStatus.CONFIRMED:
                                rec.write_location("/targets/location", t_us, tr.geo.lat_deg,
                                                   tr.geo.lon_deg, tr.geo.alt_m,
                                                   tr.geo.horizontal_accuracy_m,
                                                   frame_id=f"track_{tr.track_id}")
                self._guard("recorder", log)
            if self.frame_worker is not None:
                self.frame_worker.put(package, detections, tracks, tuple(package.truth[-1:]))
            elif self.frames is not None:  # not started (direct use): render here
                frames = self.frames
                self._frames_last = (detections, tracks, tuple(package.truth[-1:]))
                self._guard("frames", lambda: self._render(frames.process(package, tracks)))
            self._emit(self.rules.on_tracks(t_us, tracks))

    def on_link_telemetry(self, samples: Sequence[TelemetrySample]) -> None:
        """Telemetry received from the autopilot (the source had none): to the map channel."""
        if samples:
            self._position = samples[-1]
        rec = self.recorder
        if rec is None or not samples:
            return

        def log() -> None:
            for s in samples:
                rec.write_location(VEHICLE_LOCATION_TOPIC, s.t_us, s.lat_deg, s.lon_deg,
                                   s.alt_m, None)
        self._guard("recorder", log)

    def on_recorder_failure(self, t_us: int, error: str) -> None:
        """The recorder stopped (e.g. disk full): one PAYLOAD_DEGRADED alert now, everywhere
        (the health reports that follow add no second one)."""
        self.echo(f"WARNING: logging stopped: {error}")
        alert = self.rules.degraded_now("recorder", t_us, f"logging stopped ({error})")
        if alert is not None:
            self._emit_one(alert)

    def _render(self, frames: Sequence[Any]) -> None:
        """Frames rendered on the loop (direct use), with the last package's side data."""
        detections, tracks, truth = self._frames_last
        for frame in frames:
            self._frame_out(frame, detections, tracks, truth)

    def _frame_out(self, frame: Any, detections: Sequence[Detection], tracks: Sequence[Track],
                   truth: tuple[Any, ...]) -> None:
        rec = self.recorder
        if rec is not None and hasattr(rec, "write_frame"):
            def log() -> None:
                rec.write_frame(frame.t_us, frame.jpeg)
                if hasattr(rec, "write_annotations"):
                    # boxes are in sensor pixels, the logged JPEG may be downscaled
                    view_h, view_w = frame.jpeg_shape
                    scale = (view_w / self.sensor.width_px, view_h / self.sensor.height_px)
                    rec.write_annotations(frame.t_us, detections, tracks, truth, scale)
            self._guard("recorder", log)
        if self.zenoh is not None:
            self._guard("zenoh", lambda: self.zenoh.publish_frame(frame))

    def on_health(self, t_us: int, event_rate_hz: float, discard_fraction: float,
                  stages: Sequence[dict[str, Any]], camera_state: str = "none") -> Health:
        """Once per stats period: health to zenoh/MAVLink/log, degraded/recovered alerts."""
        worker = self.frame_worker
        if worker is not None and worker.failed is not None and "frames" not in self._failed:
            self._failed["frames"] = worker.failed
            self.stats.drop("sink_failed_frames")
            self.echo(f"WARNING: sink frames failed and is disabled: {worker.failed}")
        rec_state = "off"
        if self.recorder is not None:
            rec_state = self.recorder.state.value
        health = Health(
            t_us=t_us, event_rate_hz=event_rate_hz, discard_fraction=discard_fraction,
            recorder_state=rec_state, camera_state=camera_state, stages=tuple(stages),
            uptime_s=time.monotonic() - self._wall0,
            extra=self._health_extra(), wall_time_s=time.time(),
            clock_offset_s=None if self.mavlink is None else self.mavlink.clock_offset_s,
            mavlink_send_error=None if self.mavlink is None else self.mavlink.send_failure,
            vehicle_position=None if self._position is None else _position(self._position),
        )
        rec = self.recorder
        if rec is not None:
            self._guard("recorder", lambda: rec.write_json(
                HEALTH_TOPIC, HEALTH_SCHEMA, t_us, {"t_us": t_us, **health.to_json()}))
        if self.zenoh is not None:
            self._guard("zenoh", lambda: self.zenoh.publish_health(health))
            self._guard("zenoh", lambda: self.zenoh.set_status(
                json.loads(json.dumps({"t_us": t_us, **health.to_json()}, default=str))))
        if self.mavlink is not None:
            degraded = (discard_fraction > self.cfg.alerts.discard_degraded
                        or rec_state == "failed" or self.rules.heartbeat_critical)
            self._guard("mavlink", lambda: self.mavlink.set_health(
                {"degraded": degraded, "disk_full": rec_state == "failed"}))
        self._emit(self.rules.on_health(health))
        return health

    def _emit(self, alerts: Sequence[Alert]) -> None:
        for a in alerts:
            self._emit_one(a)

    def _emit_one(self, a: Alert) -> None:
        self.alerts_total += 1
        if len(self.alerts_sent) < ALERTS_KEPT:
            self.alerts_sent.append(a)
        self.echo(f"ALERT [{a.kind.value}] {a.text}")
        rec = self.recorder
        if rec is not None:
            self._guard("recorder", lambda: rec.write_json(
                ALERTS_TOPIC, ALERT_SCHEMA, a.t_us, a.to_json()))
        if self.zenoh is not None:
            self._guard("zenoh", lambda: self.zenoh.publish_alert(a))
        if self.mavlink is not None:
            self._guard("mavlink", lambda: self.mavlink.alert(a))

    def snapshots(self) -> list[dict[str, Any]]:
        out = [self.stats.snapshot(), self.rules.stats.snapshot()]
        if self.frame_worker is not None:
            out.append(self.frame_worker.renderer_snapshot())
            out.append(self.frame_worker.stats.snapshot())
        elif self.frames is not None and hasattr(self.frames, "stats"):
            out.append(self.frames.stats.snapshot())
        if self.zenoh is not None:
            out.append(self.zenoh.stats.snapshot())
        if self.mavlink is not None:
            out.append(self.mavlink.snapshot())
        return out

    def _health_extra(self) -> dict[str, Any]:
        extra: dict[str, Any] = {"failed_sinks": dict(self._failed)}
        if self.mavlink is not None and self.cfg.keep_in_view.enabled:
            # the ground must see when the payload steers the vehicle
            extra["keep_in_view"] = self.mavlink.guidance_snapshot()
        return extra

    def summary(self) -> dict[str, str]:
        """One line per link for the run summary: what was sent, dropped, how fast."""
        out: dict[str, str] = {}
        if self.zenoh is not None:
            st = self.zenoh.stats
            sent = {k[5:]: int(v) for k, v in st.gauges.items() if k.startswith("sent_")}
            out["zenoh"] = (f"sent {sent} on {', '.join(self.cfg.zenoh.listen) or 'peers'}; "
                            f"dropped {dict(st.dropped)}")
        if self.mavlink is not None:
            cam = self.mavlink
            snap = cam.snapshot()
            lat = sorted(cam.send_latencies_s())
            p50 = f"{lat[len(lat) // 2] * 1e3:.1f}" if lat else "-"
            p99 = f"{lat[min(len(lat) - 1, int(len(lat) * 0.99))] * 1e3:.1f}" if lat else "-"
            out["mavlink"] = (f"system {cam.system_id or '?'} component "
                              f"{self.cfg.mavlink.component_id} on {self.cfg.mavlink.connection}:"
                              f" {cam.msgs_out} messages out, {cam.msgs_in} in, "
                              f"telemetry {snap['gauges'].get('telemetry_samples', 0):.0f} "
                              f"samples; update-to-send ms p50 {p50} p99 {p99}; "
                              f"dropped {snap['dropped']}")
            if self.cfg.keep_in_view.enabled:
                k = cam.guidance_snapshot()
                out["keep_view"] = (f"{k['method']}, engaged {k['engagements']} time(s); "
                                    f"commands {k['commands']}, holds "
                                    f"{k['holds']}, refused {k['refused']}, disengaged "
                                    f"{k['disengages']}")
        if self._failed:
            out["failed"] = str(self._failed)
        return out

    def close(self) -> None:
        """Render the last, partial frame, then close the links (idempotent)."""
        if self._closed:
            return
        self._closed = True
        if self.frame_worker is not None:  # first: its last frames go to zenoh and the log
            self.frame_worker.close()
            if self.frame_worker.failed and "frames" not in self._failed:
                self._failed["frames"] = self.frame_worker.failed
                self.stats.drop("sink_failed_frames")
        elif self.frames is not None:  # not started (direct use): the last frame here
            frames = self.frames
            self._guard("frames", lambda: self._render(
                frames.flush(self._frames_last[1])))
        for name in ("mavlink", "zenoh"):
            sink = getattr(self, name)
            if sink is not None:
                try:
                    sink.close()
                except Exception as exc:
                    self.echo(f"WARNING: closing {name}: {exc}")
