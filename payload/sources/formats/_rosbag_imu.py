"""ROS bags' ``sensor_msgs/Imu``: which topic goes with the events, and the messages'
decoding (compiled, ``_rosbag_kernels.decode_imu``) into IMU samples; see the
:mod:`payload.sources.formats.rosbag` docstring for the rules."""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

import numpy as np

from payload.errors import SourceError
from payload.imu import ImuArray, make_imu, sort_imu
from payload.sources.formats import _rosbag_kernels as K

log = logging.getLogger("payload.sources.formats.rosbag")
IMU_MSGTYPE = "sensor_msgs/msg/Imu"


def decode_imu(raws: list[bytes], ros2: bool, shift_us: int) -> tuple[ImuArray, int]:
    """(the samples of the raw Imu messages, time-sorted, with ``shift_us`` added to their
    stamps; the number of messages that did not decode, which are left out)."""
    sizes = np.fromiter((len(r) for r in raws), np.int64, len(raws))
    ends = np.cumsum(sizes)
    buf = np.frombuffer(b"".join(raws), np.uint8)
    n = len(raws)
    t = np.zeros(n, np.int64)
    a = np.zeros((n, 3), np.float64)
    g = np.zeros((n, 3), np.float64)
    ok = np.zeros(n, np.bool_)
    bad = int(K.decode_imu(buf, ends - sizes, ends, ros2, t, a, g, ok))
    if bad:
        t, a, g = t[ok], a[ok], g[ok]
    return sort_imu(make_imu(t + shift_us, a, g)), bad


def stamp_us(stamp: Any) -> int:
    """A builtin_interfaces/Time (ROS 1 time as rosbags gives it) in µs, as the kernels do."""
    return int(stamp.sec) * 1_000_000 + int(stamp.nanosec) // 1000


def choose_imu_topic(path: Path, conns: list[Any], event_topic: str,
                      wanted: str | None) -> str | None:
    """The Imu topic read with ``event_topic`` (see the module docstring), or None."""
    topics: dict[str, int] = {}
    for c in conns:
        topics[c.topic] = topics.get(c.topic, 0) + int(c.msgcount)
    if wanted is not None:
        if wanted == "":
            return None
        if wanted not in topics:
            raise SourceError(f"{path}: no {IMU_MSGTYPE} topic {wanted!r}; Imu topics: "
                              f"{', '.join(sorted(topics)) or 'none'}")
        return wanted
    ns = event_topic.rsplit("/", 1)[0] + "/"
    near = [t for t in topics if t.startswith(ns)] if ns != "/" else []
    if near:
        return max(sorted(near), key=lambda t: topics[t])
    if len(topics) == 1:
        return next(iter(topics))
    if topics:
        log.info("%s: Imu topics %s, none under %s: IMU not read (pass imu_topic=)", path,
                 ", ".join(sorted(topics)), ns)
    return None
