"""ROS bags: ``sensor_msgs/Imu`` samples travel with the events, on the events' clock.

The bags are written here with ``rosbags`` (ROS 1 and ROS 2): dvs arrays and ``mono``
packets carry ROS time (the IMU's header stamps as they are), EVT2 packets the sensor
clock (the IMU is moved onto it by the packets' header stamps).
"""

from __future__ import annotations

import functools
import sqlite3
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from payload.errors import SourceError
from payload.events import EventArray
from payload.imu import IMU_DTYPE
from payload.sources.formats import _rosbag_kernels as K
from payload.sources.formats import rosbag
from payload.sources.formats.rosbag import DVS_ARRAY, EVENT_PACKET, IMU_MSGTYPE, typestore
from payload.sources.registry import open_file
from tests.conftest import random_events
from tests.sources._helpers import all_imu, read_validated

T0 = 1_600_000_000_000_000  # µs, ROS time of the first event
ZERO_COV = np.zeros(9)


# ------------------------------------------------------------------ bag writing
def _time(store: Any, t_us: int) -> Any:
    return store.types["builtin_interfaces/msg/Time"](t_us // 10**6, t_us % 10**6 * 1000)


def _header(store: Any, t_us: int, frame: str = "cam") -> Any:
    return store.types["std_msgs/msg/Header"](_time(store, t_us), frame)


def imu_msg(store: Any, t_us: int, acc: Sequence[float], gyr: Sequence[float],
            frame: str = "imu", gyro_cov0: float = 0.0, accel_cov0: float = 0.0) -> Any:
    Q = store.types["geometry_msgs/msg/Quaternion"]
    V = store.types["geometry_msgs/msg/Vector3"]
    gcov, acov = ZERO_COV.copy(), ZERO_COV.copy()
    gcov[0], acov[0] = gyro_cov0, accel_cov0
    ocov = ZERO_COV.copy()
    ocov[0] = -1.0  # no orientation estimate, as camera drivers publish
    return store.types[IMU_MSGTYPE](_header(store, t_us, frame), Q(0.0, 0.0, 0.0, 1.0), ocov,
                                    V(*gyr), gcov, V(*acc), acov)


def dvs_msg(store: Any, ev: EventArray) -> Any:
    Ev = store.types["dvs_msgs/msg/Event"]
    return store.types[DVS_ARRAY](
        _header(store, int(ev["t"][-1])), 260, 346,
        [Ev(int(e["x"]), int(e["y"]), _time(store, int(e["t"])), bool(e["p"])) for e in ev])


@functools.cache
def ros1_typestore() -> Any:
    """Noetic's types plus the event messages: ROS 1 message definitions (a std_msgs/Header
    with seq, as ``cdr_to_ros1`` writes it) for the bags' connections."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.ROS1_NOETIC)
    types: dict[str, Any] = {}
    for name, text in rosbag._MSG_DEFS.items():
        types.update(get_types_from_msg(text, name))
    store.register(types)
    return store


def write_bag(path: Path, ros1: bool, messages: list[tuple[str, str, int, Any]]) -> None:
    """``messages``: (topic, msgtype, bag time µs, message), written in bag-time order."""
    from rosbags.rosbag1 import Writer as Writer1
    from rosbags.rosbag2 import Writer as Writer2

    store = typestore()
    writer = Writer1(path) if ros1 else Writer2(path, version=8)
    with writer:
        conns: dict[str, Any] = {}
        for topic, msgtype, _, _ in messages:
            if topic not in conns:
                conns[topic] = writer.add_connection(
                    topic, msgtype, typestore=ros1_typestore() if ros1 else store)
        for topic, msgtype, t_us, msg in sorted(messages, key=lambda m: m[2]):
            data = store.serialize_cdr(msg, msgtype)
            if ros1:
                data = store.cdr_to_ros1(data, msgtype)
            writer.write(conns[topic], t_us * 1000, data)


def imu_samples(t0_us: int, n: int, step_us: int = 1000) -> np.ndarray:
    """Known samples: accel (0.01 i, -9.80665, 0.5) m/s², gyro (0.01, 0.002 i, -0.3) rad/s."""
    t = t0_us + np.arange(n, dtype=np.int64) * step_us
    i = np.arange(n, dtype=np.float64)
    acc = np.stack([0.01 * i, np.full(n, -9.80665), np.full(n, 0.5)], 1)
    gyr = np.stack([np.full(n, 0.01), 0.002 * i, np.full(n, -0.3)], 1)
    out = np.empty(n, IMU_DTYPE)
    out["t"] = t
    out["ax"], out["ay"], out["az"] = acc.T
    out["gx"], out["gy"], out["gz"] = gyr.T
    out["temp_c"] = np.nan
    return out


def imu_messages(store: Any, topic: str, samples: np.ndarray, stamp_shift_us: int = 0,
                 scale: float = 1.0) -> list[tuple[str, str, int, Any]]:
    out = []
    for s in samples:
        t = int(s["t"]) + stamp_shift_us
        acc = [scale * float(s[f]) for f in ("ax", "ay", "az")]
        gyr = [scale * float(s[f]) for f in ("gx", "gy", "gz")]
        out.append((topic, IMU_MSGTYPE, t, imu_msg(store, t, acc, gyr)))
    return out


def dvs_bag(path: Path, ros1: bool, ev: EventArray, imu: np.ndarray | None,
            imu_topic: str = "/dvs/imu", decoy: bool = False,
            n_packets: int = 10) -> None:
    """Events on /dvs/events in ``n_packets`` (bag time: the packet's last event), the IMU
    samples on ``imu_topic`` (bag time: the stamp) and, with ``decoy``, an autopilot's Imu
    topic with other values."""
    store = typestore()
    msgs: list[tuple[str, str, int, Any]] = []
    for part in np.array_split(ev, n_packets):
        msgs.append(("/dvs/events", DVS_ARRAY, int(part["t"][-1]), dvs_msg(store, part)))
    if imu is not None:
        msgs += imu_messages(store, imu_topic, imu)
        if decoy:
            msgs += imu_messages(store, "/mavros/imu/data", imu[::10], 333, scale=-2.0)
    write_bag(path, ros1, msgs)


def assert_same_samples(got: np.ndarray, want: np.ndarray) -> None:
    assert got.dtype == IMU_DTYPE
    np.testing.assert_array_equal(got["t"], want["t"])
    for f in ("ax", "ay", "az", "gx", "gy", "gz"):
        np.testing.assert_array_equal(got[f], want[f].astype(np.float32), err_msg=f)
    assert np.isnan(got["temp_c"]).all()


# ------------------------------------------------------------------ dvs arrays (ROS time)
@pytest.mark.parametrize("ros1", [True, False], ids=["ros1", "ros2"])
def test_dvs_bag_imu_samples_on_the_events_clock_in_their_batches(
        tmp_path: Path, ros1: bool, monkeypatch: pytest.MonkeyPatch) -> None:
    # GIVEN a dvs bag (ROS time µs since the epoch) with a 1 kHz Imu topic under the event
    # topic's namespace that starts 5 ms before the first event and ends 200 ms after the
    # last, and an autopilot's Imu topic elsewhere
    monkeypatch.setattr(rosbag, "CHUNK_EVENTS", 100)  # several batches from a small bag
    ev = random_events(1000, t0_us=T0, span_us=1_000_000, seed=11)
    imu = imu_samples(T0 - 5000, 1205)
    path = tmp_path / ("b.bag" if ros1 else "b2")
    dvs_bag(path, ros1, ev, imu, decoy=True)
    # WHEN it is read
    batches, src = read_validated(path)
    # THEN the camera's topic is chosen, its samples come in SI units as written, with the
    # header stamps (the events' clock) as times
    assert src.info.extra["imu_topic"] == "/dvs/imu"
    assert src.info.extra["imu_messages"] == 1205
    assert len(batches) > 3
    last = int(ev["t"][-1])
    kept = imu[imu["t"] <= last]
    assert_same_samples(all_imu(batches), kept)
    # each batch holds the samples of its interval (the first also those before it)
    for k, b in enumerate(batches):
        assert (b.imu["t"] < b.t_end_us).all()
        if k:
            assert (b.imu["t"] >= b.t_begin_us).all()
        lo = -(2**62) if k == 0 else b.t_begin_us
        assert len(b.imu) == int(((kept["t"] >= lo) & (kept["t"] < b.t_end_us)).sum())
    before = int((imu["t"] < int(ev["t"][0])).sum())
    assert before >= 5 and int((batches[0].imu["t"] < batches[0].t_begin_us).sum()) == before
    # counted; those after the last event are dropped and counted
    assert src.info.extra["imu_samples"] == len(kept)
    assert src.info.extra["imu_after_last_event"] == len(imu) - len(kept)
    # and the events are those written
    got = np.concatenate([b.events for b in batches])
    np.testing.assert_array_equal(got["t"], ev["t"])


@pytest.mark.parametrize("ros1", [True, False], ids=["ros1", "ros2"])
def test_a_bag_without_imu_reads_exactly_as_before(tmp_path: Path, ros1: bool,
                                                   monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(rosbag, "CHUNK_EVENTS", 100)
    ev = random_events(800, t0_us=T0, seed=12)
    plain, with_imu = tmp_path / ("p.bag" if ros1 else "p"), tmp_path / ("i.bag" if ros1 else "i")
    dvs_bag(plain, ros1, ev, None)
    dvs_bag(with_imu, ros1, ev, imu_samples(T0, 900))
    batches, src = read_validated(plain)
    # no IMU keys, the pre-IMU info
    assert set(src.info.extra) == {"format", "ros_version", "path", "topic", "msgtype",
                                   "encoding", "messages", "time_base", "bag_duration_s",
                                   "counters"}
    assert src.info.extra["counters"] == {}
    assert all(len(b.imu) == 0 for b in batches)
    # the same events and batch intervals as the bag with an Imu topic beside them
    batches_imu, _ = read_validated(with_imu)
    assert [(b.t_begin_us, b.t_end_us) for b in batches] == \
        [(b.t_begin_us, b.t_end_us) for b in batches_imu]
    for a, b in zip(batches, batches_imu, strict=True):
        np.testing.assert_array_equal(a.events, b.events)
    assert sum(len(b.imu) for b in batches_imu) > 0


def test_imu_topic_option(tmp_path: Path) -> None:
    ev = random_events(300, t0_us=T0, seed=13)
    imu = imu_samples(T0, 500)
    path = tmp_path / "o"
    dvs_bag(path, False, ev, imu, decoy=True)
    # the autopilot's topic when asked for (its own values and stamps)
    batches, src = read_validated(path, imu_topic="/mavros/imu/data")
    assert src.info.extra["imu_topic"] == "/mavros/imu/data"
    got = all_imu(batches)
    want = imu[::10][imu[::10]["t"] + 333 <= int(ev["t"][-1])]
    np.testing.assert_array_equal(got["t"], want["t"] + 333)
    np.testing.assert_array_equal(got["gz"], (-2.0 * want["gz"]).astype(np.float32))
    # none with imu_topic=""
    batches, src = read_validated(path, imu_topic="")
    assert "imu_topic" not in src.info.extra and all(len(b.imu) == 0 for b in batches)
    # a missing one is an error that lists the Imu topics
    with pytest.raises(SourceError, match=r"no sensor_msgs/msg/Imu topic '/nope'.*/dvs/imu"):
        open_file(path, imu_topic="/nope")


def test_the_only_imu_topic_is_used_when_none_is_under_the_event_namespace(
        tmp_path: Path) -> None:
    ev = random_events(300, t0_us=T0, seed=14)
    imu = imu_samples(T0, 400)
    one = tmp_path / "one"
    dvs_bag(one, False, ev, imu, imu_topic="/imu/data")
    batches, src = read_validated(one)
    assert src.info.extra["imu_topic"] == "/imu/data"
    assert len(all_imu(batches)) == int((imu["t"] <= int(ev["t"][-1])).sum())
    # two elsewhere: which one is the camera's is unknown, none is read
    two = tmp_path / "two"
    dvs_bag(two, False, ev, imu, imu_topic="/imu/data", decoy=True)
    batches, src = read_validated(two)
    assert "imu_topic" not in src.info.extra and all(len(b.imu) == 0 for b in batches)


def test_no_estimate_covariance_gives_nan(tmp_path: Path) -> None:
    store = typestore()
    ev = random_events(100, t0_us=T0, seed=15)
    path = tmp_path / "nan.bag"
    msgs = [("/dvs/events", DVS_ARRAY, int(ev["t"][-1]), dvs_msg(store, ev))]
    msgs.append(("/dvs/imu", IMU_MSGTYPE, T0 + 10,
                 imu_msg(store, T0 + 10, [1.0, 2.0, 3.0], [0.1, 0.2, 0.3], gyro_cov0=-1.0)))
    msgs.append(("/dvs/imu", IMU_MSGTYPE, T0 + 20,
                 imu_msg(store, T0 + 20, [1.0, 2.0, 3.0], [0.1, 0.2, 0.3], accel_cov0=-1.0)))
    write_bag(path, True, msgs)
    batches, _ = read_validated(path)
    got = all_imu(batches)
    assert np.isnan([got["gx"][0], got["gy"][0], got["gz"][0]]).all()
    assert list(got[["ax", "ay", "az"]][0]) == [1.0, 2.0, 3.0]
    assert np.isnan([got["ax"][1], got["ay"][1], got["az"][1]]).all()
    np.testing.assert_allclose(list(got[["gx", "gy", "gz"]][1]), [0.1, 0.2, 0.3], rtol=1e-6)


def test_a_damaged_imu_message_is_skipped_and_counted(tmp_path: Path) -> None:
    ev = random_events(300, t0_us=T0, seed=16)
    imu = imu_samples(T0, 50)
    path = tmp_path / "d"
    dvs_bag(path, False, ev, imu)
    db = next(path.glob("*.db3"))
    con = sqlite3.connect(db)
    (topic_id,) = con.execute("select id from topics where name = '/dvs/imu'").fetchone()
    rows = con.execute("select id, data from messages where topic_id = ? order by timestamp",
                       (topic_id,)).fetchall()
    con.execute("update messages set data = ? where id = ?", (rows[7][1][:-40], rows[7][0]))
    con.commit()
    con.close()
    batches, src = read_validated(path)
    got = all_imu(batches)
    assert src.info.extra["counters"]["imu_bad_messages"] == 1
    want = np.delete(imu, 7)
    assert_same_samples(got, want[want["t"] <= int(ev["t"][-1])])
    np.testing.assert_array_equal(np.concatenate([b.events for b in batches])["t"], ev["t"])


# ------------------------------------------------------------------ EventPacket encodings
def mono_payload(ev: EventArray, time_base_ns: int) -> np.ndarray:
    lo = (ev["t"].astype(np.int64) * 1000 - time_base_ns).astype(np.uint64)
    w = lo | (ev["x"].astype(np.uint64) << np.uint64(32)) \
        | (ev["y"].astype(np.uint64) << np.uint64(48)) | (ev["p"].astype(np.uint64) << np.uint64(63))
    return w.astype("<u8").view(np.uint8)


def evt2_payload(ev: EventArray) -> np.ndarray:
    t = ev["t"].astype(np.uint32)
    th = (np.uint32(0x8) << np.uint32(28)) | (t >> np.uint32(6))
    cd = (ev["p"].astype(np.uint32) << np.uint32(28)) | ((t & np.uint32(63)) << np.uint32(22)) \
        | (ev["x"].astype(np.uint32) << np.uint32(11)) | ev["y"].astype(np.uint32)
    return np.stack([th, cd], 1).reshape(-1).astype("<u4").view(np.uint8)


def packet_msg(store: Any, stamp_us: int, encoding: str, time_base_ns: int,
               payload: np.ndarray, size: tuple[int, int] = (346, 260)) -> Any:
    return store.types[EVENT_PACKET](_header(store, stamp_us), size[1], size[0], 0,
                                     time_base_ns, encoding, False, payload)


@pytest.mark.parametrize("ros1", [True, False], ids=["ros1", "ros2"])
def test_mono_packets_and_imu_share_ros_time(tmp_path: Path, ros1: bool) -> None:
    # libcaer_driver's layout: /event_camera/events (time_base + offset: ROS time) and
    # /event_camera/imu
    store = typestore()
    ev = random_events(600, t0_us=T0, span_us=600_000, seed=17)
    imu = imu_samples(T0 + 500, 500)
    msgs: list[tuple[str, str, int, Any]] = []
    for part in np.array_split(ev, 6):
        tb = int(part["t"][0]) * 1000
        msgs.append(("/event_camera/events", EVENT_PACKET, int(part["t"][-1]),
                     packet_msg(store, int(part["t"][0]), "mono", tb, mono_payload(part, tb))))
    msgs += imu_messages(store, "/event_camera/imu", imu)
    path = tmp_path / ("m.bag" if ros1 else "m")
    write_bag(path, ros1, msgs)
    batches, src = read_validated(path)
    assert src.info.extra["imu_topic"] == "/event_camera/imu"
    assert "imu_clock_offset_us" not in src.info.extra
    np.testing.assert_array_equal(np.concatenate([b.events for b in batches])["t"], ev["t"])
    assert_same_samples(all_imu(batches), imu[imu["t"] <= int(ev["t"][-1])])


@pytest.mark.parametrize("ros1", [True, False], ids=["ros1", "ros2"])
def test_evt_packets_move_the_imu_onto_the_sensor_clock(tmp_path: Path, ros1: bool) -> None:
    # GIVEN EVT2 packets on the sensor clock (5 s after the sensor started) whose header
    # stamps are the ROS time of their first event (metavision_driver), and an Imu topic
    # stamped in ROS time; ROS time = sensor time + OFFSET
    store = typestore()
    offset = T0 - 5_000_000
    ev = random_events(2000, width=640, height=480, t0_us=5_000_000, span_us=800_000, seed=18)
    msgs: list[tuple[str, str, int, Any]] = []
    for part in np.array_split(ev, 20):
        first = int(part["t"][0])
        msgs.append(("/event_camera/events", EVENT_PACKET, int(part["t"][-1]) + offset,
                     packet_msg(store, first + offset, "evt2", 0, evt2_payload(part),
                                (640, 480))))
    imu = imu_samples(5_000_100, 700)  # on the sensor clock
    msgs += imu_messages(store, "/event_camera/imu", imu, stamp_shift_us=offset)
    path = tmp_path / ("e.bag" if ros1 else "e")
    write_bag(path, ros1, msgs)
    # WHEN it is read
    batches, src = read_validated(path)
    # THEN the samples are on the events' (sensor) clock, and the offset is reported
    assert src.info.extra["imu_clock_offset_us"] == offset
    np.testing.assert_array_equal(np.concatenate([b.events for b in batches])["t"], ev["t"])
    assert_same_samples(all_imu(batches), imu[imu["t"] <= int(ev["t"][-1])])
    assert src.info.extra["counters"] == {}  # the offset's own decoding is not counted


# ------------------------------------------------------------------ the kernel
@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 2**31 - 1), st.integers(0, 999_999_999),
                          st.lists(st.floats(-1e3, 1e3), min_size=6, max_size=6)),
                min_size=1, max_size=8),
       st.text("abcdefg", max_size=9), st.booleans())
def test_imu_kernel_agrees_with_rosbags_serializer(samples: list, frame: str,
                                                   ros1: bool) -> None:
    store = typestore()
    raws = []
    for sec, nsec, v in samples:
        msg = imu_msg(store, 0, v[:3], v[3:], frame)
        msg.header.stamp = store.types["builtin_interfaces/msg/Time"](sec, nsec)
        raw = store.serialize_cdr(msg, IMU_MSGTYPE)
        raws.append(bytes(store.cdr_to_ros1(raw, IMU_MSGTYPE) if ros1 else raw))
    raws.append(raws[0][:-1])  # a cut message is flagged, the others decoded
    sizes = np.array([len(r) for r in raws], np.int64)
    ends = np.cumsum(sizes)
    n = len(raws)
    t, a, g, ok = (np.zeros(n, np.int64), np.zeros((n, 3)), np.zeros((n, 3)),
                   np.zeros(n, np.bool_))
    bad = K.decode_imu(np.frombuffer(b"".join(raws), np.uint8), ends - sizes, ends, not ros1,
                       t, a, g, ok)
    assert bad == 1 and ok.tolist() == [True] * (n - 1) + [False]
    for i, (sec, nsec, v) in enumerate(samples):
        assert t[i] == sec * 1_000_000 + nsec // 1000
        assert a[i].tolist() == v[:3] and g[i].tolist() == v[3:]
