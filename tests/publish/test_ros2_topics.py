"""The ROS 2 topics (``payload.publish.ros2``), seen the way an rmw_zenoh node sees them.

No ROS 2 install runs here, so the ROS side is written from rmw_zenoh's conventions: a plain
zenoh session in this process subscribes to the key an rmw_zenoh subscription computes from
its topic, DDS type name and the type hash ROS 2 generates for vision_msgs 4.1's
Detection2DArray (the constant below, as printed by a ROS install: ``ros2 interface`` /
``rosidl`` type description), decodes the attachment with zenoh's own ``ext`` deserialiser
and the CDR with rosbags, and parses the graph's liveliness tokens with rmw_zenoh's rules
(``Entity::make``, ``keyexpr_to_qos``). The payload stand-in is another process.
"""

from __future__ import annotations

import threading
import time

import pytest
import zenoh
from zenoh.ext import Int64, UInt8, z_deserialize

from payload.config.schema import ZenohConfig
from payload.errors import ConfigError, PublishError
from payload.publish.ros2 import Ros2Node, check_ros_name, default_namespace, typestore
from payload.publish.zenoh_pub import ZenohPublisher
from payload.track import Track, TrackStatus
from tests.publish._procs import free_port, start_publisher

# RIHS01 of vision_msgs/msg/Detection2DArray (vision_msgs 4.1, ROS 2 Jazzy), from a ROS install
ROS_TYPE_HASH = "RIHS01_214274120007f4a683866481336b70310268cfa107aebe9d594a6acf75bda968"
# and of std_msgs/msg/String, the key rmw_zenoh's own docs show for /chatter
STRING_HASH = "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18"
# of sensor_msgs/msg/CompressedImage (ROS 2 Jazzy's installed CompressedImage.json)
IMAGE_HASH = "RIHS01_15640771531571185e2efc8a100baf923961a4d15d5569652e6cb6691e8e371a"
DDS_TYPE = "vision_msgs::msg::dds_::Detection2DArray_"
IMAGE_DDS_TYPE = "sensor_msgs::msg::dds_::CompressedImage_"
_COV = ((1.0, 0.0, 0.0, 0.0), (0.0, 1.0, 0.0, 0.0), (0.0, 0.0, 1.0, 0.0), (0.0, 0.0, 0.0, 1.0))


def test_type_hash_is_the_one_ros2_generates():
    store = typestore()
    assert store.hash_rihs01("std_msgs/msg/String") == STRING_HASH  # the hasher itself
    assert store.hash_rihs01("vision_msgs/msg/Detection2DArray") == ROS_TYPE_HASH
    assert store.hash_rihs01("sensor_msgs/msg/CompressedImage") == IMAGE_HASH


def test_only_reported_tracks_are_listed_with_their_boxes():
    node = Ros2Node(0, "payload", "/uas/d1", "cam", "z1")
    assert node.tracks.topic == "/uas/d1/payload/tracks"
    assert node.frames.topic == "/uas/d1/payload/frames/compressed"

    def track(tid: int, status: TrackStatus, box: tuple[float, float, float, float]) -> Track:
        cx, cy = (box[0] + box[2]) / 2, (box[1] + box[3]) / 2
        return Track(tid, 0, (cx, cy, 0.0, 0.0), _COV, box, status, 3, 10, score=0.5)

    tracks = [track(1, TrackStatus.CONFIRMED, (10, 20, 30, 60)),
              track(2, TrackStatus.TENTATIVE, (0, 0, 4, 4)),
              track(3, TrackStatus.COASTING, (100, 50, 110, 54)),
              track(4, TrackStatus.DELETED, (1, 1, 2, 2))]
    cdr = node.encode_tracks(tracks, 1_700_000_000_123_456_789)
    msg = typestore().deserialize_cdr(cdr, "vision_msgs/msg/Detection2DArray")
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (1_700_000_000, 123_456_789)
    assert msg.header.frame_id == "cam"
    assert [d.id for d in msg.detections] == ["1", "3"]
    d = msg.detections[0]
    assert (d.bbox.center.position.x, d.bbox.center.position.y) == (20.0, 40.0)
    assert (d.bbox.size_x, d.bbox.size_y) == (20.0, 40.0)
    assert d.results[0].hypothesis.class_id == "intruder"
    assert d.results[0].hypothesis.score == 0.5
    assert d.results[0].pose.pose.orientation.w == 1.0
    assert cdr[:4] == b"\x00\x01\x00\x00"  # CDR little endian encapsulation header
    img = typestore().deserialize_cdr(node.encode_jpeg(b"\xff\xd8 jpeg", 5_000_000_001),
                                      "sensor_msgs/msg/CompressedImage")
    assert img.format == "jpeg" and bytes(img.data) == b"\xff\xd8 jpeg"
    assert (img.header.stamp.sec, img.header.stamp.nanosec) == (5, 1)


@pytest.mark.parametrize("name, why", [
    ("uas/x", "must start with '/'"),
    ("/uas-1", "not a valid ROS name"),
    ("/uas/1st", "not a valid ROS name"),
    ("/uas//x", "not a valid ROS name"),
])
def test_bad_names_are_refused_by_name(name, why):
    with pytest.raises(PublishError, match=why):
        check_ros_name(name, "namespace")
    with pytest.raises(ConfigError, match="zenoh.ros2_namespace"):
        ZenohConfig(ros2_namespace=name)


@pytest.mark.parametrize("prefix, vehicle, ns", [
    ("uas", "uas1", "/uas/uas1"),
    ("uas", "uas-1", "/uas/uas_1"),
    ("fleet.north", "7", "/fleet_north/_7"),
    ("uas", "drone ä", "/uas/drone__"),
])
def test_the_default_namespace_is_a_valid_ros_name_for_any_vehicle(prefix, vehicle, ns):
    # a vehicle named like a callsign ("uas-1") must not stop the publisher at start
    assert default_namespace(prefix, vehicle) == ns
    check_ros_name(ns, "namespace")


@pytest.mark.timeout(60)
def test_a_publisher_for_a_vehicle_named_with_a_dash_starts_its_ros2_node():
    # before: "/uas/uas-1" raised PublishError when the session opened
    port = free_port()
    cfg = ZenohConfig(listen=(f"tcp/127.0.0.1:{port}",), ros2_tracks=True)
    with ZenohPublisher(cfg, "uas-1", handle_sigterm=False) as pub:
        assert pub._ros2 is not None and pub._ros2.namespace == "/uas/uas_1"
        assert pub._ros2.tracks.key.startswith("0/uas/uas_1/payload/tracks/")


def _parse_token(key: str) -> dict[str, str]:
    """rmw_zenoh's Entity::make: at least 9 non-empty parts, 13 for a publisher."""
    parts = key.split("/")
    assert len(parts) >= 9 and all(parts), key
    assert parts[0] == "@ros2_lv"
    names = ["admin", "domain", "zid", "nid", "id", "entity", "enclave", "namespace", "node",
             "topic", "type", "hash", "qos"]
    d = dict(zip(names, parts, strict=False))
    for k in ("enclave", "namespace", "node", "topic", "type", "hash"):
        if k in d:
            d[k] = d[k].replace("%", "/")
    return d


def _qos_ok(qos: str) -> bool:
    """rmw_zenoh's keyexpr_to_qos: 6 ':' parts; history, deadline, lifespan 2 ',' parts each,
    liveliness 3; empty = default, numbers otherwise."""
    parts = qos.split(":")
    if len(parts) < 6:
        return False
    sizes = [(parts[2], 2), (parts[3], 2), (parts[4], 2), (parts[5], 3)]
    if any(len(p.split(",")) < n for p, n in sizes):
        return False
    fields = [parts[0], parts[1], *parts[2].split(","), *parts[3].split(","),
              *parts[4].split(","), *parts[5].split(",")]
    return all(f == "" or f.isdigit() for f in fields)


@pytest.mark.timeout(60)
def test_a_ros2_subscriber_gets_the_tracks_and_finds_the_publisher_in_the_graph():
    # GIVEN a payload stand-in (its own process) publishing tracks with ros2_tracks on, domain 7
    port = free_port()
    pub = start_publisher(port, "tv", ros2=True)
    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("connect/endpoints", f'["tcp/127.0.0.1:{port}"]')
    conf.insert_json5("scouting/multicast/enabled", "false")
    session = zenoh.open(conf)
    got: list[tuple[bytes, bytes | None, float]] = []
    images: list[bytes] = []
    lock = threading.Lock()

    def on_sample(s: zenoh.Sample) -> None:
        att = s.attachment.to_bytes() if s.attachment is not None else None
        with lock:
            got.append((s.payload.to_bytes(), att, time.time()))

    def on_image(s: zenoh.Sample) -> None:
        with lock:
            images.append(s.payload.to_bytes())

    # the keys rmw_zenoh subscriptions to /uas/tv/payload/tracks and .../frames/compressed
    # compute
    key = f"7/uas/tv/payload/tracks/{DDS_TYPE}/{ROS_TYPE_HASH}"
    sub = session.declare_subscriber(key, on_sample)
    sub_img = session.declare_subscriber(
        f"7/uas/tv/payload/frames/compressed/{IMAGE_DDS_TYPE}/{IMAGE_HASH}", on_image)
    try:
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline:
            with lock:
                if len(got) >= 3 and images:
                    break
            time.sleep(0.05)
        # THEN samples arrive on that key, each a Detection2DArray of the reported track
        with lock:
            samples = list(got)
        assert len(samples) >= 3, f"{len(samples)} ROS 2 samples in 20 s"
        store = typestore()
        seqs = []
        for payload, att, t_recv in samples:
            msg = store.deserialize_cdr(payload, "vision_msgs/msg/Detection2DArray")
            assert [d.id for d in msg.detections] == ["7"]  # the tentative track 8 is not
            d = msg.detections[0]
            assert (d.bbox.center.position.x, d.bbox.size_x) == (10.0, 10.0)
            assert d.results[0].hypothesis.score == 0.75
            stamp = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
            assert abs(stamp - t_recv) < 5.0  # ROS time: the wall clock, not stream time
            # ... with rmw_zenoh's attachment, read by zenoh's own deserialiser
            assert att is not None
            seq, ts_ns, gid = z_deserialize(tuple[Int64, Int64, list[UInt8]], zenoh.ZBytes(att))
            assert len(gid) == 16 and abs(ts_ns * 1e-9 - t_recv) < 5.0
            seqs.append(seq)
        assert seqs == list(range(seqs[0], seqs[0] + len(seqs))) and seqs[0] >= 1
        # AND the event frames arrive as JPEG CompressedImages
        with lock:
            assert images, "no ROS 2 image in 20 s"
            img = store.deserialize_cdr(images[-1], "sensor_msgs/msg/CompressedImage")
        assert img.format == "jpeg" and bytes(img.data[:2]) == b"\xff\xd8"

        # AND the graph (liveliness tokens) shows the node and its publisher
        tokens = [r.ok.key_expr for r in session.liveliness().get("@ros2_lv/7/**", timeout=5)
                  if r.ok is not None]
        parsed = [_parse_token(str(k)) for k in tokens]
        nodes = [p for p in parsed if p["entity"] == "NN"]
        pubs = [p for p in parsed if p["entity"] == "MP"]
        assert [(p["namespace"], p["node"]) for p in nodes] == [("/uas/tv", "payload")]
        got_pubs = sorted((p["topic"], p["type"], p["hash"]) for p in pubs)
        assert got_pubs == [("/uas/tv/payload/frames/compressed", IMAGE_DDS_TYPE, IMAGE_HASH),
                            ("/uas/tv/payload/tracks", DDS_TYPE, ROS_TYPE_HASH)]
        assert all(p["zid"] == nodes[0]["zid"] and _qos_ok(p["qos"]) for p in pubs)
        assert len({p["id"] for p in parsed}) == 3  # node and publishers: distinct entity ids
    finally:
        sub.undeclare()
        sub_img.undeclare()
        session.close()
        if pub.poll() is None:
            pub.kill()
        pub.wait(5)
