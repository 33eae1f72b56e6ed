"""``silm_msgs/msg/KeypointsArray`` → keypoints per detection index, and the join with detections.

A KeypointsArray belongs to the detections message with the same header
stamp on ``detections_topic``; ``AgentKeypoints.detection_index`` indexes
that message's objects array.
"""

from __future__ import annotations

import dataclasses
from typing import Any, overload

import numpy as np

from replay.decode.objects import stamp_ns
from tracking.ingest import DetectionColumns
from tracking.types import NUM_KEYPOINTS, Detection, DetectionFrame, Keypoints

KEYPOINTS_TYPE = "silm_msgs/msg/KeypointsArray"


@dataclasses.dataclass(frozen=True, slots=True)
class KeypointsSet:
    """Keypoints of one detections message: its stamp and index → keypoints."""

    t_ns: int
    frame_id: str
    detections_topic: str
    by_index: dict[int, Keypoints]


def keypoints_array(msg: Any) -> KeypointsSet:
    """Decode one KeypointsArray; agents without exactly 9 points are skipped."""
    out: dict[int, Keypoints] = {}
    for a in msg.agents:
        if len(a.points) != NUM_KEYPOINTS or len(a.confidence) != NUM_KEYPOINTS:
            continue
        xyz = np.array([[p.x, p.y, p.z] for p in a.points], dtype=np.float64)
        out[int(a.detection_index)] = Keypoints(
            xyz_m=xyz,
            confidence=np.asarray(a.confidence, dtype=np.float64),
            derived=bool(a.derived),
        )
    return KeypointsSet(stamp_ns(msg.header.stamp), msg.header.frame_id, msg.detections_topic, out)


@overload
def attach_keypoints(frame: DetectionFrame, kps: KeypointsSet) -> tuple[DetectionFrame, int]: ...


@overload
def attach_keypoints(frame: DetectionColumns,
                     kps: KeypointsSet) -> tuple[DetectionColumns, int]: ...  # fmt: skip


def attach_keypoints(
    frame: DetectionFrame | DetectionColumns, kps: KeypointsSet
) -> tuple[DetectionFrame | DetectionColumns, int]:
    """Put the keypoints on the detections they index.

    Returns:
        The new frame (columns for columns) and how many keypoint entries indexed no
        detection.
    """
    if isinstance(frame, DetectionColumns):
        on = list(frame.keypoints)
        missed = 0
        for i, k in kps.by_index.items():
            if 0 <= i < len(on):
                on[i] = k
            else:
                missed += 1
        return DetectionColumns(frame.t_ns, frame.frame_ids, frame.vals, frame.classes, on,
                                frame.track_ids), missed  # fmt: skip
    dets = list(frame.detections)
    orphans = 0
    for i, kp in kps.by_index.items():
        if 0 <= i < len(dets):
            d = dets[i]  # positional rebuild: several times cheaper than dataclasses.replace
            dets[i] = Detection(d.t_ns, d.frame_id, d.x_m, d.y_m, d.z_m, d.length_m, d.width_m,
                                d.height_m, d.yaw_rad, d.agent_class, d.score, d.vx_mps,
                                d.vy_mps, kp, d.track_id)  # fmt: skip
        else:
            orphans += 1
    return DetectionFrame(frame.t_ns, frame.frame_id, tuple(dets)), orphans
