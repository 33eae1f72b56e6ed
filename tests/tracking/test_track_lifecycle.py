"""Life cycle: tentative -> confirmed -> coasting -> deleted, in seconds; gaps; draining."""

from __future__ import annotations

import pytest
from trackhelpers import det, frame, run

from tracking.config import TrackerConfig
from tracking.tracker import MultiObjectTracker
from tracking.types import TrackStatus


def _straight(rate_hz: float, n: int, start_s: float = 0.0, x0: float = 0.0) -> list:
    return [
        frame(start_s + k / rate_hz, [det(start_s + k / rate_hz, x0 + 1.0 * k / rate_hz, 0.0)])
        for k in range(n)
    ]


def test_confirmed_after_n_hits() -> None:
    trk = MultiObjectTracker(TrackerConfig(confirm_hits=3))
    for k, f in enumerate(_straight(10.0, 3)):
        trk.update(f)
        statuses = [t.status for t in trk.active_tracks(confirmed_only=False)]
        assert statuses == [TrackStatus.CONFIRMED if k == 2 else TrackStatus.TENTATIVE]
        assert len(trk.active_tracks()) == (1 if k == 2 else 0)
    assert trk.stats.tracks_confirmed == 1


def test_tentative_track_dies_on_miss_and_is_not_reported() -> None:
    trk = run(
        _straight(10.0, 2) + [frame(0.2 + 0.1 * k) for k in range(5)], TrackerConfig(confirm_hits=3)
    )
    assert trk.active_tracks(confirmed_only=False) == []
    assert trk.stats.tracks_deleted == 1
    assert trk.finished_tracks() == []  # never confirmed: nothing to read


def test_coasting_then_confirmed_again() -> None:
    trk = MultiObjectTracker()
    for f in _straight(10.0, 5):
        trk.update(f)
    trk.update(frame(0.5))
    assert trk.active_tracks()[0].status is TrackStatus.COASTING
    trk.update(frame(0.6, [det(0.6, 0.6, 0.0)]))
    assert trk.active_tracks()[0].status is TrackStatus.CONFIRMED


@pytest.mark.parametrize("rate_hz", [2.0, 10.0])
def test_deletion_after_seconds_not_frames(rate_hz: float) -> None:
    """2 Hz and 10 Hz logs delete a lost track after the same time."""
    cfg = TrackerConfig(confirm_hits=2, max_coast_s=1.5)
    trk = MultiObjectTracker(cfg)
    for f in _straight(rate_hz, 6):
        trk.update(f)
    t_last = 5 / rate_hz
    k = 1
    while trk.active_tracks():
        trk.update(frame(t_last + k / rate_hz))
        k += 1
    deleted_after_s = (k - 1) / rate_hz
    assert 1.5 < deleted_after_s <= 1.5 + 1 / rate_hz
    (tr,) = trk.finished_tracks()
    assert tr.status is TrackStatus.DELETED
    assert tr.states[-1].updated  # the predicted-only tail is trimmed


def test_log_gap_ends_all_tracks() -> None:
    cfg = TrackerConfig(max_gap_s=1.0, max_coast_s=5.0)
    trk = run(_straight(10.0, 10), cfg)
    assert len(trk.active_tracks()) == 1
    trk.update(frame(10.0, [det(10.0, 1.0, 0.0)]))  # 9 s later, same place
    assert trk.stats.log_gaps == 1
    ended = trk.finished_tracks()
    assert len(ended) == 1 and ended[0].states[-1].t_ns < 1_000_000_000
    assert all(t.track_id != ended[0].track_id for t in trk.active_tracks(confirmed_only=False))


def test_finished_tracks_are_drained_and_finish_returns_the_rest() -> None:
    cfg = TrackerConfig(confirm_hits=1, max_coast_s=0.2)
    trk = MultiObjectTracker(cfg)
    for f in _straight(10.0, 5):
        trk.update(f)
    for k in range(5):
        trk.update(frame(0.5 + 0.1 * k, [det(0.5 + 0.1 * k, 50.0, 0.0)]))
    first = trk.finished_tracks()
    assert len(first) == 1
    assert trk.finished_tracks() == []  # drained: held no longer
    rest = trk.finish()
    assert len(rest) == 1 and rest[0].track_id != first[0].track_id
    assert trk.active_tracks(confirmed_only=False) == []
    assert trk.finish() == []


def test_live_track_keeps_all_its_states() -> None:
    trk = run(_straight(10.0, 300))
    (tr,) = trk.active_tracks()
    assert len(tr.states) == 300
    assert [s.t_ns for s in tr.states] == sorted(s.t_ns for s in tr.states)
    assert len(tr.states[-1].state_cov) == 16


def test_active_tracks_window_since() -> None:
    trk = run(_straight(10.0, 300))
    (full,) = trk.active_tracks()
    (recent,) = trk.active_tracks(since_ns=25_000_000_000)
    assert len(recent.states) == 50
    assert recent.states == full.states[-50:]
    assert trk.active_tracks(since_ns=10**12) == []
