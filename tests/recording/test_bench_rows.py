"""``payload bench --only recorder`` shows what syncing the log costs (figures printed, never
asserted): every row carries the recorder's sync gauges."""

from __future__ import annotations

from payload.recording.bench import bench_recorder


def test_every_recorder_bench_row_gives_the_sync_gauges() -> None:
    # WHEN the recorder bench runs (each compression, then lz4 with the Foxglove views)
    res = bench_recorder(n_events=20_000)
    rows = {k: v for k, v in res.items() if isinstance(v, dict)}
    assert set(rows) == {"lz4", "zstd", "none", "lz4+views"}, res
    # THEN each row says how often the writer thread synced the file and how long it took
    # (before: none of them did, and recorder.fsync_period_s had no visible cost); at least
    # the sync of the finished file, in every row
    for name, row in rows.items():
        assert row["fsyncs"] >= 1, (name, row)
        assert 0 <= row["fsync_ms_max"] <= row["fsync_ms_total"], (name, row)
