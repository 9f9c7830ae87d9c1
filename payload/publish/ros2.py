"""The track list and the event frames as ROS 2 topics on rmw_zenoh's keys:
``vision_msgs/msg/Detection2DArray`` and ``sensor_msgs/msg/CompressedImage``.

rmw_zenoh (the ROS 2 middleware on zenoh, Jazzy and later) needs no bridge: a ROS 2 node
whose ``RMW_IMPLEMENTATION`` is ``rmw_zenoh_cpp`` and that reaches the payload's zenoh
session (directly or through its router) subscribes to the topic like any other. What this
module reproduces of rmw_zenoh's wire conventions (``docs/design.md`` and
``liveliness_utils.cpp`` of ros2/rmw_zenoh):

- data key ``<domain_id>/<topic without its leading slash>/<DDS type name>/<type hash>``,
  e.g. ``0/uas/drone1/payload/tracks/vision_msgs::msg::dds_::Detection2DArray_/RIHS01_2142...``;
- payload: the message in CDR, little endian, with its 4-byte encapsulation header
  (``rosbags`` serialises it);
- attachment: sequence number (int64, from 1), source timestamp (int64 ns since the epoch)
  and the publisher's 16-byte gid, in zenoh's ``ext`` serialisation (``<qqB16s``);
- graph: liveliness tokens ``@ros2_lv/<domain>/<zid>/<nid>/<id>/NN/<enclave>/<ns>/<node>``
  for the node and ``.../MP/.../<topic>/<type>/<hash>/<qos>`` for the publisher, ``/``
  mangled to ``%``, so ``ros2 node list`` and ``ros2 topic list`` show them. The QoS field is
  rmw_zenoh's encoding of the default profile (reliable, volatile, keep last 10).

The type hashes (REP 2016's RIHS01) are computed by ``rosbags``: from vision_msgs 4.1's
message definitions below, and from rosbags' own Jazzy sensor_msgs; both are checked in the
tests against the hashes a ROS 2 install gives.

Each message lists the tracks an operator is shown (confirmed and coasting), one
``Detection2D`` each: ``id`` the track id, ``bbox`` the box in sensor pixels (centre and
size), one hypothesis with ``class_id`` ``"intruder"`` and the track's score. The pose of the
hypothesis is left at zero: the tracks' ground positions are not in the header's camera
frame; they stay on the JSON tracks and MAVLink. ``header.stamp`` is the wall clock when the
list was produced (ROS time), ``header.frame_id`` the config's camera frame. A frame's
``CompressedImage`` is the same JPEG the zenoh frame message carries (format ``jpeg``).
"""

from __future__ import annotations

import hashlib
import itertools
import re
import struct
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from payload._rosmsgs import make_typestore
from payload.errors import PublishError
from payload.track import Track

MSG_TYPE = "vision_msgs/msg/Detection2DArray"
IMAGE_TYPE = "sensor_msgs/msg/CompressedImage"
CLASS_ID = "intruder"
# rmw_zenoh's QoS field for the default profile: every component at its default is empty
QOS_DEFAULT = "::,:,:,:,,"
ATTACHMENT = struct.Struct("<qqB16s")  # zenoh ext: int64, int64, then a 16-byte sequence
GID_BYTES = 16

# vision_msgs 4.1 (ROS 2 Humble to Rolling), comments dropped: they do not enter the hash
_MSG_DEFS = {
    "vision_msgs/msg/Point2D": "float64 x\nfloat64 y\n",
    "vision_msgs/msg/Pose2D": "vision_msgs/Point2D position\nfloat64 theta\n",
    "vision_msgs/msg/BoundingBox2D": "vision_msgs/Pose2D center\nfloat64 size_x\n"
                                     "float64 size_y\n",
    "vision_msgs/msg/ObjectHypothesis": "string class_id\nfloat64 score\n",
    "vision_msgs/msg/ObjectHypothesisWithPose": "ObjectHypothesis hypothesis\n"
                                                "geometry_msgs/PoseWithCovariance pose\n",
    "vision_msgs/msg/Detection2D": "std_msgs/Header header\nObjectHypothesisWithPose[] results\n"
                                   "BoundingBox2D bbox\nstring id\n",
    "vision_msgs/msg/Detection2DArray": "std_msgs/Header header\nDetection2D[] detections\n",
}

_NAME_TOKEN = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")


def check_ros_name(name: str, what: str, *, absolute: bool = True) -> None:
    """Raise :class:`PublishError` unless ``name`` is a valid ROS 2 name (``/``-separated
    tokens of letters, digits and underscores, none starting with a digit)."""
    body = name[1:] if absolute and name.startswith("/") else name
    if absolute and not name.startswith("/"):
        raise PublishError(f"ROS 2 {what} {name!r} must start with '/'")
    if body == "" and absolute:
        return  # the root namespace
    if not all(_NAME_TOKEN.match(tok) for tok in body.split("/")):
        raise PublishError(f"ROS 2 {what} {name!r} is not a valid ROS name: tokens of letters, "
                           "digits and underscores, not starting with a digit, between '/'")


def ros_token(text: str) -> str:
    """``text`` as one ROS name token: every character outside ``[A-Za-z0-9_]`` becomes
    ``_``, and a leading digit (or an empty text) gets a ``_`` in front. A vehicle named
    ``uas-1`` is thus the node namespace ``/uas/uas_1`` instead of a refused start."""
    tok = re.sub(r"[^A-Za-z0-9_]", "_", text)
    return tok if tok and not tok[0].isdigit() else "_" + tok


def default_namespace(key_prefix: str, vehicle: str) -> str:
    """The node's namespace when ``zenoh.ros2_namespace`` is empty: ``/<key_prefix>/<vehicle>``
    with each part made a valid ROS token (:func:`ros_token`)."""
    return f"/{ros_token(key_prefix)}/{ros_token(vehicle)}"


def typestore() -> Any:
    """A Jazzy typestore with vision_msgs registered (rosbags ships std/geometry msgs)."""
    return make_typestore("ROS2_JAZZY", _MSG_DEFS)


def mangle(name: str) -> str:
    """rmw_zenoh's liveliness-key form of a name: ``/`` -> ``%``."""
    return name.replace("/", "%")


class Ros2Publication:
    """One topic of the node: its data key, liveliness token, gid and attachments.

    :param node: the node that publishes it.
    :param topic: absolute topic name.
    :param msg_type: ROS 2 type name, e.g. ``vision_msgs/msg/Detection2DArray``.
    :param entity_id: the publisher's id within the session (unique, > 0: 0 is the node).
    """

    def __init__(self, node: Ros2Node, topic: str, msg_type: str, entity_id: int) -> None:
        check_ros_name(topic, "topic")
        self.topic = topic
        self.msg_type = msg_type
        pkg, _, name = msg_type.split("/")
        self.dds_type = f"{pkg}::msg::dds_::{name}_"
        self.type_hash: str = node.store.hash_rihs01(msg_type)
        self.key = f"{node.domain_id}/{topic.strip('/')}/{self.dds_type}/{self.type_hash}"
        self.token = (f"{node.prefix}/{entity_id}/MP/%/{mangle(node.namespace)}/{node.name}/"
                      f"{mangle(topic)}/{self.dds_type}/{self.type_hash}/{QOS_DEFAULT}")
        self.gid = hashlib.blake2b(self.token.encode(), digest_size=GID_BYTES).digest()
        self._seq = itertools.count(1)

    def attachment(self, wall_time_ns: int | None = None) -> bytes:
        """The next sample's attachment: sequence number, source timestamp, gid."""
        ts = time.time_ns() if wall_time_ns is None else int(wall_time_ns)
        return ATTACHMENT.pack(next(self._seq), ts, GID_BYTES, self.gid)


class Ros2Node:
    """The payload as a ROS 2 node: its liveliness token and the CDR encoding of its two
    topics, ``<namespace>/payload/tracks`` (Detection2DArray) and
    ``<namespace>/payload/frames/compressed`` (``sensor_msgs/msg/CompressedImage``, JPEG: the
    image_transport "compressed" name of the ``.../frames`` image). No zenoh objects: the
    publisher declares them on its own session.

    :param domain_id: ROS_DOMAIN_ID of the ROS 2 side.
    :param name: the node's name.
    :param namespace: the node's namespace (absolute).
    :param frame_id: ``header.frame_id`` of every message.
    :param zid: the zenoh session id (``str(session.info.zid())``).
    """

    def __init__(self, domain_id: int, name: str, namespace: str, frame_id: str,
                 zid: str) -> None:
        check_ros_name(namespace, "namespace")
        check_ros_name(name, "node name", absolute=False)
        if "/" in name:
            raise PublishError(f"ROS 2 node name {name!r} must not contain '/'")
        if not 0 <= domain_id <= 232:
            raise PublishError(f"ROS 2 domain id {domain_id} outside 0..232")
        self.domain_id = domain_id
        self.name = name
        self.namespace = namespace
        self.frame_id = frame_id
        self.store = typestore()
        self.prefix = f"@ros2_lv/{domain_id}/{zid}/0"
        self.token = f"{self.prefix}/0/NN/%/{mangle(namespace)}/{name}"
        base = namespace.rstrip("/")
        self.tracks = Ros2Publication(self, f"{base}/{name}/tracks", MSG_TYPE, 1)
        self.frames = Ros2Publication(self, f"{base}/{name}/frames/compressed", IMAGE_TYPE, 2)
        c = self.store.types
        self._t = {n.rsplit("/", 1)[1]: c[n] for n in (
            "std_msgs/msg/Header", "builtin_interfaces/msg/Time", MSG_TYPE, IMAGE_TYPE,
            "vision_msgs/msg/Detection2D", "vision_msgs/msg/ObjectHypothesisWithPose",
            "vision_msgs/msg/ObjectHypothesis", "vision_msgs/msg/BoundingBox2D",
            "vision_msgs/msg/Pose2D", "vision_msgs/msg/Point2D",
            "geometry_msgs/msg/PoseWithCovariance", "geometry_msgs/msg/Pose",
            "geometry_msgs/msg/Point", "geometry_msgs/msg/Quaternion")}
        t = self._t
        self._zero_pose = t["PoseWithCovariance"](
            pose=t["Pose"](position=t["Point"](x=0.0, y=0.0, z=0.0),
                           orientation=t["Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0)),
            covariance=np.zeros(36, dtype=np.float64))
        # rosbags builds each serialiser on first use (~20 ms): not in the sender's first send
        self.encode_tracks((), 0)
        self.encode_jpeg(b"", 0)

    def _header(self, stamp_ns: int) -> Any:
        sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
        t = self._t
        return t["Header"](stamp=t["Time"](sec=sec, nanosec=nsec), frame_id=self.frame_id)

    def encode_tracks(self, tracks: Sequence[Track], stamp_ns: int) -> bytes:
        """CDR of the Detection2DArray listing the reported ``tracks``."""
        t = self._t
        header = self._header(stamp_ns)
        dets = []
        for tr in tracks:
            if not tr.is_reported:
                continue
            x0, y0, x1, y1 = tr.box_px
            hyp = t["ObjectHypothesisWithPose"](
                hypothesis=t["ObjectHypothesis"](class_id=CLASS_ID, score=float(tr.score)),
                pose=self._zero_pose)
            bbox = t["BoundingBox2D"](
                center=t["Pose2D"](position=t["Point2D"](x=(x0 + x1) / 2, y=(y0 + y1) / 2),
                                   theta=0.0),
                size_x=float(x1 - x0), size_y=float(y1 - y0))
            dets.append(t["Detection2D"](header=header, results=[hyp], bbox=bbox,
                                         id=str(tr.track_id)))
        msg = t["Detection2DArray"](header=header, detections=dets)
        return bytes(self.store.serialize_cdr(msg, MSG_TYPE))

    def encode_jpeg(self, jpeg: bytes, stamp_ns: int) -> bytes:
        """CDR of a CompressedImage holding one event frame's JPEG."""
        msg = self._t["CompressedImage"](header=self._header(stamp_ns), format="jpeg",
                                         data=np.frombuffer(jpeg, dtype=np.uint8))
        return bytes(self.store.serialize_cdr(msg, IMAGE_TYPE))
