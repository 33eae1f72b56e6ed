"""A track's fine label: the vote of its detections' labels (a tie to the latest)."""

from __future__ import annotations

from tracking.tracker import MultiObjectTracker
from tracking.types import AgentClass, Detection, DetectionFrame, ObjectLabel


def _frames(labels: list[int | None], cls: AgentClass = AgentClass.VEHICLE) -> list[DetectionFrame]:
    return [
        DetectionFrame(
            k * 100_000_000,
            "map",
            (
                Detection(
                    k * 100_000_000, "map", 1.0 * k, 0.0, 0.0, 8.0, 2.5, 3.0, 0.0, cls, label=lab
                ),
            ),
        )
        for k, lab in enumerate(labels)
    ]


def _label(labels: list[int | None], cls: AgentClass = AgentClass.VEHICLE) -> int | None:
    trk = MultiObjectTracker()
    for f in _frames(labels, cls):
        trk.update(f)
    (track,) = trk.active_tracks()
    (hist,) = trk.histories(track.last.t_ns, 3, 0.1)
    assert hist.label == track.label
    return track.label


def test_majority_of_the_detections_labels() -> None:
    T, C, B = ObjectLabel.TRUCK, ObjectLabel.CAR, ObjectLabel.BUS
    assert _label([T, T, C, T, C]) == T
    assert _label([C, T, T, B]) == T
    assert _label([T, T, C, C]) == C  # a tie: the latest


def test_no_label_or_one_of_another_class_is_the_class_default() -> None:
    assert _label([None, None, None]) == ObjectLabel.CAR
    assert _label([ObjectLabel.PEDESTRIAN] * 3) == ObjectLabel.CAR  # not a vehicle label
    assert _label([ObjectLabel.MOTORCYCLE] * 3, AgentClass.CYCLIST) == ObjectLabel.MOTORCYCLE


def test_finished_tracks_keep_the_label() -> None:
    trk = MultiObjectTracker()
    for f in _frames([ObjectLabel.TRAILER] * 4):
        trk.update(f)
    (track,) = trk.finish()
    assert track.label == ObjectLabel.TRAILER
