"""Score-aware tracking: birth threshold, score-gated confirmation, existence, duplicates."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from trackhelpers import det, frame

from tracking.association import duplicates, score_logit
from tracking.config import TrackerConfig
from tracking.tracker import MultiObjectTracker
from tracking.types import AgentClass, Detection, DetectionFrame

VEH = AgentClass.VEHICLE


def _scored(t_s: float, x: float, score: float, cls: AgentClass = VEH) -> Detection:
    return dataclasses.replace(det(t_s, x, 0.0, cls), score=score)


def _drive(cfg: TrackerConfig, scores: list[float | None]) -> MultiObjectTracker:
    """One object moving at 10 m/s, a detection each 0.1 s with these scores (None: missed)."""
    trk = MultiObjectTracker(cfg)
    for k, s in enumerate(scores):
        t = 0.1 * k
        dets = () if s is None else (_scored(t, 1.0 * k, s),)
        trk.update(DetectionFrame(t_ns=round(t * 1e9), frame_id="map", detections=dets))
    return trk


def test_low_score_detection_starts_no_track_but_updates_one() -> None:
    cfg = TrackerConfig(birth_min_score={VEH: 0.9}, confirm_min_logit=0.0)
    low = _drive(cfg, [0.6] * 5)
    assert low.active_tracks(confirmed_only=False) == []
    assert low.stats.unborn_detections == 5
    # born from a sure detection, then kept by weaker ones
    kept = _drive(cfg, [0.95] + [0.6] * 4)
    (tr,) = kept.active_tracks()
    assert sum(s.updated for s in tr.states) == 5


def test_confirmation_waits_for_enough_evidence() -> None:
    cfg = TrackerConfig(birth_min_score={}, confirm_hits=2, confirm_min_logit=6.0)
    # logit(0.9) = 2.2 a hit: two hits (4.4) are not enough, the third (6.6) is
    trk = MultiObjectTracker(cfg)
    for k in range(4):
        trk.update(frame(0.1 * k, [_scored(0.1 * k, 1.0 * k, 0.9)]))
        assert len(trk.active_tracks()) == (1 if k >= 2 else 0)
    assert len(trk.active_tracks()) == 1
    assert trk.stats.tracks_confirmed == 1


def test_existence_falls_on_misses_and_gates_the_output() -> None:
    cfg = TrackerConfig(miss_logit=10.0, report_min_logit=10.0, max_coast_s=2.0)
    trk = _drive(cfg, [1.0] * 5)  # unscored boxes: sure
    assert [h.track_id for h in trk.histories(round(0.4e9), 1, 0.1)] == [1]
    for k in range(5, 9):  # misses: the log-odds fall by 10 each
        trk.update(frame(0.1 * k))
    assert trk.active_tracks()  # still coasting ...
    assert trk.histories(round(0.8e9), 1, 0.1) == []  # ... but no longer reported


def test_duplicates_keep_the_best_of_each_cluster() -> None:
    xy = np.array([[0.0, 0.0], [0.3, 0.0], [10.0, 0.0], [0.2, 0.1], [0.1, 0.0]])
    cls = np.array([1, 1, 1, 1, 2])
    score = np.array([0.5, 0.9, 0.8, 0.7, 0.1])
    radius = np.array([0.0, 1.0, 0.0, 0.0])
    # rows 0, 1, 3 are one vehicle (1 is best); row 4 is another class; row 2 far away
    assert duplicates(xy, cls, score, radius).tolist() == [True, False, False, True, False]
    assert not duplicates(xy, cls, score, np.zeros(4)).any()


def test_duplicate_boxes_start_one_track() -> None:
    cfg = TrackerConfig(nms_radius_m={VEH: 1.0}, birth_min_score={})
    trk = MultiObjectTracker(cfg)
    for k in range(4):
        t = 0.1 * k
        trk.update(frame(t, [_scored(t, k, 0.9), _scored(t, k + 0.4, 0.8)]))
    assert len(trk.active_tracks(confirmed_only=False)) == 1
    assert trk.stats.duplicate_detections == 4


def test_score_logit_is_clipped() -> None:
    out = score_logit(np.array([0.0, 0.5, 1.0, 0.9]), 30.0)
    assert out[0] == pytest.approx(-27.63, abs=0.01) and out[2] == pytest.approx(27.63, abs=0.01)
    assert score_logit(np.array([0.9]), 1.0)[0] == 1.0
    assert out[1] == 0.0 and out[3] == pytest.approx(np.log(9.0))


def test_nan_score_counts_as_unscored() -> None:
    trk = _drive(TrackerConfig(), [float("nan")] * 4)
    assert len(trk.active_tracks()) == 1
