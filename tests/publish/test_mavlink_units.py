"""Pure parts of the MAVLink component: chunking, token bucket, primary selection, encoders."""

from __future__ import annotations

import math

import pytest

from payload.alerts import Alert, AlertKind, Severity
from payload.config import schema
from payload.config._loader import build
from payload.errors import ConfigError
from payload.publish.mavlink import messages as enc
from payload.publish.mavlink._mav import mavlink
from payload.publish.mavlink.selection import PickMode, PrimarySelector
from payload.publish.mavlink.sysinfo import HostMonitor
from payload.track import TrackStatus
from tests.publish.mavlink_helpers import track


def _alert(text: str) -> Alert:
    return Alert(1, 0, AlertKind.INTRUDER_NEW, Severity.CRITICAL, text)


def _reassemble(msgs: list) -> str:
    mav = mavlink.MAVLink(None, 1, 100)
    out = []
    for m in msgs:
        decoded = mav.decode(bytearray(m.pack(mav)))
        out.append(decoded.text)
    return "".join(out)


@pytest.mark.parametrize("n", [1, 49, 50, 51, 99, 100, 101, 250])
def test_statustext_chunks_round_trip(n: int) -> None:
    text = "".join(chr(ord("a") + i % 26) for i in range(n))
    msgs, truncated = enc.statustext_chunks(_alert(text), 9)
    assert not truncated
    assert _reassemble(msgs) == text
    assert all(m.severity == 2 for m in msgs)
    if n <= 50:
        assert len(msgs) == 1 and msgs[0].id == 0
    else:
        assert [m.chunk_seq for m in msgs] == list(range(len(msgs)))
        assert {m.id for m in msgs} == {9}
        assert len(msgs[-1].text) < 50  # the terminator a receiver waits for
        assert len(msgs) == n // 50 + 1


def test_statustext_truncates_very_long_text() -> None:
    msgs, truncated = enc.statustext_chunks(_alert("x" * 1000), 1)
    assert truncated and len(msgs) == enc.MAX_CHUNKS
    assert _reassemble(msgs).endswith("...")


def test_token_bucket() -> None:
    b = enc.TokenBucket(rate_hz=2.0, burst=3, now_s=0.0)
    assert [b.take(0.0) for _ in range(4)] == [True, True, True, False]
    assert b.take(0.5) and not b.take(0.5)  # one token per 0.5 s
    assert [b.take(100.0) for _ in range(4)] == [True, True, True, False]  # capped at burst
    # empty at t = 100: the next token is 0.5 s away, 0.25 s later half of that
    assert b.wait_s(100.0) == pytest.approx(0.5) and b.wait_s(100.25) == pytest.approx(0.25)
    assert b.wait_s(100.5) == 0.0 and b.take(100.5)


def test_primary_auto_is_oldest_reported() -> None:
    sel = PrimarySelector(346, 260, 0.05)
    tent = track(1, 10, 10, age_us=9_000_000, status=TrackStatus.TENTATIVE)
    a = track(2, 100, 100, age_us=500_000)
    b = track(3, 200, 100, age_us=800_000, status=TrackStatus.COASTING)
    assert sel.primary([tent, a, b]) is b
    assert sel.primary([tent]) is None


def test_pick_point_and_rectangle_and_loss() -> None:
    sel = PrimarySelector(346, 260, 0.05)
    a = track(2, 100, 100, age_us=900_000)
    b = track(3, 200, 100, age_us=100_000)
    # a point just outside B's box but within the pick radius (0.05 * 346 = 17 px)
    assert sel.pick_point([a, b], 215 / 346, 100 / 260, 0.0) is b
    assert sel.mode is PickMode.POINT and sel.primary([a, b]) is b
    assert sel.pick_point([a, b], 300 / 346, 250 / 260, 0.0) is None
    assert sel.primary([a, b]) is b  # a failed pick keeps the previous one
    # a rectangle overlapping both, mostly A
    assert sel.pick_rectangle([a, b], 80 / 346, 80 / 260, 195 / 346, 120 / 260) is a
    assert sel.mode is PickMode.RECTANGLE
    # the picked track disappears: back to automatic
    assert sel.primary([b]) is b and sel.mode is PickMode.AUTO


def test_image_status_idle_and_coasting() -> None:
    sel = PrimarySelector(346, 260, 0.05)
    idle = enc.tracking_image_status(None, sel)
    assert idle.tracking_status == 0 and math.isnan(idle.point_x)
    c = track(4, 173, 130, status=TrackStatus.COASTING)
    m = enc.tracking_image_status(c, sel)
    assert m.tracking_status == (mavlink.CAMERA_TRACKING_STATUS_FLAGS_ACTIVE
                                 | mavlink.CAMERA_TRACKING_STATUS_FLAGS_COASTING)
    assert (m.point_x, m.point_y) == pytest.approx((0.5, 0.5))


def test_onboard_status_reads_this_machine() -> None:
    mon = HostMonitor("/")
    st = mon.read()
    msg = enc.onboard_computer_status(st, mavlink.COMPUTER_STATUS_FLAGS_DISK_FULL)
    assert st.ram_total_mib > 0 and st.ram_used_mib <= st.ram_total_mib
    assert st.uptime_ms > 0 and 0 < st.storage_total_mib < 0xFFFFFFFF
    assert len(msg.pack(mavlink.MAVLink(None, 1, 100))) > 100
    assert msg.status_flags == mavlink.COMPUTER_STATUS_FLAGS_DISK_FULL


def test_config_section_defaults_and_ranges() -> None:
    cfg = build(schema.PayloadConfig, {"mavlink": {"enabled": True, "system_id": 1}})
    assert cfg.mavlink.enabled and cfg.mavlink.component_id == 100
    assert not schema.MavlinkConfig().adsb_enabled and not schema.MavlinkConfig().enabled
    with pytest.raises(ConfigError, match="mavlink.system_id"):
        build(schema.PayloadConfig, {"mavlink": {"system_id": 300}})
    with pytest.raises(ConfigError, match="mavlink.bogus"):
        build(schema.PayloadConfig, {"mavlink": {"bogus": 1}})


def test_adsb_without_a_ground_velocity_says_heading_and_velocity_are_invalid() -> None:
    from payload.track import GeoFix

    mav = mavlink.MAVLink(None, 1, 100)
    # GIVEN a fix with a known velocity, and one whose velocity is not known yet (NaN)
    known = enc.adsb_vehicle(track(2, 50.0, 50.0, geo=GeoFix(37.4, -6.0, 0.0, 2.0, 0.0, 3.0)),
                             0xFAB000, 0.0)
    unknown = enc.adsb_vehicle(track(2, 50.0, 50.0, geo=GeoFix(37.4, -6.0, 0.0, 2.0, math.nan,
                                                                 math.nan)), 0xFAB000, 0.0)
    # THEN both pack, the first with heading 0 (north) at 3 m/s, flagged valid; the second
    # with heading and velocity flagged invalid; and a NaN position makes no message
    for m in (known, unknown):
        assert mav.decode(bytearray(m.pack(mav))) is not None
    valid = mavlink.ADSB_FLAGS_VALID_HEADING | mavlink.ADSB_FLAGS_VALID_VELOCITY
    assert known.hor_velocity == 300 and known.flags & valid == valid
    assert unknown.flags & valid == 0 and unknown.flags & mavlink.ADSB_FLAGS_VALID_COORDS
    nan_fix = GeoFix(math.nan, -6.0, 0.0, 2.0, 0.0, 0.0)
    assert enc.adsb_vehicle(track(2, 50.0, 50.0, geo=nan_fix), 0xFAB000, 0.0) is None


@pytest.mark.parametrize(("given", "device", "baud"), [
    ("udpin:0.0.0.0:14550", "udpin:0.0.0.0:14550", 57600),
    ("udpout:127.0.0.1:14550", "udpout:127.0.0.1:14550", 57600),
    ("tcp:127.0.0.1:5760", "tcp:127.0.0.1:5760", 57600),
    ("/dev/ttyACM0,921600", "/dev/ttyACM0", 921600),
    ("/dev/ttyACM0", "/dev/ttyACM0", 57600),
    # MAVSDK's URLs, as its users write them
    ("udp://:14540", "udpin:0.0.0.0:14540", 57600),
    ("udpin://0.0.0.0:14540", "udpin:0.0.0.0:14540", 57600),
    ("udpout://192.168.1.5:14550", "udpout:192.168.1.5:14550", 57600),
    ("tcp://127.0.0.1:5760", "tcp:127.0.0.1:5760", 57600),
    ("tcpin://0.0.0.0:5760", "tcpin:0.0.0.0:5760", 57600),
    ("serial:///dev/ttyUSB0:57600", "/dev/ttyUSB0", 57600),
    ("serial:///dev/ttyAMA0:921600", "/dev/ttyAMA0", 921600),
    ("serial:/dev/ttyTHS1:115200", "/dev/ttyTHS1", 115200),
])
def test_connection_strings_as_users_know_them(given: str, device: str, baud: int) -> None:
    from payload.publish.mavlink._mav import parse_connection

    assert parse_connection(given) == (device, baud)


@pytest.mark.parametrize("bad", ["bogus", "udp://host", "ftp://x:1", "udpin:0.0.0.0:99999",
                                 "/dev/ttyACM0,fast"])
def test_bad_connection_strings_name_the_key(bad: str) -> None:
    from payload.publish.mavlink._mav import parse_connection

    with pytest.raises(ConfigError, match="mavlink.connection"):
        parse_connection(bad)


def test_an_unresolvable_udpout_host_is_warned_about_not_refused(
        caplog: pytest.LogCaptureFixture) -> None:
    from payload.publish.mavlink._mav import open_connection

    # a flight may start before its DNS / mDNS is up: warned, not refused
    with caplog.at_level("WARNING", logger="payload.publish.mavlink._mav"):
        conn = open_connection("udpout:no-such-host.invalid:14550", 1, 100)
    conn.close()
    assert any("does not resolve" in r.message for r in caplog.records)
