"""Config sections of the outputs: MCAP recorder, MAVLink, zenoh, event frames, alert rules.

Part of the one config schema: ``payload.config.schema`` re-exports every name.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

from payload.config._loader import check_endpoints, check_key_chunk, check_name, param
from payload.errors import ConfigError, PublishError


class Compression(str, Enum):
    NONE = "none"
    LZ4 = "lz4"
    ZSTD = "zstd"


class FrameFormat(str, Enum):
    """How the recorder stores event frames handed over as arrays."""

    JPEG = "jpeg"  # foxglove.CompressedImage
    PNG = "png"  # foxglove.CompressedImage, lossless
    RAW = "raw"  # foxglove.RawImage rgb8/mono8


@dataclass(frozen=True)
class RecorderConfig:
    enabled: bool = param(True, doc="write an MCAP log")
    record_events: bool = param(True, doc="log raw events (big: 8 B/event)")
    compression: Compression = param(Compression.LZ4, doc="lz4 keeps up with 12 Mev/s; zstd is smaller")
    zstd_level: int = param(1, lo=1, hi=19,
                            doc="zstd level 1 compresses ~95 Mev/s for 2 % more bytes than "
                                "the library's level 3 (~30 Mev/s, below the 25 Mev/s budget)")
    chunk_size_bytes: int = param(4 * 1024 * 1024, lo=64 * 1024, hi=256 * 1024 * 1024,
                                  doc="MCAP chunk size; a crash loses at most one chunk")
    queue_max_items: int = param(256, lo=1, hi=100_000,
                                 doc="bounded queue to the writer thread; full = counted drop in "
                                     "flight, a wait in offline runs (pacing fast, sim/file)")
    drain_period_s: float = param(0.02, lo=0.0, hi=0.25,
                                  doc="the writer thread takes what is queued at most this "
                                      "often (wall s): waking it per item (~4 per package, "
                                      "~1500/s at 2 Mev/s) cost the loop a thread hand-off "
                                      "and a GIL switch each; 20 ms holds ~50 items, well "
                                      "inside queue_max_items; 0 = wake per item")
    stats_period_s: float = param(1.0, lo=0.1, hi=60.0, doc="stage counters period")
    thread_nice: int = param(0, lo=0, hi=19,
                             doc="run the writer thread this much nicer than the process "
                                 "(Linux), so that on contended cores it yields to the "
                                 "processing loop. Off: at 10 the 2 Mev/s A/B on the loaded "
                                 "2-core VM gave loop run-queue wait 3.8 -> 2.5 s of 12 and "
                                 "package p99 ~170-260 -> 70-115 ms, but with no core free "
                                 "the writer starved: 15 % of the raw events dropped at the "
                                 "12 Mev/s peak, 35-45 % in runs as fast as possible "
                                 "(queue_full_events, counted). For flights where the log may "
                                 "give way to detection and publishing under overload")
    flush_period_s: float = param(0.5, lo=0.05, hi=60.0,
                                  doc="close the chunk being built at least this often (wall "
                                      "s): a kill -9 then loses at most this much plus the "
                                      "queue; 0.5 s keeps the promised 1 s with margin")
    fsync_period_s: float = param(1.0, lo=0.0, hi=60.0,
                                  doc="write the chunk being built and fdatasync the file at "
                                      "least this often (wall s, writer thread), and each file "
                                      "when it is finished: a power cut loses what the page "
                                      "cache held (up to ~30 s of Linux writeback), so 1 s "
                                      "keeps the promised 'all but the last second' (plus the "
                                      "queue) for one sync a second; 0 = never sync (a kill -9 "
                                      "still keeps everything, a power cut does not)")
    rotate_bytes: int = param(0, lo=0, hi=2**50,
                              doc="start the next file <stem>_NNN.mcap once the current one "
                                  "holds this many bytes (0 = off); FAT32 cards stop at 4 GiB")
    rotate_s: float = param(0.0, lo=0.0, hi=86_400.0,
                            doc="start the next file after this much stream time (0 = off), "
                                "so a long flight gives files one can copy and open quickly")
    frame_format: FrameFormat = param(FrameFormat.JPEG,
                                      doc="event frames given as arrays: jpeg (~15 kB at 346x260),"
                                          " png (lossless) or raw rgb8 (270 kB, ~8 MB/s at 30 fps)")
    frame_jpeg_quality: int = param(80, lo=10, hi=100,
                                    doc="JPEG quality of event frames; 80 keeps 1-px events visible")

    def __post_init__(self) -> None:
        if self.rotate_bytes and self.rotate_bytes < self.chunk_size_bytes:
            raise ConfigError("recorder.rotate_bytes", f"must be 0 (off) or at least "
                              f"recorder.chunk_size_bytes ({self.chunk_size_bytes})")


@dataclass(frozen=True)
class MavlinkConfig:
    """MAVLink camera component (payload.publish.mavlink); docs/mavlink.md states the messages."""

    enabled: bool = param(False, doc="off unless a flight config says where the autopilot is")
    connection: str = param("udpin:0.0.0.0:14550",
                            doc="pymavlink string: udpin:/udpout:/tcp:/tcpin:host:port or "
                                "serial '/dev/ttyACM0,57600'; MAVSDK URLs too (udp://:14540, "
                                "serial:///dev/ttyACM0:57600)")
    tcp_dead_after_s: float = param(
        10.0, lo=0.0, hi=600.0,
        doc="tcp:/tcpin: a peer that stops answering without closing (radio cut, GCS laptop "
            "asleep, cable pulled) is declared dead after this long (keepalive + "
            "TCP_USER_TIMEOUT): reconnect / accept again. 10 s outlasts a radio fade "
            "(seconds) and stays far below Linux's ~15 min of retries; 0 = OS defaults")
    system_id: int = param(0, lo=0, hi=255,
                           doc="0 = learn from the autopilot's heartbeat (silent until then)")
    component_id: int = param(100, lo=1, hi=255, doc="MAV_COMP_ID_CAMERA (100); 101-105 for more")
    heartbeat_hz: float = param(1.0, lo=0.1, hi=10.0,
                                doc="1 Hz: GCS drop a component after ~3-5 s without one")
    statustext_rate_hz: float = param(1.0, lo=0.01, hi=50.0,
                                      doc="alerts per second sustained: a 57600-baud radio "
                                          "carries ~100 STATUSTEXT/s shared with telemetry")
    statustext_burst: int = param(5, lo=1, hi=100,
                                  doc="token-bucket depth: several intruders may appear at once")
    alert_queue_max: int = param(64, lo=1, hi=10_000,
                                 doc="bounded alert queue to the MAVLink thread; full = drop")
    statustext_max_delay_s: float = param(
        10.0, lo=0.0, hi=600.0,
        doc="an alert waits (in order) for a token this long at most, then is dropped as "
            "statustext_stale: a burst of intruders still reaches the operator, not minutes late")
    onboard_status_period_s: float = param(5.0, lo=0.0, hi=600.0,
                                           doc="ONBOARD_COMPUTER_STATUS period; 0 = off "
                                               "(slow-changing, ~240 B each)")
    stale_after_s: float = param(
        1.0, lo=0.0, hi=60.0,
        doc="the processing loop hands its tracks over every package (tens of ms): none for "
            "this long (a hung pipeline, a stuck source) and the tracking status goes IDLE, "
            "the TUNNEL track lists stop and the heartbeat says MAV_STATE_CRITICAL until it "
            "does again. 1 s is ~50 packages and 10 track-status periods (no false alarm "
            "from a slow package), short enough that an operator never steers by a frozen "
            "list; 0 = never (the last list is repeated as if live)")
    image_status_interval_s: float = param(0.1, lo=0.01, hi=60.0,
                                           doc="CAMERA_TRACKING_IMAGE_STATUS interval used for a "
                                               "SET_MESSAGE_INTERVAL of 0 (default) and at start")
    geo_status_interval_s: float = param(0.5, lo=0.01, hi=60.0,
                                         doc="CAMERA_TRACKING_GEO_STATUS default interval: "
                                             "geolocation changes slower than the image")
    stream_at_start: bool = param(False,
                                  doc="stream tracking status before a GCS asks: off to save "
                                      "radio bandwidth; the demo config turns it on")
    pick_radius: float = param(0.05, lo=0.0, hi=1.0,
                               doc="TRACK_POINT: a track whose centre is within this normalised "
                                   "distance (or the command's radius) of the point is eligible")
    adsb_enabled: bool = param(False,
                               doc="ADSB_VEHICLE per geolocated confirmed track; off because "
                                   "autopilots with ADS-B avoidance may manoeuvre against them")
    adsb_period_s: float = param(1.0, lo=0.1, hi=60.0, doc="ADSB_VEHICLE period per track")
    adsb_icao_base: int = param(0xFAB000, lo=0, hi=0xFFFF00,
                                doc="synthetic ICAO address block: base + track_id % 256; agree "
                                    "a block with the fleet so it collides with no real aircraft")
    signing_key_path: str = param("", doc="file with the 32-byte MAVLink 2 signing key (raw or "
                                          "64 hex chars); empty = unsigned; never in the repo")
    telemetry_history: int = param(256, lo=1, hi=100_000,
                                   doc="telemetry samples kept for geolocation lookups "
                                       "(~10 s at 25 Hz)")
    telemetry_max_age_s: float = param(
        0.3, lo=0.02, hi=2.0,
        doc="a telemetry sample is made only from a position and an attitude this young "
            "(older: counted stale_position / stale_attitude): 1.5 periods of a 5 Hz "
            "GLOBAL_POSITION_INT (3 at 10 Hz; > a 4 Hz stream's 0.25 s), a held "
            "position <= 3 m behind at 10 m/s; 0.02 = one 50 Hz ATTITUDE period")
    track_list_period_s: float = param(1.0, lo=0.0, hi=60.0,
                                       doc="TUNNEL track-list period (docs/mavlink.md); 1 Hz "
                                           "costs ~150 B/s per 5 tracks; 0 = off")
    track_list_payload_type: int = param(50000, lo=32768, hi=65535,
                                         doc="TUNNEL payload_type of track lists: > 32767 is "
                                             "MAVLink's unregistered (local) range")
    track_list_max: int = param(20, lo=1, hi=255,
                                doc="tracks per list (5 per TUNNEL message); the youngest "
                                    "beyond it are left out (counted track_list_truncated)")


class ZenohMode(str, Enum):
    PEER = "peer"  # talks to peers directly (one payload + one ground app on a link)
    CLIENT = "client"  # goes through a zenoh router (fleet setups)


@dataclass(frozen=True)
class ZenohConfig:
    """zenoh publishing (issue 6): session, key prefix, sender queue and QoS.

    Defaults are loopback-only (listen on 127.0.0.1, no multicast scouting), so a test or the
    demo never talks to a network it did not ask for; a flight config lists the radio's
    address in ``listen`` or the ground router in ``connect``.
    """

    enabled: bool = param(True, doc="publish on zenoh; the loopback default is safe anywhere")
    mode: ZenohMode = param(ZenohMode.PEER, doc="peer (direct) | client (through a router)")
    listen: tuple[str, ...] = param(("tcp/127.0.0.1:7447",),
                                    doc="endpoints the session listens on; 7447 is zenoh's port")
    connect: tuple[str, ...] = param((), doc="endpoints to connect to (a router or ground peer)")
    multicast_scouting: bool = param(False,
                                     doc="UDP multicast discovery: off, it floods shared links "
                                         "and lets tests find each other")
    key_prefix: str = param("uas", doc="keys are <key_prefix>/<vehicle>/payload/<kind>")
    lease_ms: int = param(10_000, lo=500, hi=600_000,
                          doc="link lease: a silent peer is dropped (and its liveliness token "
                              "removed) after this; zenoh's default, shorter leases break "
                              "lossy radio links")
    reconnect_max_ms: int = param(1_000, lo=100, hi=60_000,
                                  doc="retry a lost zenoh.connect endpoint at least this often "
                                      "(from 100 ms, x1.5): zenoh's default 4 s kept the "
                                      "ground blind ~5 s after a restarted router was back")
    queue_tracks: int = param(8, lo=1, hi=10_000,
                              doc="queued track lists; oldest dropped first (newest supersedes)")
    queue_detections: int = param(8, lo=1, hi=10_000, doc="queued detection lists")
    queue_health: int = param(4, lo=1, hi=1_000, doc="queued health reports (1 Hz)")
    alert_history: int = param(
        512, lo=0, hi=100_000,
        doc="alerts kept for a ground station that missed them (radio dropout, started or "
            "restarted late), answered on .../payload/alerts/history?since=<seq>; 512 is "
            "hours of a busy patrol at ~1 kB each; 0 = none")
    queue_alerts: int = param(256, lo=1, hi=100_000,
                              doc="queued alerts: rare and rate-limited, so a large bound "
                                  "never fills unless the link is dead")
    queue_frames: int = param(2, lo=1, hi=1_000,
                              doc="queued frames: the biggest, least important messages; "
                                  "served last and dropped first")
    lists_max_hz: float = param(30.0, lo=0.0, hi=1000.0,
                                doc="track and detection lists sent at most this often, newest "
                                    "wins (replaced lists counted, deletions carried): one per "
                                    "package is ~300/s at 2 Mev/s, whose JSON work in the "
                                    "sender thread competes for the GIL with the loop; 30 Hz "
                                    "matches the frames; 0 = every package")
    frame_max_hz: float = param(10.0, lo=0.1, hi=1000.0,
                                doc="frames published at most this often (a 346x260 JPEG is "
                                    "~10 kB: 100 kB/s fits a telemetry radio's video budget)")
    close_timeout_s: float = param(2.0, lo=0.0, hi=60.0,
                                   doc="close() waits this long for queued messages to go out")
    ros2_tracks: bool = param(False,
                              doc="also publish the track list as a ROS 2 topic "
                                  "(vision_msgs/Detection2DArray on rmw_zenoh's keys, with "
                                  "the node and publisher in the ROS graph): off, since it "
                                  "adds a node to any ROS 2 graph on the same zenoh network")
    ros2_frames: bool = param(False,
                              doc="also publish the event frames as a ROS 2 topic "
                                  "(sensor_msgs/CompressedImage, the same JPEG at "
                                  "frame_max_hz): off, it doubles the frames' bandwidth")
    ros2_domain_id: int = param(0, lo=0, hi=232, doc="ROS_DOMAIN_ID of the ROS 2 side")
    ros2_namespace: str = param("", doc="namespace of the ROS 2 node 'payload' (absolute); "
                                        "'' = /<key_prefix>/<vehicle> (other characters than "
                                        "[A-Za-z0-9_] as '_'); the topic is "
                                        "<namespace>/payload/tracks and .../frames/compressed")
    ros2_frame_id: str = param("event_camera",
                               doc="header.frame_id: the boxes are in this camera's pixels")

    def __post_init__(self) -> None:
        check_name("zenoh.key_prefix", self.key_prefix, "/*$?#")
        check_key_chunk("zenoh.key_prefix", self.key_prefix)
        if self.enabled:  # told at load time, not once the run has warmed up
            check_endpoints("zenoh.connect", self.connect, listen=False)
            if self.mode is ZenohMode.PEER:
                check_endpoints("zenoh.listen", self.listen, listen=True)
        if self.enabled and self.mode is ZenohMode.CLIENT and not self.connect:
            # told at load time, not when the run has started its other sinks
            raise ConfigError("zenoh.connect", "zenoh.mode = 'client' needs a router endpoint "
                                               "here (e.g. [\"tcp/192.168.1.10:7447\"])")
        if self.ros2_namespace:
            from payload.publish.ros2 import check_ros_name  # numpy: only when set
            try:
                check_ros_name(self.ros2_namespace, "namespace")
            except PublishError as exc:
                raise ConfigError("zenoh.ros2_namespace", str(exc)) from None


@dataclass(frozen=True)
class FrameConfig:
    """Event frames for the operator view and the log (seed 000: 33 ms, 30 fps)."""

    enabled: bool = param(True, doc="render event frames")
    period_us: int = param(33_333, lo=1_000, hi=10_000_000,
                           doc="accumulation time per frame: 30 fps as in seed 000")
    saturation_events: int = param(2, lo=1, hi=65_535,
                                   doc="events per pixel and polarity for full colour; 2 shows "
                                       "single noise events at half brightness")
    max_empty_frames: int = param(30, lo=0, hi=100_000,
                                  doc="empty frames emitted across a gap in the stream (1 s at "
                                      "30 fps); longer gaps are skipped and counted")
    jpeg_quality: int = param(80, lo=1, hi=100,
                              doc="cv2 JPEG quality: ~10 kB at 346x260, sharp boxes and text")
    jpeg_max_width_px: int = param(640, lo=16, hi=4096,
                                   doc="operator JPEG downscaled to this width (DAVIS346 kept "
                                       "native, 1280-wide Prophesee sensors halved)")
    draw_tentative: bool = param(False, doc="draw unconfirmed tracks too (debugging)")
    drain_period_s: float = param(0.01, lo=0.0, hi=0.1,
                                  doc="the frame thread takes the queued packages at most "
                                      "this often (wall s): a wake-up per package (~300/s) "
                                      "cost the loop a thread hand-off each; 10 ms is 5 "
                                      "packages (of queue_packages) and a third of a frame")
    thread_nice: int = param(0, lo=0, hi=19,
                             doc="run the frame thread this much nicer than the process "
                                 "(Linux): see recorder.thread_nice; off, since a starved "
                                 "frame thread drops packages from the pictures (counted)")
    queue_packages: int = param(64, lo=1, hi=10_000,
                                doc="packages waiting for the frame thread (~0.1 s of stream at "
                                    "the 2 ms minimum package span); a full queue drops the "
                                    "package from the frames only, counted")


@dataclass(frozen=True)
class AlertConfig:
    """Alert rules (issue 6): which track and health transitions reach the operator."""

    discard_degraded: float = param(0.2, lo=0.0, hi=1.0,
                                    doc="rate control discarding more than this is degraded: the "
                                        "paper shows no accuracy loss up to 20 %")
    discard_recovered: float = param(0.15, lo=0.0, hi=1.0,
                                     doc="recovered below this (hysteresis against flapping)")
    hold_us: int = param(1_000_000, lo=0, hi=600_000_000,
                         doc="a health condition must persist this long before it is reported")
    min_repeat_us: int = param(10_000_000, lo=0, hi=3_600_000_000,
                               doc="one degraded/recovered alert per condition per 10 s; a "
                                   "flapping state is reported once it settles")
    absent_lost_us: int = param(3_000_000, lo=0, hi=600_000_000,
                                doc="an announced track missing from the lists this long is "
                                    "lost even without a DELETED report; 0 = only on DELETED")
    intruder_burst: int = param(5, lo=1, hi=1000,
                                doc="intruder alerts allowed at once (token bucket size)")
    intruder_per_s: float = param(1.0, lo=0.01, hi=1000.0,
                                  doc="intruder alert refill rate: a noise burst cannot flood "
                                      "the operator or the STATUSTEXT link")
    clock_offset_degraded_s: float = param(
        2.0, lo=0.01, hi=86_400.0,
        doc="the host clock this far from the autopilot's GPS time (SYSTEM_TIME) is announced: "
            "log names, MCAP log/publish times and the ground's latencies use it. NTP or GPS "
            "keep it within milliseconds and SYSTEM_TIME over a link jitters by tens of ms; a "
            "companion computer without an RTC boots hours or years off")

    def __post_init__(self) -> None:
        if self.discard_recovered > self.discard_degraded:
            raise ConfigError("alerts.discard_recovered",
                              f"must be <= alerts.discard_degraded ({self.discard_degraded})")
