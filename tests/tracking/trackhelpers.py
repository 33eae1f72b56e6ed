"""Small builders of detections, frames and poses for the tracking tests."""

from __future__ import annotations

from collections.abc import Iterable

from tracking.config import TrackerConfig
from tracking.tracker import MultiObjectTracker
from tracking.types import AgentClass, Detection, DetectionFrame, EgoPose, Keypoints

NS = 1_000_000_000


def det(
    t_s: float,
    x: float,
    y: float,
    cls: AgentClass = AgentClass.VEHICLE,
    *,
    frame_id: str = "map",
    yaw: float = 0.0,
    size: tuple[float, float, float] = (4.0, 1.8, 1.5),
    z: float = 0.0,
    track_id: int | None = None,
    keypoints: Keypoints | None = None,
) -> Detection:
    return Detection(
        t_ns=round(t_s * NS),
        frame_id=frame_id,
        x_m=x,
        y_m=y,
        z_m=z,
        length_m=size[0],
        width_m=size[1],
        height_m=size[2],
        yaw_rad=yaw,
        agent_class=cls,
        track_id=track_id,
        keypoints=keypoints,
    )


def frame(t_s: float, dets: Iterable[Detection] = (), frame_id: str = "map") -> DetectionFrame:
    return DetectionFrame(t_ns=round(t_s * NS), frame_id=frame_id, detections=tuple(dets))


def pose(t_s: float, x: float, y: float, yaw: float, z: float = 0.0) -> EgoPose:
    return EgoPose(t_ns=round(t_s * NS), x_m=x, y_m=y, z_m=z, yaw_rad=yaw)


def run(
    frames: Iterable[DetectionFrame], config: TrackerConfig | None = None
) -> MultiObjectTracker:
    trk = MultiObjectTracker(config or TrackerConfig())
    for f in frames:
        trk.update(f)
    return trk
