"""Issue #16 item 18: a frame of 10,000 detections made association costs of 10,000 x
10,000 (3 GB, 26 s); a frame keeps at most ``max_detections_per_frame``, the highest-scored."""

from __future__ import annotations

import dataclasses

from trackhelpers import det

from tracking.config import TrackerConfig
from tracking.tracker import MultiObjectTracker
from tracking.types import AgentClass, DetectionFrame


def test_a_crowded_frame_keeps_its_highest_scored_detections() -> None:
    cfg = TrackerConfig(max_detections_per_frame=3, birth_min_score={})
    trk = MultiObjectTracker(cfg)
    scores = [0.55, 0.9, 0.6, 0.95, 0.7, 0.8]
    dets = tuple(
        dataclasses.replace(det(0.0, 10.0 * k, 0.0, AgentClass.VEHICLE), score=s)
        for k, s in enumerate(scores)
    )
    trk.update(DetectionFrame(t_ns=0, frame_id="map", detections=dets))
    xs = sorted(round(t.states[-1].x_m) for t in trk.active_tracks(confirmed_only=False))
    assert xs == [10, 30, 50]  # scores 0.9, 0.95, 0.8
    assert trk.stats.capped_frames == 1 and trk.stats.capped_detections == 3
    assert trk.stats.detections == 3
