"""Every stage records what it drops and why: real ``payload run`` flights, checked from the log.

Three short simulator flights go through ``payload run`` into MCAP logs: the day config (with
its MAVLink camera), the dynamic config (track mode; the gate's hold on, so coasted reports
come out with no detection in), and a paced day flight whose rate control must discard (a
5 % CPU budget). The last ``/stats`` record of each is read back with ``LogReader`` and every
counter relation the stages document is checked:

- per-event stages (rate meter, rate control, noise filter, APM, modes):
  ``events_in = events_out + sum(dropped)``;
- the packager: ``events_in = events_out + pending_events`` (none pending after the flush);
- corners: ``events_out`` is the corner events, a subset of ``events_in``; a non-corner is no
  drop (clustering takes every ROI event), so ``dropped`` is empty;
- corner tracks: corners in = kept + ``corner_noisy``; ``track_expired`` counts tracks, not
  corners (docs/detection.md), and is left out of the sum;
- clustering: ``events_out`` counts the member events of the published detections, which
  stay in the window over several batches, so no sum holds for it (it can exceed
  ``events_in``); its ``detections`` gauge is what the gate takes in;
- the gate: ``events_in + held_total = events_out + sum(dropped)`` (detections);
- tracking: the gate's detections in;
- the chain: each stage's ``events_in`` is the previous one's ``events_out``; modes sits
  between APM and corners/clustering and accounts for what it does not pass on as
  ``outside_roi``; track checking takes the APM's output;
- sinks: the events the loop handed over (every package) = ``sinks``, frame worker and
  recorder ``events_in``; the events in the log's ``/events`` + the recorder's
  ``*_events`` drops = its ``events_in`` (its ``events_out`` in the last record lags while
  its writer thread still holds queued items); frames rendered = frames in
  the log + the recorder's frame drops; zenoh messages offered = sent + coalesced + queued
  + the queue's drops (``rate_limited_frames`` and ``closed_*`` are refused before the
  queue and are not offered); every drop name says its kind.

MAVLink takes the latest track list (latest wins, nothing queued): its ``events_in`` counts
the tracks handed over and nothing is owed for them, so only its drop names are checked.
"""

from __future__ import annotations

import dataclasses
import itertools
from pathlib import Path
from typing import Any

import pytest

from payload._net import free_local_port
from payload.cli import main
from payload.clustering import CornerTracks
from payload.clustering.gate import DetectionGate
from payload.config import load_config
from payload.detection import Detection
from payload.events import Sensor
from payload.recording import LogReader
from payload.recording.channels import FRAME_TOPIC

CONFIGS = Path(__file__).resolve().parents[2] / "configs"
DURATION = "2"


def _flight(tmp: Path, name: str, config: str, *sets: str) -> dict[str, Any]:
    out = tmp / f"{name}.mcap"
    args = ["run", "--config", str(CONFIGS / config), "--duration", DURATION,
            "--out", str(out), "--set", f'zenoh.listen=["tcp/127.0.0.1:{free_local_port()}"]',
            "--set", f"mavlink.connection=udpout:127.0.0.1:{free_local_port('udp')}"]
    for s in sets:
        args += ["--set", s]
    assert main(args) == 0
    reader = LogReader(out)
    last = None
    for rec in reader.iter_stats():
        last = rec
    assert last is not None
    summary = reader.summary()
    return {"stages": {s["stage"]: s for s in last["stages"]}, "log": summary,
            "frames_logged": summary.messages.get(FRAME_TOPIC, 0)}


FLIGHTS = {
    # fixed 30 ms packages over 2 s of 2 ms slices: the flushed last package is partial
    # (closed-loop spans leave it empty on some runs, full of events on others)
    "day": ("sim_day.toml", "packaging.mode=fixed", "packaging.fixed_span_us=30000"),
    # track mode (modes skips events outside the regions); hold: coasted reports
    "dynamic": ("sim_dynamic.toml", "detection.hold_us=300000"),
    # paced, with 5 % of real time to spend: rate control discards (up to max_discard)
    "rate_discard": ("sim_day.toml", "source.pacing=realtime", "rate.target_load=0.05"),
}


@pytest.fixture(scope="module", params=sorted(FLIGHTS))
def flight(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory
           ) -> tuple[str, dict[str, Any]]:
    name = request.param
    config, *sets = FLIGHTS[name]
    return name, _flight(tmp_path_factory.mktemp(name), name, config, *sets)


def _dropped(stage: dict[str, Any], *leave_out: str) -> int:
    return sum(n for k, n in stage["dropped"].items() if k not in leave_out)


def test_per_event_stages_account_for_every_event(flight: tuple[str, dict[str, Any]]) -> None:
    name, f = flight
    st = f["stages"]
    for stage in ("rate_meter", "rate_control", "noise_filter", "apm", "modes"):
        s = st[stage]
        assert s["events_in"] == s["events_out"] + _dropped(s), (name, s)
    # the packager holds no drop: what is not out yet is pending (none after the flush;
    # before the fix the last, flushed package was in no counter)
    pk = st["packaging"]
    assert pk["dropped"] == {}
    assert pk["gauges"]["pending_events"] == 0, (name, pk)
    assert pk["events_in"] == pk["events_out"], (name, pk)
    # corners select: out is a subset of in, nothing dropped
    c = st["corners"]
    assert c["dropped"] == {} and c["events_out"] <= c["events_in"]
    # corner tracks: corners kept or noisy; track_expired counts tracks (other units)
    ct = st["corner_tracks"]
    assert ct["events_in"] == ct["events_out"] + _dropped(ct, "track_expired"), (name, ct)
    # the gate: detections in (+ coasted reports) = reports out + drops (detections/groups)
    g = st["detection_gate"]
    assert g["events_in"] + g["gauges"]["held_total"] == g["events_out"] + _dropped(g), \
        (name, g)


def test_the_chain_links_up(flight: tuple[str, dict[str, Any]]) -> None:
    name, f = flight
    st = f["stages"]
    chain = ["rate_meter", "rate_control", "packaging", "noise_filter", "apm", "modes",
             "corners", "corner_tracks"]
    for a, b in itertools.pairwise(chain):
        if a == "rate_meter":  # it measures, rate control takes the same slices
            assert st[b]["events_in"] == st[a]["events_in"], (name, a, b)
            continue
        assert st[b]["events_in"] == st[a]["events_out"], (name, a, st[a], b, st[b])
    # clustering takes the ROI events (not the corners); the gate its detections
    assert st["clustering"]["events_in"] == st["modes"]["events_out"]
    assert st["detection_gate"]["events_in"] == st["clustering"]["gauges"]["detections"], name
    assert st["tracking"]["events_in"] == st["detection_gate"]["events_out"]
    assert st["tracker"]["events_in"] == st["detection_gate"]["events_out"]
    assert st["track_check"]["events_in"] == st["apm"]["events_out"]
    if name == "rate_discard":
        assert st["rate_control"]["dropped"]["rate_control"] > 0
        assert st["rate_control"]["events_out"] < st["rate_control"]["events_in"]
    if name == "dynamic":
        assert st["modes"]["dropped"].get("outside_roi", 0) > 0  # ran in track mode


def test_sinks_account_for_what_the_loop_handed_them(flight: tuple[str, dict[str, Any]]
                                                     ) -> None:
    name, f = flight
    st = f["stages"]
    handed = st["noise_filter"]["events_in"]  # every package the loop delivered
    assert st["sinks"]["events_in"] == handed
    assert st["frame_worker"]["events_in"] == handed
    rec = st["recorder"]
    assert rec["events_in"] == handed
    event_drops = sum(n for k, n in rec["dropped"].items() if k.endswith("_events"))
    # the log itself: recorded + dropped = handed over. The last record's own events_out
    # can lag (it is taken while the writer thread may still hold queued batches: by
    # design, gauge queue_depth > 0), so it is only a lower bound of what the file holds
    assert f["log"].events + event_drops == rec["events_in"], (name, rec)
    assert rec["events_out"] <= f["log"].events, name
    # and the record itself adds up: what the writer thread has not written yet is in
    # its pending_events gauge (before: nowhere)
    pending = rec["gauges"]["pending_events"]
    assert rec["events_in"] == rec["events_out"] + event_drops + pending, (name, rec)
    # frames: rendered = logged + dropped by the recorder
    frame_drops = sum(n for k, n in rec["dropped"].items() if k.endswith("_camera_events_frame"))
    assert st["frames"]["gauges"]["frames"] == f["frames_logged"] + frame_drops, name
    # zenoh: offered = sent + coalesced + queued + queue drops (by kind)
    z = st["zenoh"]
    gauges = z["gauges"]
    coalesced = sum(v for k, v in gauges.items() if k.startswith("coalesced_"))
    queued = sum(v for k, v in gauges.items() if k.startswith("queued_"))
    before_queue = ("rate_limited_frames",)
    queue_drops = sum(n for k, n in z["dropped"].items()
                      if k not in before_queue and not k.startswith("closed_"))
    assert z["events_in"] == z["events_out"] + coalesced + queued + queue_drops, (name, z)
    kinds = ("alerts", "tracks", "health", "detections", "frames")
    for k in z["dropped"]:
        assert k.endswith(kinds), (name, k)
    if "mavlink" in st:
        for k in st["mavlink"]["dropped"]:
            assert "_" in k, (name, k)  # a reason, never a bare count


def test_the_gate_counts_the_detections_it_merges() -> None:
    """The gate counts detections in but groups out and dropped: a car split along its
    contour into three detections is one report, and the two it absorbed are
    ``gate_merged`` (before, they were in no counter: 3 in, 1 out, nothing dropped)."""
    cfg = dataclasses.replace(load_config().detection, image_min_travel_m=0.0,
                              min_persistence_us=0, min_hits=1)
    gate = DetectionGate(cfg, Sensor(346, 260))

    def det(x0: float, x1: float, cid: int) -> Detection:
        return Detection(5_000, (x0, 100.0, x1, 130.0), ((x0 + x1) / 2, 115.0), 100, 1, 0.5,
                         cid)

    xs = [100 + 70 * (i + 0.5) / 6 for i in range(6)]
    ys = [100 + 30 * (i + 0.5) / 6 for i in range(6)]
    out = gate.process([det(100, 125, 1), det(127, 150, 2), det(152, 170, 3)],
                       CornerTracks.of(xs, ys, [6_000] * 6), 10_000)
    st = gate.stats.snapshot()
    assert len(out) == 1 and st["events_in"] == 3 and st["events_out"] == 1
    assert st["dropped"] == {"gate_merged": 2}
    assert st["events_in"] + st["gauges"]["held_total"] == st["events_out"] + _dropped(st)
