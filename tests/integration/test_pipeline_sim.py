"""End to end on a short simulated flight: `payload run` logs /detections, `payload score`
scores them against the simulator's truth, and the detections sit on the intruders."""

from __future__ import annotations

from pathlib import Path

import pytest

from payload.cli import main
from payload.config import load_config
from payload.detection import DETECTION_SCHEMA, Detection
from payload.recording.reader import LogReader
from payload.runner import run
from payload.scoring import score_log

SHORT = ["sim.duration_s=1.5", "sim.seed=1", "packaging.mode=fixed", "zenoh.enabled=false",
         "recorder.record_events=false"]


@pytest.fixture(scope="module")
def sim_log(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, object]:
    out = tmp_path_factory.mktemp("run") / "flight.mcap"
    summary = run(load_config(None, SHORT), out)
    return out, summary


def test_one_detections_record_per_package(sim_log) -> None:
    out, summary = sim_log
    reader = LogReader(out)
    recs = list(reader.iter_json("/detections"))
    assert len(recs) == summary.packages > 100  # 1.5 s in fixed 10 ms packages
    dets = [Detection.from_json(d) for _, r in recs for d in r["detections"]]
    assert dets, "a 1.5 s day flight with two walkers gave no detection"
    for _, r in recs:
        assert set(r) == {"t_us", "detections"}
    cfg = load_config(None, SHORT)
    for d in dets:
        assert 0 <= d.box_px[0] <= d.box_px[2] <= cfg.sim.width_px
        assert 0 <= d.box_px[1] <= d.box_px[3] <= cfg.sim.height_px
        assert d.n_corner_tracks >= cfg.detection.min_corner_tracks
    schemas = {m.schema_name for m in reader.iter_messages({"/detections"})}
    assert schemas == {DETECTION_SCHEMA}


def test_score_log_finds_true_positives(sim_log, capsys) -> None:
    out, _ = sim_log
    res = score_log(out)["day"]
    assert res.has_truth
    assert res.counts.tp > 0
    assert res.precision is not None and res.precision > 0.3
    assert main(["score", str(out)]) == 0
    assert "day" in capsys.readouterr().out


def test_detections_and_tracks_do_not_depend_on_the_stream_epoch() -> None:
    """The same flight with every time shifted to Unix-epoch microseconds (AEDAT4 and DV
    recordings start near 1.7e15 us) gives the same detections and tracks: no stage may hold
    time in floats that lose microseconds there (float32 keeps 7 digits, float64 16)."""
    import dataclasses

    from payload.events import EventBatch
    from payload.pipeline import build_pipeline
    from payload.sources.sim import SimSource

    cfg = load_config(None, ["sim.duration_s=2.0", "sim.seed=2", "packaging.mode=fixed",
                             "rate.control=false"])
    src = SimSource(cfg.sim)
    batches = list(src)
    epoch = 1_766_000_000_000_000  # 2025-12-17 in Unix microseconds

    def shifted(b: EventBatch) -> EventBatch:
        ev = b.events.copy()
        ev["t"] += epoch
        return EventBatch(ev, b.sensor, b.t_begin_us + epoch, b.t_end_us + epoch,
                          tuple(dataclasses.replace(s, t_us=s.t_us + epoch) for s in b.truth),
                          tuple(dataclasses.replace(s, t_us=s.t_us + epoch)
                                for s in b.telemetry))

    def outputs(stream: list[EventBatch], off: int) -> list[tuple]:
        pipe = build_pipeline(cfg, src.sensor, src.info)
        out: list[tuple] = []
        for b in stream:
            for r in pipe.feed(b):
                t = r.package.t_end_us - off
                out += [("det", t, tuple(round(v, 3) for v in d.box_px), d.n_events)
                        for d in r.detections]
                out += [("trk", t, tr.track_id, tr.status.value,
                         tuple(round(v, 3) for v in tr.box_px)) for tr in r.tracks]
        return out

    base = outputs(batches, 0)
    assert sum(o[0] == "det" for o in base) > 50 and any(o[0] == "trk" for o in base)
    assert outputs([shifted(b) for b in batches], epoch) == base
