"""How long a confirmed track is reported without support, and id recovery after long gaps."""

from __future__ import annotations

import pytest

from payload.config.schema import TrackingConfig
from payload.track import TrackStatus
from payload.tracking import MultiTargetTracker
from tests.tracking.helpers import SENSOR, STEP_US, det


def _statuses_through_gap(cfg: TrackingConfig, seen_before: int, gap: int, after: int = 10
                          ) -> tuple[list[TrackStatus], int]:
    """A walker at 40 px/s seen for ``seen_before`` packages, then not for ``gap`` packages,
    then seen again for ``after``; returns the statuses of its live track during the gap
    and the id of its confirmed track at the end (-1: none)."""
    tr = MultiTargetTracker(cfg, SENSOR)
    during: list[TrackStatus] = []
    out = []
    for k in range(seen_before + gap + after):
        t = k * STEP_US
        in_gap = seen_before <= k < seen_before + gap
        out = tr.process([] if in_gap else [det(t, 40 + 40.0 * t * 1e-6, 130)], t)
        if in_gap:
            during += [o.status for o in out if o.status is not TrackStatus.DELETED]
    conf = [o.track_id for o in out if o.status is TrackStatus.CONFIRMED]
    return during, conf[0] if len(conf) == 1 else -1


def test_established_track_is_reported_through_a_short_gap() -> None:
    # GIVEN a walker tracked for 1.2 s (120 hits >= established_hits), missed for 150 ms
    cfg = TrackingConfig()
    assert cfg.established_hits <= 120 and cfg.established_coast_after_us > 150_000
    during, after_id = _statuses_through_gap(cfg, 120, 15)
    # THEN its prediction stays confirmed (reported) through the gap, and it goes on as id 1
    assert set(during) == {TrackStatus.CONFIRMED}
    assert after_id == 1


def test_young_track_coasts_after_coast_after_us() -> None:
    # GIVEN a walker confirmed but tracked for only 0.4 s (40 hits), missed for 150 ms
    cfg = TrackingConfig()
    during, after_id = _statuses_through_gap(cfg, 40, 15)
    # THEN it is reported for coast_after_us (50 ms = 5 packages), then coasts
    n_conf = cfg.coast_after_us // STEP_US - 1
    assert during[:n_conf] == [TrackStatus.CONFIRMED] * n_conf
    assert set(during[n_conf:]) == {TrackStatus.COASTING}
    assert after_id == 1


@pytest.mark.parametrize("established_coast_us", [50_000, 200_000])
def test_established_track_coasts_after_its_own_limit(established_coast_us: int) -> None:
    cfg = TrackingConfig(established_coast_after_us=established_coast_us)
    during, _ = _statuses_through_gap(cfg, 120, 25)
    n_conf = established_coast_us // STEP_US - 1
    assert during[:n_conf] == [TrackStatus.CONFIRMED] * n_conf
    assert set(during[n_conf:]) == {TrackStatus.COASTING}


def test_walker_lost_for_1_3_s_comes_back_with_its_id() -> None:
    # GIVEN a walker lost for 1.3 s: its track is deleted after the 0.3 s coast timeout and
    # the re-found walker confirms ~1.15 s after that (reid_window_us 1.5 s; in the sim a
    # walker re-found 1.2 s after its timeout got the id of a blob that had passed over it
    # with the 1 s window)
    cfg = TrackingConfig()
    assert cfg.reid_window_us >= 1_200_000
    _, after_id = _statuses_through_gap(cfg, 60, 130, after=40)
    assert after_id == 1
    _, after_off = _statuses_through_gap(TrackingConfig(reid_window_us=1_000_000), 60, 130,
                                         after=40)
    assert after_off == 2
